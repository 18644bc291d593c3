"""The random-world suite: success, collisions, length against the true shortest path, plans/s; OMPL in the same run.

    python benchmarks/suite_bench.py [--quick | --smoke] --out benchmarks/results-suite.json

Worlds: ``iapf_jax.worlds`` families (all of them by default), generated with
their shortest-path bounds into ``--suite DIR`` (reused when it exists; see
``iapf suite generate``). Planners, all float64, on the same worlds:

* ``tapf``: the traditional APF (eqs 1-11) with the paper's E6 gains;
* ``iapf_e1``, ``iapf_e4``, ``iapf_e6``: I-APF with the gains of the paper's E1,
  E4 and E6 configs (``configs/paper``), Table III's planner unchanged;
* ``iapf_plus_e6``: I-APF+ (``method="iapf_plus"``) with the E6 gains, its own path;
* ``iapf_plus_e6_shortcut``: the same, shortcut (``plan_portfolio`` of one gain set);
* ``best``: ``iapf run --planner best``: I-APF+ with the default portfolio and shortcutting
  (``best_float32``: the same with ``--precision float32``; ``best_culled``: the same with
  ``Options(obstacle_loop="culled")``, a neighbour list of 16 obstacles every 8 moves)
  (these compile for minutes: with ``--quick`` or ``--smoke`` only given ``--any-map``);
* ``rrtconnect``: OMPL RRTConnect until the first solution (at most
  ``--ompl-cap`` s), then ``simplifySolution``;
* ``rrtstar``: OMPL RRT* for a fixed ``--ompl-time`` s per plan;
* ``rrtconnect_cpp``, ``rrtstar_cpp``: the same two planners in C++ (Debian's ``libompl-dev``) with a
  compiled state checker and the exact segment-disc motion validator (``ompl_cpp/peer.cpp``, built here;
  "not available: ..." when the library or a compiler is missing). Every OMPL row's ``solve`` gets a
  ``timedPlannerTerminationCondition`` (``solve(double)`` would start a watchdog thread from 1 s).

Per planner (and per family): success (goal reached within tol by a path
whose every segment is clear of every disc: ``iapf_jax.collision``), collision
rate (the path touches or enters a disc), path length / shortest path (median,
p90, over successes; the shortest is the suite's lower bound, so a ratio is
never flattering), plans/s and plans/s per core (APF: one ``plan_batch`` call
over all worlds on every host device, compile time apart, median of repeats;
OMPL: one plan after another on one core), and the paths' quality over the
successes (median, p10, p90): least clearance (exact, segment by segment), the
share of the path's length within 0.1 of an obstacle, and total turning (the
sum of absolute heading changes). Writes the JSON rows to ``--out``, a markdown table beside it (``.md``)
and figures to ``--figures``. Each row runs with the XLA flags of the CLI mode
it stands for: the APF rows with those of ``iapf run`` (float64 code without
FMA), the portfolio rows (``iapf_plus_e6_shortcut``, ``best``, ``best_float32``, ``best_culled``)
in a child process with those of ``iapf run --planner best`` (narrow loops as
one kernel each, FMA kept).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# Each row runs with the XLA flags of the CLI mode it stands for. The APF rows: those of `iapf run`
# (--planner paper) in float64, code without FMA, so the timed pool runs equal the recorded per-world runs
# bit for bit (docs/performance.md) and the checked paths are the timed runs. The portfolio rows run in a
# child process (--portfolio-rows) with those of `iapf run --planner best`: narrow loops as one kernel each
# and FMA kept (its answer is its batch's own path, checked; docs/any-map.md).
from iapf_jax.process import configure  # noqa: E402

PORTFOLIO_CHILD = "--portfolio-rows" in sys.argv
USER_XLA_FLAGS = os.environ.get("XLA_FLAGS")  # the child starts from these, not from this process's
configure("best" if PORTFOLIO_CHILD else "paper", "float64")

import tomllib  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import ompl_cpp_peer  # noqa: E402
import ompl_peer  # noqa: E402

from iapf_jax import Options, Params, Status, plan, plan_batch, plotting  # noqa: E402
from iapf_jax.collision import host_near_share, host_turning, path_clearance, polyline_length  # noqa: E402
from iapf_jax.io.config import config_dir  # noqa: E402
from iapf_jax.io.suite import read_suite, world_problem, write_suite  # noqa: E402
from iapf_jax.layout import pad_env, stack_envs  # noqa: E402
from iapf_jax.portfolio import (  # noqa: E402
    PORTFOLIO_OPTIONS,
    PortfolioOptions,
    default_gains,
    default_mirror,
    plan_portfolio,
)
from iapf_jax.shortest import require_geometry  # noqa: E402
from iapf_jax.worlds import FAMILIES, generate  # noqa: E402

import harness  # noqa: E402  (next: host devices and x64 before JAX starts)
from harness import jax_runner, log, measure, write_json  # noqa: E402

MODES = {  # worlds per family, timing repeats, whether to run the portfolio rows (their compile takes minutes)
    "smoke": dict(per_family=2, repeats=1, portfolio=False),
    "quick": dict(per_family=25, repeats=3, portfolio=False),
    "full": dict(per_family=125, repeats=3, portfolio=True),
}
TOL = 0.01  # every planner's goal tolerance (the paper's)
NEAR = 0.1  # the quality column "near": the share of a path's length within this of an obstacle


@dataclasses.dataclass
class Outcome:
    """One planner on every world: (W,) arrays and the timing."""

    reached: np.ndarray
    clearance: np.ndarray
    length: np.ndarray
    paths: list
    plans_per_s: float
    compile_s: float
    cores: int
    mismatch: int = 0  # APF: worlds whose recorded run differs from the timed pool run
    k: int = 1  # gain sets per world


def paper_params(env_name: str) -> tuple[Params, int]:
    raw = dict(tomllib.loads((config_dir("paper") / f"{env_name}.toml").read_text())["params"])
    max_steps = int(raw.pop("max_steps"))
    return Params(**{k: float(v) for k, v in raw.items()}), max_steps


def load_suite(args) -> tuple[list, dict]:
    suite = Path(args.suite or f"benchmarks/out/suite-{args.mode}-s{args.seed}")
    if not suite.exists():
        fams = list(FAMILIES)
        n = MODES[args.mode]["per_family"]
        log(f"generating {len(fams) * n} worlds ({', '.join(fams)}) into {suite} ...")
        t = time.perf_counter()
        write_suite(generate(fams, n, args.seed), suite)
        log(f"  {time.perf_counter() - t:.1f} s (shortest paths included)")
    worlds, index = read_suite(suite)
    log(f"suite {suite}: {len(worlds)} worlds, {len(set(index['family']))} families")
    return worlds, index


def run_apf(worlds, method: str, params: Params, max_steps: int, repeats: int) -> Outcome:
    dt = jnp.float64
    starts = jnp.asarray(np.stack([w.start for w in worlds]), dt)
    env = stack_envs([w.env(dt) for w in worlds])
    params = Params(*(jnp.asarray(v, dt) for v in params))
    opts = Options(method=method, max_steps=max_steps)
    jax.clear_caches()  # each planner's own compile time, not the program of the planner before it
    runner = jax_runner(plan_batch, (starts, params, env), options=opts)
    timing = measure({"apf": runner}, repeats)["apf"]
    res = timing.result
    # the paths: the same runs again, recorded (vmap over worlds, in chunks), then checked segment by segment
    rec = Options(method=method, max_steps=max_steps, record=True)
    one = jax.jit(jax.vmap(lambda s, e: _check_path(plan(s, params, e, rec), e)))
    clear, length, paths, status_parts = [], [], [], []
    for lo in range(0, len(worlds), 100):
        chunk = jax.tree.map(lambda x, lo=lo: x[lo : lo + 100], (starts, env))
        c, ln, traj, steps, st = one(*chunk)
        status_parts.append(np.asarray(st))
        clear.append(np.asarray(c))
        length.append(np.asarray(ln))
        paths += [np.asarray(t[: int(k) + 1]) for t, k in zip(traj, steps)]
    # the outcome is the recorded runs' (their paths are the ones checked); they are the timed runs up to
    # the last bits of a reduction over more than 32 obstacles (XLA sums a (lanes, N) array per shape), which
    # can change a long chaotic run: counted, not hidden
    recorded_steps = np.array([len(p) - 1 for p in paths])
    status = np.concatenate(status_parts)
    mismatch = int(np.sum(recorded_steps != np.asarray(res.steps)))
    return Outcome(
        reached=status == Status.REACHED,
        clearance=np.concatenate(clear),
        length=np.concatenate(length),
        paths=paths,
        plans_per_s=len(worlds) / timing.median_s,
        compile_s=timing.compile_s,
        cores=len(jax.devices()),
        mismatch=mismatch,
    )


def run_portfolio(
    worlds, gains: Params, settings: PortfolioOptions, opts: Options, repeats: int, mirror=None, dt=jnp.float64
) -> Outcome:
    """plan_portfolio over every world (I-APF+): the whole pipeline timed (batch, records, shortcuts, host glue).

    ``opts``: the runs' options; ``dt``: the planner's dtype (the paths are checked again in float64 either way).
    """
    starts = jnp.asarray(np.stack([w.start for w in worlds]), dt)
    env = stack_envs([w.env(dt) for w in worlds])
    gains = Params(*(jnp.asarray(v, dt) for v in gains))
    jax.clear_caches()
    t = time.perf_counter()
    res = plan_portfolio(starts, env, gains, opts, settings, mirror=mirror)
    first = time.perf_counter() - t
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        res = plan_portfolio(starts, env, gains, opts, settings, mirror=mirror)
        times.append(time.perf_counter() - t)
    run_s = float(np.median(times))
    paths, clear = [], []
    for i, w in enumerate(worlds):
        n = int(res.n_points[i])
        path = res.points[i][:n] if n else w.start[None]
        paths.append(path)
        clear.append(float(_polyline_check(*_padded(path), env_of(w))[0]))  # checked again, independently
    return Outcome(
        reached=res.status == Status.REACHED,
        clearance=np.array(clear),
        length=np.where(res.status == Status.REACHED, res.length, np.inf),
        paths=paths,
        plans_per_s=len(worlds) / run_s,
        compile_s=max(first - run_s, 0.0),
        cores=len(jax.devices()),
        mismatch=0,
        k=int(np.shape(gains.xi)[0]) if np.ndim(gains.xi) else 1,
    )


def portfolio_rows(worlds, repeats: int) -> dict[str, Outcome]:
    """The portfolio rows (run in the child process, with `iapf run --planner best`'s XLA flags)."""
    e6, steps = paper_params("e6")
    one = Params(*(jnp.asarray([v]) for v in e6))
    plus = Options(method="iapf_plus", max_steps=steps)  # I-APF+ as the iapf_plus_e6 row runs it
    rows = {"iapf_plus_e6_shortcut": run_portfolio(worlds, one, PortfolioOptions(top=1), plus, repeats)}
    best = dataclasses.replace(PORTFOLIO_OPTIONS, max_steps=steps)  # what --planner best runs
    for name, dt in (("best", jnp.float64), ("best_float32", jnp.float32)):
        rows[name] = run_portfolio(worlds, default_gains(dt), PortfolioOptions(), best, repeats, default_mirror(), dt)
    culled = dataclasses.replace(best, obstacle_loop="culled")  # issue 28's cull lever, measured beside best
    rows["best_culled"] = run_portfolio(
        worlds, default_gains(jnp.float64), PortfolioOptions(), culled, repeats, default_mirror(), jnp.float64
    )
    for name, o in rows.items():
        log(f"{name}: {o.plans_per_s:,.0f} plans/s (compile {o.compile_s:.1f} s)")
    return rows


def portfolio_child(args, argv: list[str]) -> dict:
    """Runs :func:`portfolio_rows` in a child process of this script (its own XLA flags, set before JAX
    starts) on the same suite; returns its rows and flags."""
    suite = str(args.suite or f"benchmarks/out/suite-{args.mode}-s{args.seed}")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "rows.pickle"
        cmd = [sys.executable, str(Path(__file__).resolve()), *argv, "--suite", suite, "--portfolio-rows", str(out)]
        log("portfolio rows in a child process (the XLA flags of `iapf run --planner best`) ...")
        env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
        env = env if USER_XLA_FLAGS is None else {**env, "XLA_FLAGS": USER_XLA_FLAGS}
        try:  # the full suite's portfolio rows take about 8 minutes here
            done = subprocess.run(cmd, env=env, timeout=3 * 3600)
        except subprocess.TimeoutExpired:
            sys.exit("suite_bench: the portfolio rows' child process ran over 3 hours; stopped")
        if done.returncode != 0 or not out.exists():
            sys.exit(f"suite_bench: the portfolio rows' child process failed (exit {done.returncode})")
        return pickle.loads(out.read_bytes())


def _check_path(res, env):
    count = res.steps + 1
    clear, length = path_clearance(res.trajectory, count, env), polyline_length(res.trajectory, count)
    return clear, length, res.trajectory, res.steps, res.status


@jax.jit
def _polyline_check(points, count, env):
    return path_clearance(points, count, env), polyline_length(points, count)


def _padded(path: np.ndarray) -> tuple[np.ndarray, int]:
    """``path`` padded with its last point to a power of two (few shapes, few compiles), and its length."""
    size = 1 << max(int(np.ceil(np.log2(len(path)))), 1)
    return np.concatenate([path, np.repeat(path[-1:], size - len(path), axis=0)]), len(path)


def env_of(world, n: int = 64):
    """The world's float64 Env padded to a multiple of ``n`` obstacles (one compile per size)."""
    size = -(-max(len(world.obstacles), 1) // n) * n
    return pad_env(world.env(jnp.float64), size)


def run_ompl(worlds, planner: str, budget_s: float) -> Outcome:
    results = [
        ompl_peer.plan(w.start, w.goal, w.obstacles, w.robot_radius, planner, budget_s, TOL)
        for w in harness.progress(worlds, desc=planner, unit="world")
    ]
    return ompl_outcome(worlds, results)


def run_ompl_cpp(exe, worlds, planner: str, budget_s: float, seed: int) -> Outcome:
    """The compiled peer on every world (one process, one core, one plan after another)."""
    log(f"{planner}_cpp: {len(worlds)} worlds in the compiled OMPL peer ...")
    return ompl_outcome(worlds, ompl_cpp_peer.plan_all(exe, worlds, planner, budget_s, TOL, seed))


def ompl_outcome(worlds, results) -> Outcome:
    """An OMPL row from its per-world results: every path checked again with ``iapf_jax.collision``."""
    reached, clear, length, paths, seconds = [], [], [], [], 0.0
    for w, r in zip(worlds, results):
        seconds += r.seconds
        ok = r.solved and len(r.path) > 0 and np.hypot(*(r.path[-1] - w.goal)) < TOL
        path = r.path if len(r.path) else w.start[None]
        c, ln = _polyline_check(*_padded(path), env_of(w))
        clear.append(float(c))
        length.append(float(ln))
        reached.append(ok)
        paths.append(path)
    return Outcome(
        reached=np.array(reached),
        clearance=np.array(clear),
        length=np.array(length),
        paths=paths,
        plans_per_s=len(worlds) / seconds,
        compile_s=0.0,
        cores=1,
    )


def path_quality(out: Outcome, worlds) -> tuple[np.ndarray, np.ndarray]:
    """(W,) share of each path's length within :data:`NEAR` of an obstacle, (W,) its total turning (rad)."""
    near = np.array([host_near_share(p, w.env(jnp.float64), NEAR) for p, w in zip(out.paths, worlds)])
    return near, np.array([host_turning(p) for p in out.paths])


def summarize(name: str, out: Outcome, index: dict, where: np.ndarray, family: str, quality) -> dict:
    feasible = where & (index["feasible"] == "feasible")
    success = out.reached & (out.clearance > 0)
    ratio = out.length / index["shortest_lower"]
    ok = feasible & success
    q = (lambda p: float(np.quantile(ratio[ok], p))) if ok.any() else (lambda p: None)

    def spread(x) -> dict:  # median, p10, p90 over the successes
        return {
            k: float(np.quantile(x[ok], p)) if ok.any() else None
            for k, p in (("p10", 0.1), ("median", 0.5), ("p90", 0.9))
        }

    near, turning = quality
    return {
        "planner": name,
        "family": family,
        "worlds": int(where.sum()),
        "feasible": int(feasible.sum()),
        "success": float(success[feasible].mean()) if feasible.any() else None,
        "collision": float((out.clearance[where] <= 0).mean()),
        "reached_but_collided": int((out.reached & (out.clearance <= 0) & where).sum()),
        "ratio_median": q(0.5),
        "ratio_p90": q(0.9),
        "plans_per_s": out.plans_per_s,
        "plans_per_s_per_core": out.plans_per_s / out.cores,
        "compile_s": out.compile_s,
        "cores": out.cores,
        "clearance": spread(out.clearance),
        f"near_{NEAR}": spread(near),
        "turning_rad": spread(turning),
        "gain_sets": out.k,
        "recorded_differs": out.mismatch,
    }


def markdown(rows: list[dict], meta: dict) -> str:
    lines = [
        f"Suite benchmark ({meta['mode']}): {meta['worlds']} worlds in {meta['families']} families, seed "
        f"{meta['seed']}; {meta['cpu_model']}, {meta['cores']} cores, JAX {meta['jax']}; OMPL rows `rrtconnect`, "
        f"`rrtstar`: {meta['ompl_checker']}; `_cpp` rows: {meta.get('ompl_cpp', 'not run')}, compiled checkers; "
        f"every OMPL row's solve() with {', '.join(sorted(set(meta.get('ompl_termination', {}).values())))}; "
        f"RRT* budget {meta['ompl_time_s']} s per plan. Plans/s per core: plans/s / cores used. "
        f"Regenerate: `{meta['command']}`.",
        "",
        "| planner | success | collision | length / shortest (median, p90) | plans/s | cores | plans/s per core "
        f"| least clearance (p10, median) | share within {NEAR} (median, p90) | turning, rad (median, p90) "
        "| gain sets | compile s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]

    def f(x, fmt):
        return "-" if x is None else format(x, fmt)

    for r in rows:
        if r["family"] != "all":
            continue
        lines.append(
            f"| {r['planner']} | {f(r['success'], '.1%')} | {f(r['collision'], '.1%')} | "
            f"{f(r['ratio_median'], '.3f')}, {f(r['ratio_p90'], '.3f')} | {r['plans_per_s']:,.0f} | {r['cores']} | "
            f"{r['plans_per_s_per_core']:,.0f} | "
            f"{f(r['clearance']['p10'], '.3f')}, {f(r['clearance']['median'], '.3f')} | "
            f"{f(r[f'near_{NEAR}']['median'], '.2f')}, {f(r[f'near_{NEAR}']['p90'], '.2f')} | "
            f"{f(r['turning_rad']['median'], '.2f')}, {f(r['turning_rad']['p90'], '.2f')} | "
            f"{r['gain_sets']} | {r['compile_s']:.1f} |"
        )
    fams = sorted({r["family"] for r in rows} - {"all"})
    planners = list(dict.fromkeys(r["planner"] for r in rows))
    lines += ["", "Success by family:", "", "| family | " + " | ".join(planners) + " |"]
    lines.append("|---" * (len(planners) + 1) + "|")
    by = {(r["planner"], r["family"]): r for r in rows}
    for fam in fams:
        cells = [f(by[(p, fam)]["success"], ".0%") for p in planners]
        lines.append(f"| {fam} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def figures(outcomes: dict, worlds, index, folder: Path, mode: str) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    feasible = index["feasible"] == "feasible"
    success = {k: (o.reached & (o.clearance > 0))[feasible] for k, o in outcomes.items()}
    made = []
    fig = plotting.success_curve_figure(
        index["density"][feasible], success, "obstacle area / field area", title=f"success against density ({mode})"
    )
    made.append(plotting.save(fig, folder / f"suite-{mode}-success.png"))
    ratios = {}
    for k, o in outcomes.items():
        ok = feasible & o.reached & (o.clearance > 0)
        ratios[k] = o.length[ok] / index["shortest_lower"][ok]
    made.append(plotting.save(plotting.ratio_histogram_figure(ratios), folder / f"suite-{mode}-ratios.png"))
    picks = [int(np.flatnonzero(index["family"] == fam)[0]) for fam in dict.fromkeys(index["family"])]
    params, max_steps = paper_params("e6")
    problems = [world_problem(worlds[i], params, max_steps) for i in picks]
    paths = [{k: o.paths[i] for k, o in outcomes.items()} for i in picks]
    titles = [f"{worlds[i].name} ({index['feasible'][i]})" for i in picks]
    made.append(plotting.save(plotting.paths_figure(problems, paths, titles), folder / f"suite-{mode}-worlds.png"))
    return made


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    harness.add_mode_flags(ap)
    ap.add_argument("--out", required=True, help="JSON results (a markdown table is written beside it)")
    ap.add_argument("--suite", help="suite folder (default: benchmarks/out/suite-<mode>-s<seed>; made if missing)")
    ap.add_argument("--seed", type=int, default=2026, help="suite seed (default %(default)s)")
    ap.add_argument("--ompl-time", type=float, default=0.2, help="RRT* budget per plan, s (default %(default)s)")
    ap.add_argument("--ompl-cap", type=float, default=2.0, help="RRTConnect's most time per plan, s")
    ap.add_argument("--figures", default="benchmarks/figures", help="folder for the figures")
    ap.add_argument("--any-map", action="store_true", help="with --quick/--smoke: also the portfolio rows (minutes)")
    ap.add_argument("--portfolio-rows", help=argparse.SUPPRESS)  # the child: write the portfolio rows here
    args = ap.parse_args(argv)
    args.mode = harness.mode_of(args)
    if args.portfolio_rows:
        worlds, _ = load_suite(args)
        rows = portfolio_rows(worlds, MODES[args.mode]["repeats"])
        Path(args.portfolio_rows).write_bytes(pickle.dumps({"rows": rows, "xla_flags": os.environ["XLA_FLAGS"]}))
        sys.stdout.flush()
        os._exit(0)
    require_geometry()
    if not ompl_peer.available():
        sys.exit("suite_bench: OMPL is missing: pip install -e '.[bench]'")
    ompl_peer.setup(args.seed)
    meta = harness.machine_info(mode=args.mode)
    t_all = time.perf_counter()
    worlds, index = load_suite(args)
    repeats = MODES[args.mode]["repeats"]
    outcomes: dict[str, Outcome] = {}
    e6, steps = paper_params("e6")
    outcomes["tapf"] = run_apf(worlds, "tapf", e6, steps, repeats)
    for name in ("e1", "e4", "e6"):
        p, steps = paper_params(name)
        outcomes[f"iapf_{name}"] = run_apf(worlds, "iapf", p, steps, repeats)
    # the any-map planner, one part at a time (docs/any-map.md)
    outcomes["iapf_plus_e6"] = run_apf(worlds, "iapf_plus", e6, steps, repeats)
    portfolio_flags = None
    if MODES[args.mode]["portfolio"] or args.any_map:
        child = portfolio_child(args, argv if argv is not None else sys.argv[1:])
        outcomes.update(child["rows"])
        portfolio_flags = child["xla_flags"]
    for k, o in outcomes.items():
        ok = np.mean(o.reached & (o.clearance > 0))
        log(f"{k}: {o.plans_per_s:,.0f} plans/s (compile {o.compile_s:.1f} s), success {ok:.1%}")
    outcomes["rrtconnect"] = run_ompl(worlds, "rrtconnect", args.ompl_cap)
    log(f"rrtconnect: {outcomes['rrtconnect'].plans_per_s:,.1f} plans/s")
    outcomes["rrtstar"] = run_ompl(worlds, "rrtstar", args.ompl_time)
    log(f"rrtstar: {outcomes['rrtstar'].plans_per_s:,.1f} plans/s")
    cpp = ompl_cpp_peer.unavailable()
    if cpp is None:
        try:  # a build or a run that fails leaves the rows out, as a missing library does
            exe = ompl_cpp_peer.build()
            for planner, budget in (("rrtconnect", args.ompl_cap), ("rrtstar", args.ompl_time)):
                outcomes[f"{planner}_cpp"] = run_ompl_cpp(exe, worlds, planner, budget, args.seed)
                log(f"{planner}_cpp: {outcomes[f'{planner}_cpp'].plans_per_s:,.1f} plans/s")
        except RuntimeError as err:
            cpp = str(err)
            for planner in ("rrtconnect", "rrtstar"):
                outcomes.pop(f"{planner}_cpp", None)
    cpp_note = (
        f"OMPL {ompl_cpp_peer.version()} (Debian libompl-dev), {' '.join(ompl_cpp_peer.FLAGS)}"
        if cpp is None
        else f"not available: {cpp}"
    )
    if cpp is not None:
        log(f"rrtconnect_cpp, rrtstar_cpp: {cpp_note}")
    rows = []
    fams = ["all", *dict.fromkeys(index["family"])]
    for name, o in outcomes.items():
        quality = path_quality(o, worlds)
        for fam in fams:
            where = np.ones(len(worlds), bool) if fam == "all" else index["family"] == fam
            rows.append(summarize(name, o, index, where, fam, quality))
    meta.update(
        worlds=len(worlds),
        families=len(fams) - 1,
        seed=args.seed,
        ompl_checker=ompl_peer.CHECKER,
        ompl_cpp=cpp_note,
        ompl_termination={
            name: f"{ompl_peer.TERMINATION}({args.ompl_cap if name.startswith('rrtconnect') else args.ompl_time})"
            for name in outcomes
            if name.startswith("rrt")
        },
        ompl_time_s=args.ompl_time,
        ompl_cap_s=args.ompl_cap,
        command="python benchmarks/suite_bench.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        wall_s=round(time.perf_counter() - t_all, 1),
        xla_flags_portfolio_rows=portfolio_flags,
        shortest_gap_max=float(np.nanmax(index["shortest_upper"] / index["shortest_lower"] - 1)),
    )
    out = Path(args.out)
    write_json(out, {"meta": meta, "rows": rows})
    md = out.with_suffix(".md")
    md.write_text(markdown(rows, meta))
    log(f"wrote {md}")
    print(md.read_text())
    for p in figures(outcomes, worlds, index, Path(args.figures), args.mode):
        log(f"wrote {p}")
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)  # skip the interpreter's teardown: ompl's nanobind bindings report (harmless) leaks there


if __name__ == "__main__":
    main()
