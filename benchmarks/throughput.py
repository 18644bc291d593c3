"""Planner-steps per second of iapf_jax and of the peers a user would pick instead.

One step is one force evaluation and move of one run. Every (env, dtype, batch)
point runs the same batch of runs in every implementation; the peers' results
(status, step count, final position) are checked against iapf_jax's in the same
run, and repeats are interleaved across implementations so that load from other
processes hits all of them alike. Compile time is measured apart (``lower`` +
``compile`` for JAX, the first call for numba), then one warm-up call, then the
median of the timed repeats (``block_until_ready`` for JAX).

    python benchmarks/throughput.py --quick --out benchmarks/results-quick.json

writes the JSON rows and regenerates benchmarks/README.md (tables) and the plots
beside it. Sections: throughput against batch size (E6, E1; float32, float64),
lane utilisation on a sweep with mixed outcomes, cost against obstacle count,
the C roofline (``/work/shared/bench/roofline.sh``, if gcc is present) and a
check that several host devices do not slow a single run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

_FLAG = "--xla_force_host_platform_device_count"
if _FLAG not in os.environ.get("XLA_FLAGS", ""):  # one host device per core, before JAX starts
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" {_FLAG}={os.cpu_count() or 1}").strip()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

jax.config.update("jax_enable_x64", True)  # float64 rows; every array below gets an explicit dtype

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))

import peers  # noqa: E402
from iapf_jax import Options, load_config  # noqa: E402
from iapf_jax.batch import lane_utilisation, plan_batch, plan_batch_stats  # noqa: E402
from iapf_jax.types import make_env  # noqa: E402

ROOFLINE = Path(__file__).resolve().parents[2] / "shared" / "bench" / "roofline.sh"  # the team's C ceiling
STATIC = ("options", "engine", "lanes", "segment", "devices")
IMPLS = ("iapf_jax", "iapf_jax_vectorized", "jax_naive", "numba_parallel", "numpy_vectorized", "numpy_loop")
# iapf_jax: plan_batch (the library's default engine) with Options() (obstacle_loop="auto": unrolled
#   up to 32 obstacles).
# iapf_jax_vectorized: plan_batch with Options(obstacle_loop="vectorized") (one op on the (N, 2) array).
# jax_naive: jax.vmap(plan) with Options(obstacle_loop="vectorized") (plan_batch engine="vmap").


def log(*a):
    print(*a, file=sys.stderr, flush=True)


# ---------------------------------------------------------------- workload


def workload(env_name: str, dtype: str, batch: int, steps: int):
    """The roofline's batch: starts (0, y) with y in [3, 7), xi in [0.1, 0.6); others from the config."""
    prob = load_config(ROOT / "configs" / "paper" / f"{env_name.lower()}.toml", getattr(jnp, dtype))
    b = np.arange(batch)
    starts = np.stack([np.zeros(batch), 5.0 + 4.0 * ((b * 2654435761) % 2**32 % 1000) / 1000.0 - 2.0], 1)
    return prob, starts.astype(dtype), (0.1 + 0.5 * b / batch).astype(dtype), steps


def peer_problem(prob, starts, xi, steps, env=None) -> peers.Problem:
    env = env if env is not None else prob.env
    dt = starts.dtype
    b = starts.shape[0]
    full = {
        k: np.full(b, float(getattr(prob.params, k)), dt) for k in ("eta", "r", "m", "n_aux", "n_adapt", "c", "tol")
    }
    return peers.Problem(
        starts=starts,
        xi=xi,
        goal=np.asarray(env.goal),
        obstacles=np.asarray(env.obstacles),
        obstacle_radius=np.asarray(env.obstacle_radius),
        robot_radius=float(env.robot_radius),
        max_steps=steps,
        **full,
    )


