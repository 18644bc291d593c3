"""Maps the classic families lack (rooms, mazes, cups of any orientation, detours, mixed, scaled fields,
ends anywhere): ``--planner best`` with and without the coarse guide, per family, against the true
shortest path.

    taskset -c 0 python benchmarks/any_map.py --suite benchmarks/out/suite-anymap-s2026 \\
        --out benchmarks/results-any-map.json

The suite (``iapf suite generate --family rooms,maze,... --seed 2026``, with its shortest-path bounds) is
read whole; each family's worlds go in one ``plan_portfolio`` call, as ``iapf run --planner best`` plans
(float32, its XLA flags, the default portfolio and margin 0.1), once without and once with
``PortfolioOptions(guide=True)``: warm-up first (compile apart), then the median of ``--repeats`` calls.
Success: a path found (every segment more than the margin from every disc, exact). Ratio: length over
the suite's lower bound on the shortest path (which keeps no margin: never flattering). Per core: the
process is meant to run on one core (taskset); ``cores`` in the JSON says how many it could use.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import time

from iapf_jax.process import configure

configure("best", "float32")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import iapf_jax as ia  # noqa: E402
from iapf_jax.io.suite import read_suite  # noqa: E402
from iapf_jax.portfolio import PORTFOLIO_OPTIONS, PortfolioOptions, default_gains, default_mirror  # noqa: E402
from iapf_jax.portfolio.guided import GUIDE, LED  # noqa: E402

from machine import cpu_model  # noqa: E402


def row(ws, lower, guide: bool, repeats: int) -> dict:
    dt = jnp.float32
    starts = jnp.asarray(np.stack([w.start for w in ws]), dt)
    env = ia.stack_envs([w.env(dt) for w in ws])
    opts = dataclasses.replace(PORTFOLIO_OPTIONS, max_steps=5000)
    settings = PortfolioOptions(guide=guide)

    def call():
        return ia.plan_portfolio(starts, env, default_gains(dt), opts, settings, mirror=default_mirror())

    t = time.perf_counter()
    res = call()
    first = time.perf_counter() - t
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        call()
        times.append(time.perf_counter() - t)
    med = statistics.median(times)
    ok = res.status == ia.Status.REACHED
    ratio = np.asarray(res.length)[ok] / lower[ok]
    cores = len(os.sched_getaffinity(0))
    return {
        "worlds": len(ws),
        "success": float(ok.mean()),
        "ratio_median": float(np.median(ratio)) if ok.any() else None,
        "ratio_p90": float(np.percentile(ratio, 90)) if ok.any() else None,
        "clearance_p10": float(np.percentile(np.asarray(res.clearance)[ok], 10)) if ok.any() else None,
        "guided_field": int(np.sum(res.winner == LED)),
        "guided_polyline": int(np.sum(res.winner == GUIDE)),
        "seconds": med,
        "first_call_s": first,
        "plans_per_s_per_core": len(ws) / med / cores,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", required=True)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    jax.config.update("jax_enable_x64", True)
    ws, index = read_suite(args.suite)
    lower = np.asarray(index["shortest_lower"], float)
    fams = list(dict.fromkeys(w.family for w in ws))
    meta = {"cpu": cpu_model(), "device": jax.devices()[0].device_kind, "precision": "float32",
            "cores": len(os.sched_getaffinity(0)), "suite": args.suite}  # fmt: skip
    print(json.dumps(meta))
    rows = []
    for f in fams:
        sel = np.array([w.family == f for w in ws])
        sub = [w for w, s in zip(ws, sel) if s]
        for guide in (False, True):
            r = {"family": f, "planner": "best+guide" if guide else "best", **row(sub, lower[sel], guide, args.repeats)}
            rows.append(r)
            med = "-" if r["ratio_median"] is None else f"{r['ratio_median']:.3f}"
            p90 = "-" if r["ratio_p90"] is None else f"{r['ratio_p90']:.3f}"
            rate, first = r["plans_per_s_per_core"], r["first_call_s"]
            won = f"led {r['guided_field']:3d} guide {r['guided_polyline']:3d}"
            print(f"{f:10s} {r['planner']:10s} success {r['success']:6.1%}  ratio {med} / p90 {p90}  {won}  "
                  f"{rate:7.1f} plans/s/core  first {first:.1f} s", flush=True)  # fmt: skip
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"meta": meta, "rows": rows}, fh, indent=1)


if __name__ == "__main__":
    main()
