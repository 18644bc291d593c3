"""What every timing study shares: one timing function, the machine, the runners, the JSON rows.

Import this module before JAX starts (it sets one host device per core and
float64 support). A study builds :class:`Runner` objects (compile time measured
apart: ``lower`` + ``compile`` for JAX, the first call for numba) and hands them
to :func:`measure`, which makes one warm-up call each and then interleaves the
timed repeats across implementations (so that load from other processes hits
all of them alike) and reports the median (``block_until_ready`` for JAX).

:data:`RUNNERS` maps an implementation name to a function that builds its
runner for a :class:`Workload`; :func:`workload` is the batch every throughput
point runs (the roofline's).
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any, Callable

from iapf_jax.process import configure  # noqa: E402  (before any JAX computation: the flags go first)

configure("paper", None)  # one host device per core (unless set), before JAX starts
_FLAG = "--xla_force_host_platform_device_count"

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)  # float64 rows; every array below gets an explicit dtype

from iapf_jax import Options, load_config, plan_batch  # noqa: E402
from iapf_jax.io.config import config_dir  # noqa: E402

import peers  # noqa: E402  (beside this file: the script's folder is on sys.path)
from machine import cpu_model  # noqa: E402,F401  (re-exported: the studies import it from here)

HERE = Path(__file__).resolve().parent
CONFIGS = config_dir("paper")
HOST_DEVICES_FLAG = _FLAG


def progress(iterable, total: int | None = None, desc: str | None = None, unit: str = "it"):
    """``iterable`` with a tqdm bar on stderr when stderr is a terminal (none in pipes and logs)."""
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit=unit, file=sys.stderr, disable=not sys.stderr.isatty())


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def config(env_name: str, dtype) -> Any:
    """The shipped paper problem ``env_name`` (E1 ... E6) in ``dtype``."""
    return load_config(CONFIGS / f"{env_name.lower()}.toml", getattr(jnp, dtype) if isinstance(dtype, str) else dtype)


# ---------------------------------------------------------------- timing


@dataclasses.dataclass
class Runner:
    """One implementation ready to run one workload: ``run()`` returns its result.

    ``compile_s`` is the whole ahead-of-time cost; for JAX, ``lower_s`` is its
    tracing and lowering part (the rest is XLA's compile).
    """

    compile_s: float
    run: Callable[[], Any]
    lower_s: float = 0.0


@dataclasses.dataclass
class Timing:
    compile_s: float
    times: list[float]
    result: Any  # the warm-up call's result (the one to check)
    lower_s: float = 0.0
    calls: int = 1  # back-to-back calls per timed sample

    @property
    def median_s(self) -> float:
        return statistics.median(self.times)


def measure(
    runners: dict[str, Runner],
    repeats: int,
    *,
    rounds: int | None = None,
    budget_s: float = float("inf"),
    enough_s: float = 0.5,
    calls: int = 1,
    fill_s: float = 0.0,
) -> dict[str, Timing]:
    """Times every runner on its workload: the one timing protocol of the benchmarks.

    One warm-up call each (its result is returned; if it took more than
    ``budget_s / 2`` it is the only timing kept: too slow to repeat), then
    ``max(repeats, rounds)`` rounds, each calling every runner once in turn
    (interleaved). Past ``repeats`` rounds a runner stops once its timed calls add
    up to ``enough_s`` (the extra rounds are for fast points, whose medians are
    noisier). Every call is ``jax.block_until_ready``-ed inside the timing.
    ``calls`` > 1: each timed sample is that many back-to-back calls (one
    ``block_until_ready`` at the end), recorded as seconds per call, for points
    too short to time one call at a time. ``fill_s`` > 0: each runner's own
    ``calls`` is raised to as many calls as its warm-up call says fill about
    ``fill_s`` seconds (1 for anything slower).
    """
    out: dict[str, Timing] = {}
    for name, r in runners.items():
        t = time.perf_counter()
        res = jax.block_until_ready(r.run())
        dt = time.perf_counter() - t
        n = max(calls, min(1000, int(fill_s / max(dt, 1e-6)))) if fill_s > 0 else calls
        out[name] = Timing(r.compile_s, [dt] if dt > budget_s / 2 else [], res, r.lower_s, n)
    quick = {name for name, t in out.items() if not t.times}
    for rep in range(max(repeats, rounds or repeats)):
        for name, r in runners.items():
            times = out[name].times
            if name not in quick or (rep >= repeats and sum(times) > enough_s):
                continue
            n = out[name].calls
            t = time.perf_counter()
            for _ in range(n - 1):
                r.run()
            jax.block_until_ready(r.run())
            times.append((time.perf_counter() - t) / n)
    return out


def jax_runner(fn, args: tuple, post: Callable[[Any], Any] = lambda x: x, **static) -> Runner:
    """``fn(*args, **static)`` compiled ahead (``lower`` + ``compile``, timed); ``run()``: ``post(compiled(*args))``.

    ``static``: ``fn``'s static keyword arguments (for plan_batch: options, engine, lanes, ...).
    """
    t = time.perf_counter()
    lowered = jax.jit(fn, static_argnames=tuple(static)).lower(*args, **static)
    lower_s = time.perf_counter() - t
    compiled = lowered.compile()
    compile_s = time.perf_counter() - t
    return Runner(compile_s, lambda: post(jax.block_until_ready(compiled(*args))), lower_s)


# ---------------------------------------------------------------- workload and runners


@dataclasses.dataclass
class Workload:
    """A batch of runs: ``prob`` gives the gains, ``env`` the map (default ``prob.env``)."""

    prob: Any
    starts: np.ndarray  # (B, 2)
    xi: np.ndarray  # (B,)
    steps: int
    env: Any = None

    def __post_init__(self):
        if self.env is None:
            self.env = self.prob.env


def workload(env_name: str, dtype: str, batch: int, steps: int) -> Workload:
    """The roofline's batch: starts (0, y) with y in [3, 7), xi in [0.1, 0.6); others from the config."""
    prob = config(env_name, dtype)
    b = np.arange(batch)
    starts = np.stack([np.zeros(batch), 5.0 + 4.0 * ((b * 2654435761) % 2**32 % 1000) / 1000.0 - 2.0], 1)
    return Workload(prob, starts.astype(dtype), (0.1 + 0.5 * b / batch).astype(dtype), steps)


def peer_problem(w: Workload) -> peers.Problem:
    dt = w.starts.dtype
    b = w.starts.shape[0]
    full = {
        k: np.full(b, float(getattr(w.prob.params, k)), dt) for k in ("eta", "r", "m", "n_aux", "n_adapt", "c", "tol")
    }
    return peers.Problem(
        starts=w.starts,
        xi=w.xi,
        goal=np.asarray(w.env.goal),
        obstacles=np.asarray(w.env.obstacles),
        obstacle_radius=np.asarray(w.env.obstacle_radius),
        robot_radius=float(w.env.robot_radius),
        max_steps=w.steps,
        **full,
    )


def _as_numpy(res) -> dict:
    return {"status": np.asarray(res.status), "steps": np.asarray(res.steps), "final": np.asarray(res.final)}


def plan_batch_runner(w: Workload, loop: str, engine: str) -> Runner:
    """plan_batch with ``Options(obstacle_loop=loop)`` and ``engine``; results as NumPy (copy timed)."""
    dt = w.starts.dtype
    args = (jnp.asarray(w.starts), w.prob.params._replace(xi=jnp.asarray(w.xi, dt)), w.env)
    opts = Options(max_steps=w.steps, obstacle_loop=loop)
    return jax_runner(plan_batch, args, _as_numpy, options=opts, engine=engine)


def peer_runner(name: str, w: Workload) -> Runner:
    """A peer of ``peers.PEERS``; numba's compile time is its first call, on a 1-run batch."""
    fn = peers.PEERS[name]
    problem = peer_problem(w)
    compile_s = 0.0
    if name == "numba_parallel":
        one = {k: getattr(problem, k)[:1] for k in ("starts", "xi", "eta", "r", "m", "n_aux", "n_adapt", "c", "tol")}
        t = time.perf_counter()
        fn(peers.Problem(**{**problem.__dict__, **one}))
        compile_s = time.perf_counter() - t
    return Runner(compile_s, lambda: fn(problem))


# name -> builder of its runner for a workload. iapf_jax: plan_batch (the library's default engine) with
# Options() (obstacle_loop="auto": unrolled up to 32 obstacles); iapf_jax_vectorized: the same with
# obstacle_loop="vectorized" (one op on the (N, 2) array); jax_naive: jax.vmap(plan) with the (N, 2) op
# (plan_batch engine="vmap"); the rest: benchmarks/peers.py.
RUNNERS: dict[str, Callable[[Workload], Runner]] = {
    "iapf_jax": lambda w: plan_batch_runner(w, "auto", "pool"),
    "iapf_jax_vectorized": lambda w: plan_batch_runner(w, "vectorized", "pool"),
    "jax_naive": lambda w: plan_batch_runner(w, "vectorized", "vmap"),
    "numba_parallel": lambda w: peer_runner("numba_parallel", w),
    "numpy_vectorized": lambda w: peer_runner("numpy_vectorized", w),
    "numpy_loop": lambda w: peer_runner("numpy_loop", w),
}
IMPLS = tuple(RUNNERS)


def agreement(ref: dict, got: dict) -> tuple[float, float]:
    """(share of runs with equal status and steps, max |final difference| among those)."""
    same = (ref["status"] == got["status"]) & (ref["steps"] == got["steps"])
    diff = np.abs(ref["final"].astype(np.float64) - got["final"].astype(np.float64)).max(axis=1)
    return float(same.mean()), float(diff[same].max()) if same.any() else float("nan")


# ---------------------------------------------------------------- machine and output


def loadavg() -> str:
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def machine_info(**extra) -> dict:
    """The ``meta`` of a results file; also printed to stdout."""
    import numba

    dev = jax.devices()[0]
    meta = {
        "device_kind": dev.device_kind,
        "platform": platform.processor() or platform.machine(),
        "cpu_model": cpu_model(),
        "cores": os.cpu_count(),
        "jax_devices": len(jax.devices()),
        "jax": jax.__version__,
        "numba": numba.__version__,
        "numpy": np.__version__,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        **extra,
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "loadavg_start": loadavg(),
    }
    print(
        f"CPU: {meta['cpu_model']}; cores: {meta['cores']}; JAX device kind: {dev.device_kind}"
        f" ({dev.platform}); JAX host devices: {meta['jax_devices']}; load average {meta['loadavg_start']}",
        flush=True,
    )
    return meta


def write_json(path: Path, data: dict) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1))
    log(f"wrote {path}")


def mode_of(args) -> str:
    """'smoke', 'quick' or 'full' from the ``--smoke`` / ``--quick`` flags of a study's CLI."""
    return "smoke" if getattr(args, "smoke", False) else ("quick" if getattr(args, "quick", False) else "full")


def add_mode_flags(ap) -> None:
    ap.add_argument("--quick", action="store_true", help="fewer and smaller points, fewer repeats")
    ap.add_argument("--smoke", action="store_true", help="tiny sizes, 1 repeat: only checks that the script runs")