def jax_runner(prob, starts, xi, steps, loop: str, engine: str, env=None):
    """(compile seconds, run() -> result dict) for plan_batch with the given loop kind and engine."""
    env = env if env is not None else prob.env
    dt = starts.dtype
    args = (
        jnp.asarray(starts),
        prob.params._replace(xi=jnp.asarray(xi, dt)),
        env,
        Options(max_steps=steps, obstacle_loop=loop),
    )
    fn = jax.jit(plan_batch, static_argnames=STATIC)
    t = time.perf_counter()
    compiled = fn.lower(*args[:3], options=args[3], engine=engine).compile()
    compile_s = time.perf_counter() - t

    def run():
        res = jax.block_until_ready(compiled(*args[:3]))
        return {"status": np.asarray(res.status), "steps": np.asarray(res.steps), "final": np.asarray(res.final)}

    return compile_s, run


def peer_runner(name: str, problem: peers.Problem):
    fn = peers.PEERS[name]
    compile_s = 0.0
    if name == "numba_parallel":
        t = time.perf_counter()
        fn(
            peers.Problem(
                **{
                    **problem.__dict__,
                    "starts": problem.starts[:1],
                    **{k: getattr(problem, k)[:1] for k in ("xi", "eta", "r", "m", "n_aux", "n_adapt", "c", "tol")},
                }
            )
        )
        compile_s = time.perf_counter() - t
    return compile_s, lambda: fn(problem)


def agreement(ref: dict, got: dict) -> tuple[float, float]:
    same = (ref["status"] == got["status"]) & (ref["steps"] == got["steps"])
    diff = np.abs(ref["final"].astype(np.float64) - got["final"].astype(np.float64)).max(axis=1)
    return float(same.mean()), float(diff[same].max()) if same.any() else float("nan")


def measure_point(env_name, dtype, batch, steps, impls, repeats, budget_s, skip):
    """Runs every impl on one batch; returns rows. ``skip`` (impl -> steps/s seen) predicts slow ones away."""
    prob, starts, xi, steps = workload(env_name, dtype, batch, steps)
    runners = {}
    for impl in impls:
        seen = skip.get(impl)  # only numpy_loop's time is predictable (linear in the batch); it is skipped
        if impl == "numpy_loop" and (batch > 100 or (seen is not None and batch * steps / seen > budget_s)):
            log(f"  skip {impl}: too slow at batch {batch:,} (a Python loop per run; run only up to 100)")
            continue
        if impl == "iapf_jax":
            runners[impl] = jax_runner(prob, starts, xi, steps, "auto", "pool")
        elif impl == "iapf_jax_vectorized":
            runners[impl] = jax_runner(prob, starts, xi, steps, "vectorized", "pool")
        elif impl == "jax_naive":
            runners[impl] = jax_runner(prob, starts, xi, steps, "vectorized", "vmap")
        else:
            runners[impl] = peer_runner(impl, peer_problem(prob, starts, xi, steps))
    out, times = {}, {k: [] for k in runners}
    for impl, (_, run) in runners.items():  # warm-up, and the result to check
        t = time.perf_counter()
        out[impl] = run()
        if time.perf_counter() - t > budget_s / 2:  # too slow to repeat: keep the warm-up's timing
            times[impl].append(time.perf_counter() - t)
    quick_ones = {impl for impl in runners if not times[impl]}
    for rep in range(max(repeats, 10)):  # fast points get more repeats: their medians are noisier
        for impl, (_, run) in runners.items():
            if impl not in quick_ones or (rep >= repeats and sum(times[impl]) > 0.5):
                continue
            t = time.perf_counter()
            run()
            times[impl].append(time.perf_counter() - t)
    ref = out.get("iapf_jax")
    rows = []
    for impl, (compile_s, _) in runners.items():
        useful = int(np.asarray(out[impl]["steps"], np.int64).sum())
        med = statistics.median(times[impl])
        agree, maxdiff = agreement(ref, out[impl]) if ref is not None else (float("nan"), float("nan"))
        sps = useful / med
        skip[impl] = sps
        rows.append(
            {
                "impl": impl,
                "env": env_name,
                "batch": batch,
                "dtype": dtype,
                "steps_per_s": sps,
                "compile_s": compile_s,
                "max_steps": steps,
                "useful_steps": useful,
                "median_s": med,
                "repeats": len(times[impl]),
                "agree_with_iapf_jax": agree,
                "max_final_diff": maxdiff,
            }
        )
        log(
            f"  {impl:17s} {sps / 1e6:8.3f} M steps/s  compile {compile_s:5.2f}s  agree {agree:.4f}"
            f"  max|dq| {maxdiff:.1e}  ({len(times[impl])} x {med:.3f}s)"
        )
    return rows


