"""Worlds that move: one robot among moving discs, and teams against ORCA and the social force model.

    taskset -c 0 python benchmarks/dynamic_bench.py [--quick] [--out benchmarks/results-dynamic.json]

(``taskset -c 0``: every row on one core, so that per core is per core; the JSON's meta says how many
CPUs the process was allowed.) ``--quick``: 16 worlds per family and size, one repeat (a few minutes).

The worlds are :mod:`iapf_jax.motion_worlds`' families, seed 2027 (the velocity-aware method's one
constant was chosen on seed 2026). Robot speed 0.1 per unit time (c = 0.1, dt = 1), tol 0.05.

One robot among moving discs (``crossing``, ``oncoming``, ``gate``), rows:

* ``iapf``: the paper's I-APF with E6's gains (c and tol as above);
* ``iapf_plus``, ``iapf_dynamic`` (the velocity-aware method): ``Params(c=0.1, tol=0.05)``;
  these three: every world of a family in one ``vmap``, one device, compile apart, median of repeats;
* ``static_replan``: ``plan_portfolio`` (what ``--planner best`` runs, here in float64) on the world
  frozen at the time, replanned every 10 steps (all worlds in one call), the path followed at c per step:
  the static planner used as a replanner.

Teams (``swap_circle`` R = 4, 8, 16; ``corridor_pass`` and ``team_clutter`` R = 8, 16), rows:

* ``iapf_plus_team``: ``iapf_jax.team.plan_team`` with I-APF+, every team of a size in one ``vmap``;
* ``orca``: ORCA (``pyrvo``, Python bindings of the RVO2 library, the peer a user would pick), the same
  radii (it plans with 0.02 more, a safety margin its users add), the same maximum speed, a time step of
  0.25 (4 per unit time, every one checked), the preferred velocity towards the goal at that speed (less
  near it), the discs as RVO2 obstacles (a 16-gon around each, its users' way), one world after another;
  ``pyrvo`` is benchmark-only (``pip install --no-deps pyrvo``: its declared dependency ``ir-sim`` is a
  simulator it does not need here);
* ``social_force``: ``pysocialforce`` (the extended social force model, Helbing and Molnar 1998,
  Moussaid et al. 2010) with its default parameters, in its own units: a pedestrian walks 1.3 m/s, so
  one of our time units is 1/13 s of its time, our lengths its metres; its time step 0.25 of ours; the
  discs as its line obstacles (each disc's 16-gon edges); group forces off (no groups); its stop rule
  (within 0.5 m of the goal, hard-coded) at our tolerance; one world after another, on the first 16
  worlds of each size (it is the slowest row). ``pip install pysocialforce toml`` (benchmark-only).

Every row's paths are checked the same way, exactly: every step's relative motion of every two robots
and of every robot and every disc (moving discs: ``potentials.swept_clearance``; a contact is a gap <=
0). Success: every robot within tol of its goal and no contact. Time ratio: when the last robot arrives
over the straight-line time bound (``motion_worlds``: the longest straight line / speed). Rates: plans
(one-robot worlds) or simulated time units (teams) per second per core.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import time
import tomllib

from iapf_jax.process import configure

configure("paper", "float64")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import iapf_jax as ia  # noqa: E402
from iapf_jax import potentials as pot  # noqa: E402
from iapf_jax.io.config import config_dir  # noqa: E402
from iapf_jax.layout import pad_env, stack_envs  # noqa: E402
from iapf_jax.motion_worlds import DT, SPEED, MovingWorld, generate_motion  # noqa: E402
from iapf_jax.portfolio import PORTFOLIO_OPTIONS, PortfolioOptions, default_gains, default_mirror  # noqa: E402
from iapf_jax.team import Team, plan_team  # noqa: E402

import harness  # noqa: E402
from machine import cpu_model  # noqa: E402

TOL, MAX_STEPS, TEAM_STEPS = 0.05, 1500, 1200
# ORCA as its users run it: a time step of a quarter of ours (4 steps per unit time, every one recorded and
# checked) and a safety margin on the radius it plans with (contacts are checked with the true radius)
ORCA_DT, ORCA_MARGIN = 0.25, 0.02
SFM_SPEED = 1.3  # the social force model's walking speed (m/s): one of our time units is SPEED / 1.3 s of its
REPLAN_EVERY = 10
SFM_WORLDS = 16  # worlds per size for the social force row (the first of the same worlds)
POLYGON = 16
ONE_ROBOT = ("crossing", "oncoming", "gate")
TEAMS = (("swap_circle", (4, 8, 16)), ("corridor_pass", (8, 16)), ("team_clutter", (8, 16)))


# ---------------------------------------------------------------------------------------------- checks
def least_gap(traj: np.ndarray, radii: np.ndarray) -> float:
    """Exact least gap of every two robots over every step of ``traj`` (T, R, 2)."""
    p0, p1 = traj[:-1], traj[1:]
    a = p0[:, :, None] - p0[:, None]
    d = (p1 - p0)[:, :, None] - (p1 - p0)[:, None]
    dd = np.sum(d * d, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(dd > 0, np.clip(-np.sum(a * d, axis=-1) / np.where(dd > 0, dd, 1.0), 0.0, 1.0), 0.0)
    gap = np.linalg.norm(a + k[..., None] * d, axis=-1) - radii[:, None] - radii[None]
    r = len(radii)
    gap[:, np.arange(r), np.arange(r)] = np.inf
    return float(gap.min()) if len(gap) else float("inf")


def disc_gap(traj: np.ndarray, env, radii: np.ndarray, dt: float) -> float:
    """Exact least gap of every robot's move of ``traj`` (T, R, 2; step k at time k dt) to every disc of
    ``env`` moving as it does (``potentials.swept_clearance``), less the robot's radius."""
    if not np.shape(env.obstacles)[0] or len(traj) < 2:
        return float("inf")
    p0, p1 = jnp.asarray(traj[:-1]), jnp.asarray(traj[1:])
    t0 = jnp.arange(len(traj) - 1, dtype=p0.dtype) * dt
    f = jax.vmap(jax.vmap(lambda a, b, t: pot.swept_clearance(a[0], a[1], b[0], b[1], env, t, t + dt), (0, 0, None)))
    gaps = np.asarray(_jit_gap(f, p0, p1, t0)) - radii[None]
    return float(gaps.min())


