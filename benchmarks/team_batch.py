"""Batches of teams: the lane pool (a team to a lane, plan_batch's default) against jax.vmap(plan_team).

Seeded motion-suite worlds (iapf_jax.motion_worlds), B teams per family and
robot count, float64, I-APF+ with the dynamic benchmark's settings. Both
engines are timed interleaved in one process (warm-up first, compile apart,
block_until_ready, median of --repeats); the figure is team-steps per second
(the sum of every team's steps over the wall time) and the pool's ratio to
vmap. Statuses of the two engines are compared: a team whose outcome changes
with the batch width (XLA's rounding for that width) is counted, not hidden.

    taskset -c 0 python benchmarks/team_batch.py --out benchmarks/results-team-batch.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from iapf_jax.process import configure

configure("paper", "float64")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import iapf_jax as ia  # noqa: E402
from iapf_jax.batch import auto_team_lanes, plan_team_batch  # noqa: E402
from iapf_jax.layout import pad_env, stack_envs  # noqa: E402
from iapf_jax.motion_worlds import DT, SPEED, generate_motion  # noqa: E402
from iapf_jax.team import Team  # noqa: E402

from machine import cpu_model  # noqa: E402

CASES = "swap_circle:8,swap_circle:16,corridor_pass:8,team_clutter:8,team_clutter:16"


def case(family: str, robots: int, b: int, seed: int, repeats: int, lanes: list[int | None]) -> dict:
    worlds = generate_motion([family], b, seed, robots=robots)
    n = max(len(w.obstacles) for w in worlds)
    env = stack_envs([pad_env(w.env(jnp.float64), n) for w in worlds])
    teams = Team(*(jnp.stack(x) for x in zip(*(w.make_team(jnp.float64) for w in worlds))))
    params = ia.Params(c=SPEED * DT, tol=0.05)
    opts = ia.Options(method="iapf_plus", max_steps=1200, trap_window=25)
    runs = {"vmap": lambda: plan_team_batch(teams, params, env, opts, engine="vmap")}
    for w in lanes:
        runs[f"pool/{w or 'auto'}"] = lambda w=w: plan_team_batch(teams, params, env, opts, lanes=w)
    out, times = {}, {k: [] for k in runs}
    for k, fn in runs.items():  # compile and warm up
        t = time.perf_counter()
        out[k] = jax.block_until_ready(fn())
        times[k].append(time.perf_counter() - t)
    compile_s = {k: v.pop() for k, v in times.items()}
    for _ in range(repeats):  # interleaved
        for k, fn in runs.items():
            t = time.perf_counter()
            jax.block_until_ready(fn())
            times[k].append(time.perf_counter() - t)
    steps = int(np.sum(np.asarray(out["vmap"].steps)))
    row = {
        "family": family,
        "robots": robots,
        "teams": b,
        "obstacles": n,
        "auto_lanes": auto_team_lanes(robots, n),
        "team_steps": steps,
        "longest": int(np.max(np.asarray(out["vmap"].steps))),
    }
    base = statistics.median(times["vmap"])
    for k in runs:
        med = statistics.median(times[k])
        row[k] = {
            "median_s": med,
            "compile_s": compile_s[k] - med,
            "team_steps_per_s": float(np.sum(np.asarray(out[k].steps))) / med,
            "vs_vmap": base / med,
            "status_differs": int(np.sum(np.asarray(out[k].status) != np.asarray(out["vmap"].status))),
        }
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--teams", type=int, default=64, help="teams per case")
    ap.add_argument("--seed", type=int, default=2027)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--lanes", default="auto", help="pool widths to try, comma-separated ('auto': the default)")
    ap.add_argument("--cases", default=CASES, help="family:robots, comma-separated")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    lanes = [None if x == "auto" else int(x) for x in args.lanes.split(",")]
    meta = {
        "cpu": cpu_model(),
        "device": jax.devices()[0].device_kind,
        "precision": "float64",
        "cores": 1,
        "teams": args.teams,
        "seed": args.seed,
        "repeats": args.repeats,
    }
    print(json.dumps(meta))
    rows = []
    for family, robots in ((f, int(r)) for f, r in (c.split(":") for c in args.cases.split(","))):
        row = case(family, robots, args.teams, args.seed, args.repeats, lanes)
        rows.append(row)
        pools = ", ".join(f"{k} {row[k]['vs_vmap']:.2f}x ({row[k]['status_differs']} differ)" for k in row if "/" in k)
        print(f"{family:14s} R={robots:2d}: vmap {row['vmap']['team_steps_per_s']:9.0f} team-steps/s; {pools}")
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"meta": meta, "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