# ---------------------------------------------------------------- lane utilisation


def utilisation_study(n: int, max_steps: int, repeats: int):
    """A sweep with mixed outcomes (E6, starts and gains varied): pool against plain vmap."""
    prob = load_config(ROOT / "configs" / "paper" / "e6.toml", jnp.float32)
    rng = np.random.default_rng(0)
    starts = jnp.asarray(np.stack([rng.uniform(-1.0, 3.0, n), rng.uniform(1.0, 9.0, n)], 1), jnp.float32)
    params = prob.params._replace(
        xi=jnp.asarray(rng.uniform(0.05, 0.5, n), jnp.float32), m=jnp.asarray(rng.uniform(0.5, 10.0, n), jnp.float32)
    )
    rows, results = [], {}
    for engine in ("pool", "vmap"):
        opts = Options(max_steps=max_steps)
        fn = jax.jit(plan_batch_stats, static_argnames=STATIC)
        t = time.perf_counter()
        compiled = fn.lower(starts, params, prob.env, options=opts, engine=engine).compile()
        compile_s = time.perf_counter() - t
        jax.block_until_ready(compiled(starts, params, prob.env))
        ts = []
        for _ in range(repeats):
            t = time.perf_counter()
            res, stats = jax.block_until_ready(compiled(starts, params, prob.env))
            ts.append(time.perf_counter() - t)
        results[engine] = res
        counts = np.bincount(np.asarray(res.status), minlength=5)
        executed = int((np.asarray(stats.iterations, np.int64) * np.asarray(stats.lanes, np.int64)).sum())
        rows.append(
            {
                "engine": engine,
                "runs": n,
                "max_steps": max_steps,
                "useful_steps": int(np.asarray(res.steps, np.int64).sum()),
                "executed_lane_steps": executed,
                "utilisation": lane_utilisation(res, stats),
                "median_s": statistics.median(ts),
                "compile_s": compile_s,
                "reached": int(counts[1]),
                "trapped": int(counts[2]),
                "collided": int(counts[3]),
                "max_steps_hit": int(counts[4]),
            }
        )
        log(
            f"  {engine:5s} utilisation {rows[-1]['utilisation']:.3f}  {statistics.median(ts):.3f}s"
            f"  outcomes {counts[1:].tolist()}"
        )
    same = np.ones(n, bool)
    for k in ("status", "steps", "final"):
        a, b = np.asarray(getattr(results["pool"], k)), np.asarray(getattr(results["vmap"], k))
        same &= (a == b).reshape(n, -1).all(axis=1)
    for r in rows:
        r["runs_equal_pool_vmap"] = int(same.sum())
    return rows


# ---------------------------------------------------------------- obstacle count


def obstacle_study(counts, batch: int, steps: int, repeats: int):
    """Cost per lane-step against obstacle count (obstacles on a far ring: every run computes all terms)."""
    rows = []
    _, starts, xi, _ = workload("E6", "float32", batch, steps)
    prob = load_config(ROOT / "configs" / "paper" / "e6.toml", jnp.float32)
    for n_obs in counts:
        ang = np.linspace(0, 2 * np.pi, n_obs, endpoint=False)
        obs = np.stack([5 + 30 * np.cos(ang), 5 + 30 * np.sin(ang)], 1)
        env = make_env(prob.env.goal, obs, dtype=jnp.float32)
        runners = {
            "iapf_jax": jax_runner(prob, starts, xi, steps, "auto", "pool", env),
            "numba_parallel": peer_runner("numba_parallel", peer_problem(prob, starts, xi, steps, env)),
        }
        times = {k: [] for k in runners}
        useful = {}
        for k, (_, run) in runners.items():
            useful[k] = int(np.asarray(run()["steps"], np.int64).sum())
        for _ in range(repeats):
            for k, (_, run) in runners.items():
                t = time.perf_counter()
                run()
                times[k].append(time.perf_counter() - t)
        for k, (compile_s, _) in runners.items():
            med = statistics.median(times[k])
            ns = med / useful[k] * 1e9
            rows.append(
                {
                    "impl": k,
                    "obstacles": n_obs,
                    "batch": batch,
                    "max_steps": steps,
                    "ns_per_step": ns,
                    "ns_per_step_obstacle": ns / n_obs,
                    "compile_s": compile_s,
                }
            )
            log(
                f"  N={n_obs:4d} {k:15s} {ns:9.1f} ns/step  {ns / n_obs:7.2f} ns/step/obstacle"
                f"  compile {compile_s:.2f}s"
            )
    return rows