def _jit_gap(f, p0, p1, t0):
    return f(p0, p1, t0)


def outcome(traj: np.ndarray, world: MovingWorld, env, seconds: float, steps: int, dt: float = DT) -> dict:
    """One run's record: ``traj`` (T, R, 2), step k at time k dt."""
    goals, radii = world.goals, world.radii
    gap = min(least_gap(traj, radii), disc_gap(traj, env, radii, dt))
    at_goal = np.linalg.norm(traj - goals[None], axis=-1) < TOL + 1e-9  # (T, R)
    arrived = at_goal.any(axis=0)
    first = np.where(arrived, at_goal.argmax(axis=0), len(traj)) * dt
    ok = bool(arrived.all() and gap > 0)
    length = float(np.sum(np.linalg.norm(np.diff(traj, axis=0), axis=-1)))
    return {"success": ok, "contact": bool(gap <= 0), "min_gap": gap, "seconds": seconds, "steps": steps,
            "time_ratio": float(first.max() / world.time_lower.max()) if ok else None,
            "length_ratio": length / float(world.straight.sum()) if ok else None,
            "sim_time": steps * dt}  # fmt: skip


def summary(rows: list[dict], seconds: float, cores: int = 1) -> dict:
    ok = [r for r in rows if r["success"]]
    ratios = [r["time_ratio"] for r in ok]
    lengths = [r["length_ratio"] for r in ok]
    return {
        "worlds": len(rows),
        "success": len(ok) / len(rows),
        "contact": float(np.mean([r["contact"] for r in rows])),
        "time_ratio_median": float(np.median(ratios)) if ratios else None,
        "time_ratio_p90": float(np.percentile(ratios, 90)) if ratios else None,
        "length_ratio_median": float(np.median(lengths)) if lengths else None,
        "min_gap_p10": float(np.percentile([r["min_gap"] for r in rows], 10)),
        "plans_per_s_per_core": len(rows) / seconds / cores,
        "sim_time_per_s_per_core": sum(r["sim_time"] for r in rows) / seconds / cores,
        "cores": cores,
    }


def timed(fn, repeats: int):
    t = time.perf_counter()
    out = jax.block_until_ready(fn())
    first = time.perf_counter() - t
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = jax.block_until_ready(fn())
        times.append(time.perf_counter() - t)
    med = statistics.median(times)
    return out, med, first - med


def stacked_env(worlds: list[MovingWorld]):
    n = max(len(w.obstacles) for w in worlds)
    return stack_envs([pad_env(w.env(jnp.float64), n) for w in worlds])


