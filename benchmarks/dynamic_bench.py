"""Teams of robots against ORCA: success, contacts, time to goal, separation and team-steps/s per core.

    taskset -c 0 python benchmarks/dynamic_bench.py [--quick] [--out benchmarks/results-dynamic.json]

(``taskset -c 0``: every row on one core, so that per core is per core; the JSON's meta says how many
CPUs the process was allowed.)

The family ``swap_circle`` (issue 29): R robots (4, 8, 16) on a circle of
radius 4 about (5, 5), angles jittered per world (seeded), each going to the
antipodal place; radius 0.2, speed 0.1 per unit time (c = 0.1, dt = 1).
Rows, on the same worlds and one collision check (every step's relative
motion of every two robots, exact; a contact is a gap <= 0):

* ``iapf_plus_team``: ``iapf_jax.team.plan_team`` with I-APF+ (``Params(c=0.1,
  tol=0.05)``), all worlds of a size in one ``vmap`` over teams, on every
  host device (compile apart, median of repeats);
* ``orca``: ORCA (``pyrvo``, Python bindings of the RVO2 library, the peer a
  user would pick), the same radii (it plans with 0.02 more, a safety margin
  its users add) and maximum speed, a time step of 0.25 (4 per unit time,
  every one checked), the preferred velocity towards the goal at that speed
  (less near it), one world after another on one core; ``pyrvo`` is benchmark-only (``pip install --no-deps pyrvo``:
  its declared dependency ``ir-sim`` is a simulator it does not need here).

Success: every robot within tol of its goal and no contact. Time to goal /
straight line: the time the last robot arrives over the longest straight
line / speed, over successes. Team-steps/s: a row's own steps (all robots
one move; ORCA's are a quarter of a time unit) per second per core, and
simulated time per second per core (the like-for-like rate).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

from iapf_jax.process import configure

configure("paper", "float64")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import iapf_jax as ia  # noqa: E402
from iapf_jax.team import Team, make_team, plan_team  # noqa: E402

import harness  # noqa: E402
from machine import cpu_model  # noqa: E402

SPEED, RADIUS, TOL, MAX_STEPS = 0.1, 0.2, 0.05, 1200
# ORCA as its users run it: a time step of a quarter of ours (4 steps per unit time, every one recorded and
# checked) and a safety margin on the radius it plans with (contacts are checked with the true radius)
ORCA_DT, ORCA_MARGIN = 0.25, 0.02


def swap_circle(n_robots: int, n_worlds: int, seed: int) -> list[Team]:
    rng = np.random.default_rng([seed, n_robots])
    teams = []
    for _ in range(n_worlds):
        ang = np.linspace(0.0, 2 * np.pi, n_robots, endpoint=False) + rng.uniform(-0.15, 0.15, n_robots) * (
            2 * np.pi / n_robots
        )
        starts = np.stack([5 + 4 * np.cos(ang), 5 + 4 * np.sin(ang)], axis=1)
        teams.append(make_team(starts, 10.0 - starts, RADIUS, dtype=jnp.float64))
    return teams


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


def outcome(traj: np.ndarray, team: Team, seconds: float, steps: int, dt: float = 1.0) -> dict:
    goals, radii = np.asarray(team.goals), np.asarray(team.radii)
    gap = least_gap(traj, radii)
    at_goal = np.linalg.norm(traj - goals[None], axis=-1) < TOL  # (T, R)
    arrived = at_goal.any(axis=0)
    first = np.where(arrived, at_goal.argmax(axis=0), MAX_STEPS) * dt
    line = np.linalg.norm(goals - np.asarray(team.starts), axis=-1).max() / SPEED
    ok = bool(arrived.all() and gap > 0)
    return {"success": ok, "contact": bool(gap <= 0), "time_ratio": float(first.max() / line) if ok else None,
            "min_gap": gap, "seconds": seconds, "steps": steps, "sim_time": steps * dt}  # fmt: skip


def run_iapf(teams: list[Team], repeats: int) -> tuple[list[dict], float, float]:
    env = ia.make_env([0.0, 0.0], np.zeros((0, 2)), dtype=jnp.float64)
    params = ia.Params(c=SPEED, tol=TOL)
    opts = ia.Options(method="iapf_plus", max_steps=MAX_STEPS, trap_window=25, record=True)
    stacked = Team(*(jnp.stack(x) for x in zip(*teams)))
    fn = jax.jit(jax.vmap(lambda t: plan_team(t, params, env, opts)))
    t = time.perf_counter()
    res = jax.block_until_ready(fn(stacked))
    first = time.perf_counter() - t
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        res = jax.block_until_ready(fn(stacked))
        times.append(time.perf_counter() - t)
    med = statistics.median(times)
    rows = []
    for i, team in enumerate(teams):
        steps = int(res.steps[i])
        traj = np.asarray(res.trajectory[i])[: steps + 1]
        rows.append(outcome(traj, team, med / len(teams), steps))
    return rows, med, first - med


def run_orca(teams: list[Team]) -> tuple[list[dict], float]:
    import pyrvo

    rows, total = [], 0.0
    for team in teams:
        starts, goals = np.asarray(team.starts), np.asarray(team.goals)
        t = time.perf_counter()
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(ORCA_DT)
        # neighbour distance, max neighbours, time horizons (agents, obstacles), radius, max speed
        sim.set_agent_defaults(1.5, 10, 10.0, 5.0, RADIUS + ORCA_MARGIN, SPEED)
        for s in starts:
            sim.add_agent(tuple(float(v) for v in s))
        traj = [starts.copy()]
        for _step in range(int(MAX_STEPS / ORCA_DT)):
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
        traj = np.stack(traj)
        rows.append(outcome(traj, team, seconds, len(traj) - 1, ORCA_DT))
    return rows, total


def summary(rows: list[dict], seconds: float, cores: int) -> dict:
    ok = [r for r in rows if r["success"]]
    ratios = [r["time_ratio"] for r in ok]
    steps = sum(r["steps"] for r in rows)
    sim_time = sum(r["sim_time"] for r in rows)
    return {
        "sim_time_per_s_per_core": sim_time / seconds / cores,
        "success": len(ok) / len(rows),
        "contact": float(np.mean([r["contact"] for r in rows])),
        "time_ratio_median": float(np.median(ratios)) if ratios else None,
        "time_ratio_p90": float(np.percentile(ratios, 90)) if ratios else None,
        "min_gap_p10": float(np.percentile([r["min_gap"] for r in rows], 10)),
        "team_steps_per_s_per_core": steps / seconds / cores,
        "cores": cores,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="16 worlds per size, 1 repeat (about a minute)")
    ap.add_argument("--out", default="benchmarks/results-dynamic.json")
    ap.add_argument("--seed", type=int, default=2026)
    args = ap.parse_args()
    jax.config.update("jax_enable_x64", True)
    n_worlds, repeats = (16, 1) if args.quick else (64, 3)
    cores = len(jax.devices())
    print(f"CPU: {cpu_model()}, {cores} JAX host devices (the APF rows); ORCA on one core", flush=True)
    meta = {
        "cpu_model": cpu_model(),
        "jax_devices": cores,
        "cpus_allowed": len(os.sched_getaffinity(0)),
        "worlds_per_size": n_worlds,
        "seed": args.seed,
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }
    out: dict = {"meta": meta, "rows": {}}
    for n_robots in (4, 8, 16):
        teams = swap_circle(n_robots, n_worlds, args.seed)
        rows, med, compile_s = run_iapf(teams, repeats)
        # one vmapped call runs on one device (no sharding here): one core
        apf = {**summary(rows, med, 1), "compile_s": compile_s}
        try:
            orca_rows, orca_s = run_orca(teams)
            orca = summary(orca_rows, orca_s, 1)
        except ImportError:
            orca = {"not_available": "pyrvo is not installed (pip install --no-deps pyrvo)"}
        out["rows"][f"swap_circle_{n_robots}"] = {"iapf_plus_team": apf, "orca": orca}
        for name, row in (("iapf_plus_team", apf), ("orca", orca)):
            print(f"swap_circle R={n_robots} {name}: {row}", flush=True)
    harness.write_json(args.out, out)


if __name__ == "__main__":
    main()