# ---------------------------------------------------------------- roofline, single run


def roofline(batch: int, steps: int):
    if not ROOFLINE.exists() or shutil.which("gcc") is None:
        return None
    proc = subprocess.run(["bash", str(ROOFLINE), str(batch), str(steps)], capture_output=True, text=True, timeout=600)
    m = re.search(r"lane-steps/s=([0-9.e+]+)", proc.stdout)
    if proc.returncode or not m:
        log(f"  roofline failed: {proc.stdout} {proc.stderr}")
        return None
    log(f"  {proc.stdout.strip()}")
    return {"batch": batch, "steps": steps, "steps_per_s": float(m.group(1)), "output": proc.stdout.strip()}


_SINGLE = """
import json, time, jax, jax.numpy as jnp
from iapf_jax import load_config, plan, Options
prob = load_config({cfg!r}, jnp.float32)
f = jax.jit(plan, static_argnames="options")
args = (prob.start, prob.params, prob.env)
t = time.perf_counter()
c = f.lower(*args, options=Options()).compile()
tc = time.perf_counter() - t
jax.block_until_ready(c(*args))
ts = []
for _ in range(20):
    t = time.perf_counter()
    jax.block_until_ready(c(*args))
    ts.append(time.perf_counter() - t)
ts.sort(); print(json.dumps({{"devices": len(jax.devices()), "compile_s": tc, "run_s": ts[len(ts) // 2]}}))
"""


def single_run_check():
    """plan() on E6 (one run, float32) with 1 and with os.cpu_count() host devices, in fresh processes."""
    rows = []
    for n in sorted({1, os.cpu_count() or 1}):
        env = {**os.environ, "XLA_FLAGS": f"{_FLAG}={n}", "PYTHONPATH": str(ROOT)}
        code = _SINGLE.format(cfg=str(ROOT / "configs" / "paper" / "e6.toml"))
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
        if proc.returncode:
            log(f"  single-run check failed: {proc.stderr[-500:]}")
            continue
        rows.append(json.loads(proc.stdout.strip().splitlines()[-1]))
        log(
            f"  plan() E6 with {n} host device(s): compile {rows[-1]['compile_s']:.2f}s,"
            f" run {rows[-1]['run_s'] * 1e3:.2f} ms"
        )
    return rows


# ---------------------------------------------------------------- report


def _fmt(x):
    return f"{x / 1e6:.3f}" if x >= 1e4 else f"{x / 1e6:.4f}"