# ---------------------------------------------------------------------------------------------- one robot
def paper_gains() -> ia.Params:
    raw = dict(tomllib.loads((config_dir("paper") / "e6.toml").read_text())["params"])
    raw.pop("max_steps")
    return ia.Params(**{**{k: float(v) for k, v in raw.items()}, "c": SPEED * DT, "tol": TOL})


def run_field(worlds: list[MovingWorld], method: str, params: ia.Params, repeats: int) -> tuple[dict, float]:
    env = stacked_env(worlds)
    starts = jnp.asarray(np.stack([w.starts[0] for w in worlds]))
    opts = ia.Options(method=method, max_steps=MAX_STEPS, record=True)
    fn = jax.jit(jax.vmap(lambda s, e: ia.plan(s, params, e, opts)))
    res, med, compile_s = timed(lambda: fn(starts, env), repeats)
    rows = []
    for i, w in enumerate(worlds):
        steps = int(res.steps[i])
        traj = np.asarray(res.trajectory[i][: steps + 1])[:, None]
        rows.append(outcome(traj, w, w.env(jnp.float64), med / len(worlds), steps))
    return {**summary(rows, med), "compile_s": compile_s}, med


def _advance(path: np.ndarray, at: np.ndarray, dist: float) -> np.ndarray:
    """The point ``dist`` along the polyline ``path`` from its start (its end past the length)."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    if dist >= cum[-1] or len(path) < 2:
        return path[-1]
    k = int(np.searchsorted(cum, dist, side="right") - 1)
    return path[k] + (dist - cum[k]) / max(seg[k], 1e-300) * (path[k + 1] - path[k])


def run_static_replan(worlds: list[MovingWorld]) -> dict:
    """``--planner best`` on the world frozen every REPLAN_EVERY steps (all worlds in one call)."""
    c = SPEED * DT
    env = stacked_env(worlds)
    gains, mirror = default_gains(jnp.float64), default_mirror()
    opts = dataclasses.replace(PORTFOLIO_OPTIONS, max_steps=MAX_STEPS)
    pos = np.stack([w.starts[0] for w in worlds])
    goals = np.stack([w.goals[0] for w in worlds])
    traj = [pos.copy()]
    done = np.zeros(len(worlds), bool)
    plan = [None] * len(worlds)
    seconds, compile_s = 0.0, None
    for step in range(MAX_STEPS):
        if done.all():
            break
        if step % REPLAN_EVERY == 0:
            now = jnp.asarray(step * DT, jnp.float64)
            frozen = jax.vmap(pot.at_time, (0, None))(env, now)
            frozen = frozen._replace(velocity=None, times=None, waypoints=None, dt=None)
            t = time.perf_counter()
            res = ia.plan_portfolio(jnp.asarray(pos), frozen, gains, opts, PortfolioOptions(), tol=TOL, mirror=mirror)
            spent = time.perf_counter() - t
            if compile_s is None:  # the first call compiles: timed again below, warm
                compile_s = spent
                t = time.perf_counter()
                res = ia.plan_portfolio(
                    jnp.asarray(pos), frozen, gains, opts, PortfolioOptions(), tol=TOL, mirror=mirror
                )
                spent = time.perf_counter() - t
                compile_s -= spent
            seconds += spent
            plan = [res.path(i) if len(res.path(i)) else None for i in range(len(worlds))]
            walked = np.zeros(len(worlds))
        for i in range(len(worlds)):
            if done[i]:
                continue
            if plan[i] is None:  # no path on the frozen world: wait
                continue
            walked[i] += c
            pos[i] = _advance(plan[i], pos[i], walked[i])
            if np.linalg.norm(pos[i] - goals[i]) < TOL:
                done[i] = True
        traj.append(pos.copy())
    traj_a = np.stack(traj)  # (T, W, 2)
    rows = []
    for i, w in enumerate(worlds):
        t_i = traj_a[:, i]
        arrived = np.nonzero(np.linalg.norm(t_i - w.goals[0], axis=1) < TOL)[0]
        end = int(arrived[0]) if len(arrived) else len(t_i) - 1
        rows.append(outcome(t_i[: end + 1, None], w, w.env(jnp.float64), seconds / len(worlds), end))
    return {**summary(rows, seconds), "compile_s": compile_s, "replan_every": REPLAN_EVERY}


# ---------------------------------------------------------------------------------------------- teams
def run_team(worlds: list[MovingWorld], repeats: int) -> dict:
    env = stacked_env(worlds)
    params = ia.Params(c=SPEED * DT, tol=TOL)
    opts = ia.Options(method="iapf_plus", max_steps=TEAM_STEPS, trap_window=25, record=True)
    stacked = Team(*(jnp.stack(x) for x in zip(*(w.make_team(jnp.float64) for w in worlds))))
    fn = jax.jit(jax.vmap(lambda t, e: plan_team(t, params, e, opts)))
    res, med, compile_s = timed(lambda: fn(stacked, env), repeats)
    rows = []
    for i, w in enumerate(worlds):
        steps = int(res.steps[i])
        traj = np.asarray(res.trajectory[i])[: steps + 1]
        rows.append(outcome(traj, w, w.env(jnp.float64), med / len(worlds), steps))
    return {**summary(rows, med), "compile_s": compile_s}


def polygon(x, y, r, n=POLYGON) -> list[tuple[float, float]]:
    """A counterclockwise ``n``-gon around the disc (x, y, r) (its edges outside the disc)."""
    a = np.arange(n) * 2 * np.pi / n
    R = r / np.cos(np.pi / n)
    return [(float(x + R * np.cos(t)), float(y + R * np.sin(t))) for t in a]


def run_orca(worlds: list[MovingWorld]) -> dict:
    import pyrvo

    rows, total = [], 0.0
    for w in worlds:
        starts, goals, radii = w.starts, w.goals, w.radii
        t = time.perf_counter()
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(ORCA_DT)
        # neighbour distance, max neighbours, time horizons (agents, obstacles), radius, max speed
        sim.set_agent_defaults(1.5, 10, 10.0, 5.0, float(radii.max()) + ORCA_MARGIN, SPEED)
        for k, sp in enumerate(starts):
            sim.add_agent(tuple(float(v) for v in sp))
            sim.set_agent_radius(k, float(radii[k]) + ORCA_MARGIN)
        for x, y, r in w.obstacles:
            sim.add_obstacle(polygon(x, y, r))
        if len(w.obstacles):
            sim.process_obstacles()
        traj = [starts.copy()]
        for _step in range(int(TEAM_STEPS / ORCA_DT)):
            pos = np.array([sim.get_agent_position(i).to_tuple() for i in range(len(starts))])
            to_goal = goals - pos
            dist = np.linalg.norm(to_goal, axis=1)
            if np.all(dist < TOL):
                break
            speed = np.minimum(SPEED, dist / ORCA_DT)[:, None]  # at most the speed, not past the goal
            pref = np.where(dist[:, None] > 0, to_goal / np.maximum(dist, 1e-12)[:, None] * speed, 0.0)
            for i, v in enumerate(pref):
                sim.set_agent_pref_velocity(i, (float(v[0]), float(v[1])))
            sim.do_step()
            traj.append(np.array([sim.get_agent_position(i).to_tuple() for i in range(len(starts))]))
        seconds = time.perf_counter() - t
        total += seconds
        traj_a = np.stack(traj)
        rows.append(outcome(traj_a, w, w.env(jnp.float64), seconds, len(traj_a) - 1, ORCA_DT))
    return summary(rows, total)


def _social_force_model():
    """pysocialforce's Simulator class and a config file of its defaults with group forces off (no groups
    here), and its pedestrians' stop rule ("arrived" within 0.5 m, hard-coded in ``PedState.step``) at our
    tolerance instead: the one change to its code, so that it is judged by the same arrival test."""
    import logging
    import tempfile
    from importlib.resources import files

    import pysocialforce as psf
    from pysocialforce import scene
    from pysocialforce.utils import stateutils

    logging.getLogger().setLevel(logging.WARNING)  # its import sets the root logger to DEBUG (numba floods it)

    def step(self, force, groups=None):  # PedState.step, its 0.5 m stop rule at TOL
        desired = self.capped_velocity(self.vel() + self.step_width * force, self.max_speeds)
        desired[stateutils.desired_directions(self.state)[1] < TOL] = [0, 0]
        nxt = self.state
        nxt[:, 0:2] += desired * self.step_width
        nxt[:, 2:4] = desired
        self.update(nxt, self.groups if groups is None else groups)

    scene.PedState.step = step
    text = (files("pysocialforce") / "config" / "default.toml").read_text()
    cfg = tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False)
    # its line obstacles become points every 1 / resolution (a top-level key, read by its EnvState): 100 a
    # unit, so that a small disc's edges get points (at its 10, an edge under 0.1 long got none and failed)
    cfg.write("resolution = 100.0\n" + text.replace("enable_group = true", "enable_group = false"))
    cfg.close()
    return psf.Simulator, cfg.name


def run_social_force(worlds: list[MovingWorld]) -> dict:
    simulator, config = _social_force_model()
    scale = SFM_SPEED / SPEED  # its metres per second over our units per time unit: lengths alike
    sfm_dt = ORCA_DT / scale  # its seconds per step: a quarter of our time unit
    rows, total = [], 0.0
    for w in worlds:
        starts, goals = w.starts, w.goals
        d = goals - starts
        v0 = d / np.linalg.norm(d, axis=1, keepdims=True) * SFM_SPEED / 1.3  # its max speed: 1.3 x initial
        state = np.concatenate([starts, v0, goals], axis=1)
        edges = []
        for x, y, r in w.obstacles:
            pts = polygon(x, y, r)
            edges += [[a[0], b[0], a[1], b[1]] for a, b in zip(pts, pts[1:] + pts[:1])]
        t = time.perf_counter()
        sim = simulator(state, groups=None, obstacles=edges or None, config_file=config)
        sim.peds.step_width = sfm_dt
        traj = [starts.copy()]
        for _step in range(int(TEAM_STEPS / ORCA_DT)):
            sim.step()
            pos = sim.peds.pos().copy()
            traj.append(pos)
            if np.all(np.linalg.norm(pos - goals, axis=1) < TOL):
                break
        seconds = time.perf_counter() - t
        total += seconds
        traj_a = np.stack(traj)
        rows.append(outcome(traj_a, w, w.env(jnp.float64), seconds, len(traj_a) - 1, ORCA_DT))
    return summary(rows, total)


def peer(fn, worlds, missing: str) -> dict:
    try:
        return fn(worlds)
    except ImportError:
        return {"not_available": missing}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="16 worlds per family and size, 1 repeat")
    ap.add_argument("--out", default="benchmarks/results-dynamic.json")
    ap.add_argument("--seed", type=int, default=2027)
    ap.add_argument("--only", choices=["moving", "teams"], default=None, help="one half of the benchmark")
    ap.add_argument("--teams", default=",".join(f for f, _ in TEAMS), help="team families (comma-separated)")
    args = ap.parse_args()
    jax.config.update("jax_enable_x64", True)
    n_worlds, repeats = (16, 1) if args.quick else (64, 3)
    print(f"CPU: {cpu_model()}, {len(jax.devices())} JAX host devices; every row on one device", flush=True)
    meta = {
        "cpu_model": cpu_model(),
        "jax_devices": len(jax.devices()),
        "cpus_allowed": len(os.sched_getaffinity(0)),
        "worlds_per_family": n_worlds,
        "seed": args.seed,
        "speed": SPEED,
        "dt": DT,
        "tol": TOL,
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }
    out: dict = {"meta": meta, "rows": {}}
    if args.only != "teams":
        for fam in ONE_ROBOT:
            worlds = generate_motion([fam], n_worlds, args.seed)
            rows = {}
            for name, method, params in (
                ("iapf", "iapf", paper_gains()),
                ("iapf_plus", "iapf_plus", ia.Params(c=SPEED * DT, tol=TOL)),
                ("iapf_dynamic", "iapf_dynamic", ia.Params(c=SPEED * DT, tol=TOL)),
            ):
                rows[name], _ = run_field(worlds, method, params, repeats)
            rows["static_replan"] = run_static_replan(worlds)
            out["rows"][fam] = rows
            for name, row in rows.items():
                print(f"{fam} {name}: {row}", flush=True)
    if args.only != "moving":
        for fam, sizes in TEAMS:
            if fam not in args.teams.split(","):
                continue
            for n_robots in sizes:
                worlds = generate_motion([fam], n_worlds, args.seed, n_robots)
                rows = {"iapf_plus_team": run_team(worlds, repeats)}
                rows["orca"] = peer(run_orca, worlds, "pyrvo is not installed (pip install --no-deps pyrvo)")
                # the social force model is the slowest row (about 5 s a world of 8 robots): its first worlds
                rows["social_force"] = peer(run_social_force, worlds[:SFM_WORLDS], "pip install pysocialforce toml")
                out["rows"][f"{fam}_{n_robots}"] = rows
                for name, row in rows.items():
                    print(f"{fam} R={n_robots} {name}: {row}", flush=True)
    harness.write_json(args.out, out)


if __name__ == "__main__":
    main()