def write_report(data: dict, readme: Path, command: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, meta = data["rows"], data["meta"]
    lines = [
        "# Benchmarks",
        "",
        "Generated by `benchmarks/throughput.py`; do not edit by hand. Regenerate with:",
        "",
        f"    {command}",
        "",
        f"Machine: {meta['device_kind']} ({meta['platform']}), {meta['cores']} cores, "
        f"{meta['jax_devices']} JAX host devices, JAX {meta['jax']}, numba {meta['numba']}, NumPy {meta['numpy']}; "
        f"{meta['date']}. The machine was shared with other jobs (load average at start "
        f"{meta['loadavg_start']}, at end {meta['loadavg_end']}): absolute numbers are noisy, ratios within one "
        "point (interleaved repeats) are the figures to quote.",
        "",
        "One step = one force evaluation and move of one run. Every implementation runs the same batch "
        "(starts (0, y), y in [3, 7); xi in [0.1, 0.6); the config's other gains; `max_steps` as listed) "
        "and its status, step count and final position are checked against iapf_jax's.",
        "",
        "Implementations: **iapf_jax** = `plan_batch` (default engine: refilled lane pool, sharded over the "
        'host devices) with `Options()` (`obstacle_loop="auto"`, the default: a Python loop over obstacles up '
        'to 32, one op on the (N, 2) array above); **iapf_jax_vectorized** = the same with '
        '`obstacle_loop="vectorized"` (always the (N, 2) op); **jax_naive** = '
        "`jax.vmap(plan)` with the (N, 2) obstacle op; **numba_parallel** = `@njit(parallel=True)`, prange "
        "over runs; **numpy_vectorized** = NumPy over the batch, Python loop over steps; **numpy_loop** = "
        "Python loop per run (the paper's style).",
        "",
    ]
    lines += ["## Throughput (million planner-steps/s; compile seconds in brackets)", ""]
    impls = [i for i in IMPLS if any(r["impl"] == i for r in rows)]
    for env_name in ("E6", "E1"):
        for dtype in ("float32", "float64"):
            sel = [r for r in rows if r["env"] == env_name and r["dtype"] == dtype]
            if not sel:
                continue
            batches = sorted({r["batch"] for r in sel})
            lines += [
                f"### {env_name}, {dtype}",
                "",
                "| batch | max_steps | " + " | ".join(impls) + " |",
                "|---:|---:|" + "---:|" * len(impls),
            ]
            for b in batches:
                cells = []
                for i in impls:
                    r = next((r for r in sel if r["batch"] == b and r["impl"] == i), None)
                    cells.append(
                        "-"
                        if r is None
                        else (_fmt(r["steps_per_s"]) + (f" ({r['compile_s']:.1f})" if r["compile_s"] >= 0.05 else ""))
                    )
                ms = next(r["max_steps"] for r in sel if r["batch"] == b)
                lines.append(f"| {b:,} | {ms} | " + " | ".join(cells) + " |")
            lines.append("")
    # ratios at the largest batch
    lines += [
        "## Ratios at the largest batch (same run)",
        "",
        "| env | dtype | batch | iapf_jax / numba_parallel | "
        "iapf_jax / numpy_vectorized | iapf_jax / jax_naive | iapf_jax / iapf_jax_vectorized | agreement of peers |",
        "|---|---|---:|---:|---:|---:|---:|---|",
    ]
    for env_name in ("E6", "E1"):
        for dtype in ("float32", "float64"):
            sel = [r for r in rows if r["env"] == env_name and r["dtype"] == dtype]
            if not sel:
                continue
            b = max(r["batch"] for r in sel)
            at = {r["impl"]: r for r in sel if r["batch"] == b}
            ref = at["iapf_jax"]["steps_per_s"]
            ratio = lambda k, at=at, ref=ref: f"{ref / at[k]['steps_per_s']:.1f}x" if k in at else "-"  # noqa: E731
            agree = ", ".join(f"{k} {at[k]['agree_with_iapf_jax']:.4f}" for k in at if k != "iapf_jax")
            lines.append(
                f"| {env_name} | {dtype} | {b:,} | {ratio('numba_parallel')} | {ratio('numpy_vectorized')} | "
                f"{ratio('jax_naive')} | {ratio('iapf_jax_vectorized')} | {agree} |"
            )
    lines.append("")
    rf = data.get("roofline")
    if rf:
        sel = [r for r in rows if r["env"] == "E6" and r["dtype"] == "float32" and r["impl"] == "iapf_jax"]
        best = max(sel, key=lambda r: r["steps_per_s"]) if sel else None
        lines += [
            "## Roofline",
            "",
            f"`bash {ROOFLINE} {rf['batch']} {rf['steps']}` (hand-vectorised C, OpenMP, "
            f"float32, E6, same run): {rf['steps_per_s'] / 1e6:.2f} M steps/s.",
        ]
        if best:
            lines.append(
                f"Best iapf_jax E6 float32 figure above: {best['steps_per_s'] / 1e6:.2f} M steps/s at batch "
                f"{best['batch']:,} = **{best['steps_per_s'] / rf['steps_per_s']:.2f} of the roofline**."
            )
        lines += ["", "```", rf["output"], "```", ""]
    util = data.get("utilisation")
    if util:
        lines += [
            "## Lane utilisation (useful steps / executed lane-steps)",
            "",
            f"E6, float32, {util[0]['runs']:,} runs with starts in [-1, 3] x [1, 9], xi in [0.05, 0.5], m in "
            f"[0.5, 10], max_steps {util[0]['max_steps']}. Outcomes (reached / trapped / collided / max_steps): "
            f"{util[0]['reached']} / {util[0]['trapped']} / {util[0]['collided']} / {util[0]['max_steps_hit']}. "
            f"Runs whose status, steps and final position are bit-equal between the two engines: "
            f"{util[0]['runs_equal_pool_vmap']:,} of {util[0]['runs']:,} (float32: the engines compile the step "
            "at different widths, so the last bit can differ and, rarely, flip an outcome; the tests check exact "
            "equality in float64).",
            "",
            "| engine | utilisation | useful steps | executed lane-steps | seconds |",
            "|---|---:|---:|---:|---:|",
        ]
        for u in util:
            lines.append(
                f"| {u['engine']} | {u['utilisation']:.3f} | {u['useful_steps']:,} | "
                f"{u['executed_lane_steps']:,} | {u['median_s']:.3f} |"
            )
        lines.append("")
    obs = data.get("obstacles")
    if obs:
        lines += [
            "## Cost against obstacle count",
            "",
            f"float32, batch {obs[0]['batch']:,}, max_steps {obs[0]['max_steps']}, obstacles on a ring of radius "
            "30 (every term is computed, no run stops early). ns per planner-step, and per step and obstacle:",
            "",
            "| obstacles | iapf_jax ns/step | iapf_jax ns/step/obstacle | numba ns/step | numba ns/step/obstacle |",
            "|---:|---:|---:|---:|---:|",
        ]
        for n in sorted({o["obstacles"] for o in obs}):
            a = next(o for o in obs if o["obstacles"] == n and o["impl"] == "iapf_jax")
            b = next(o for o in obs if o["obstacles"] == n and o["impl"] == "numba_parallel")
            lines.append(
                f"| {n} | {a['ns_per_step']:.1f} | {a['ns_per_step_obstacle']:.2f} | "
                f"{b['ns_per_step']:.1f} | {b['ns_per_step_obstacle']:.2f} |"
            )
        lines += ["", "![cost against obstacles](obstacles.png)", ""]
    single = data.get("single_run")
    if single:
        lines += [
            "## Single run with several host devices",
            "",
            "`plan()` on E6, float32, in fresh processes:",
            "",
            "| host devices | compile s | run ms |",
            "|---:|---:|---:|",
        ]
        for s in single:
            lines.append(f"| {s['devices']} | {s['compile_s']:.2f} | {s['run_s'] * 1e3:.2f} |")
        lines.append("")
    lines += ["## Scaling plot", "", "![steps/s against batch](throughput.png)", ""]

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, (env_name, dtype) in zip(axes, (("E6", "float32"), ("E6", "float64"))):
        for impl in impls:
            sel = sorted(
                (r for r in rows if r["env"] == env_name and r["dtype"] == dtype and r["impl"] == impl),
                key=lambda r: r["batch"],
            )
            if sel:
                ax.plot(
                    [r["batch"] for r in sel],
                    [r["steps_per_s"] for r in sel],
                    "o-",
                    label=impl,
                    color=f"C{IMPLS.index(impl)}",
                )
        if rf and dtype == "float32":
            ax.axhline(rf["steps_per_s"], color="k", ls="--", lw=1, label="roofline (C)")
        ax.set(
            xscale="log", yscale="log", xlabel="batch (runs)", ylabel="planner-steps/s", title=f"{env_name}, {dtype}"
        )
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(readme.parent / "throughput.png", dpi=110)
    plt.close(fig)
    if obs:
        fig, ax = plt.subplots(figsize=(5.5, 4))
        for impl in ("iapf_jax", "numba_parallel"):
            sel = sorted((o for o in obs if o["impl"] == impl), key=lambda o: o["obstacles"])
            ax.plot([o["obstacles"] for o in sel], [o["ns_per_step"] for o in sel], "o-", label=impl)
        ax.set(xscale="log", yscale="log", xlabel="obstacles", ylabel="ns per planner-step")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        fig.tight_layout()
        fig.savefig(readme.parent / "obstacles.png", dpi=110)
        plt.close(fig)
    readme.write_text("\n".join(lines))


# ---------------------------------------------------------------- main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="batches up to 1e5, fewer points and repeats (about 3 min)")
    ap.add_argument("--out", type=Path, default=None, help="JSON output (default benchmarks/results[-quick].json)")
    ap.add_argument("--readme", type=Path, default=HERE / "README.md", help="markdown report (default: %(default)s)")
    ap.add_argument("--impls", default=",".join(IMPLS), help="comma-separated subset of " + ",".join(IMPLS))
    args = ap.parse_args(argv)
    out = args.out or HERE / ("results-quick.json" if args.quick else "results.json")
    impls = [i for i in args.impls.split(",") if i]
    import numba

    dev = jax.devices()[0]
    meta = {
        "device_kind": dev.device_kind,
        "platform": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "jax_devices": len(jax.devices()),
        "jax": jax.__version__,
        "numba": numba.__version__,
        "numpy": np.__version__,
        "quick": args.quick,
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "loadavg_start": " ".join(f"{x:.1f}" for x in os.getloadavg()),
    }
    print(
        f"device kind: {dev.device_kind}; cores: {os.cpu_count()}; JAX host devices: {len(jax.devices())}", flush=True
    )
    t_start = time.perf_counter()
    if args.quick:
        plan_ = {
            ("E6", "float32"): [1, 10_000, 100_000],
            ("E6", "float64"): [10_000],
            ("E1", "float32"): [10_000],
            ("E1", "float64"): [10_000],
        }
        repeats, budget = 3, 12.0
    else:
        full = [1, 10, 100, 1_000, 10_000, 100_000, 1_000_000]
        plan_ = {k: full for k in (("E6", "float32"), ("E6", "float64"), ("E1", "float32"), ("E1", "float64"))}
        repeats, budget = 5, 60.0
    rows = []
    for (env_name, dtype), batches in plan_.items():
        skip: dict = {}
        for b in batches:
            steps = 300 if b <= 10_000 else (60 if args.quick else 100)
            log(f"{env_name} {dtype} batch {b:,} max_steps {steps}")
            point_impls = [i for i in impls if i != "iapf_jax_vectorized" or (env_name, dtype) == ("E6", "float32")]
            rows += measure_point(env_name, dtype, b, steps, point_impls, repeats, budget, skip)
    data = {"meta": meta, "rows": rows}
    log("roofline")
    data["roofline"] = roofline(16384, 1000)
    log("lane utilisation")
    data["utilisation"] = utilisation_study(4000 if args.quick else 40_000, 3000, 2 if args.quick else 5)
    log("obstacle count")
    counts = [1, 16, 64, 256] if args.quick else [1, 2, 4, 8, 16, 32, 64, 128, 256]
    data["obstacles"] = obstacle_study(counts, 4096 if args.quick else 16384, 100, 3 if args.quick else 5)
    log("single run")
    data["single_run"] = single_run_check()
    meta["loadavg_end"] = " ".join(f"{x:.1f}" for x in os.getloadavg())
    meta["wall_s"] = time.perf_counter() - t_start
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(data, indent=1))
    cmd = (
        "python benchmarks/throughput.py"
        + (" --quick" if args.quick else "")
        + (f" --out {args.out}" if args.out else "")
    )
    write_report(data, args.readme, cmd)
    print(f"wrote {out} and {args.readme} in {meta['wall_s']:.0f}s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
