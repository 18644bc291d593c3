"""Where ``plan_portfolio``'s time goes: the batch, recording the reached runs again, shortcutting.

    python benchmarks/portfolio_profile.py [--suite DIR] [--repeats 2] [--top 4] [--precision float32] [--cull K]
        [--portfolio benchmarks/portfolio_train.json:K] [--out FILE.json]

Plans every world of a suite (default: the training suite of
``portfolio_train.py``, seed 7) with the default portfolio, in float64 as
``suite_bench.py``'s ``best`` does (``--precision float32``: as its
``best_float32``), and times its stages (the batch, recording again, the checks, the shortcut passes)
through its public seam ``iapf_jax.portfolio.Stages``, wrapping
them (each call ``block_until_ready``-ed): the first call (compiles) and
``--repeats`` warm ones. Prints the success, the length / shortest path and
the plans/s of the last call. ``--portfolio FILE:K`` times the first K sets
chosen in a ``portfolio_train.py`` JSON instead of the default portfolio (to
compare portfolios); ``--out`` writes the timings and the machine as JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

from iapf_jax.process import configure  # noqa: E402

configure("best", "float64")  # as `iapf run --planner best` sets them (see suite_bench.py)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from iapf_jax import Params, Status  # noqa: E402
from iapf_jax import portfolio as pf  # noqa: E402
from iapf_jax.io.suite import read_suite  # noqa: E402
from iapf_jax.layout import stack_envs  # noqa: E402

import harness  # noqa: E402  (host devices and x64 before JAX starts)

# the portfolio's compiled pieces, timed through its public seam (iapf_jax.portfolio.Stages)
STAGES = {"batch": "run", "record": "record", "check": "check", "shortcut": "shortcut", "refine": "refine"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--suite", default="benchmarks/out/suite-train-25-s7", help="a suite folder (iapf suite generate)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--top", type=int, default=pf.PortfolioOptions().top)
    ap.add_argument("--portfolio", help="FILE:K, the first K sets chosen in a portfolio_train.py JSON")
    ap.add_argument("--precision", choices=["float64", "float32"], default="float64", help="the planner's dtype")
    ap.add_argument("--out", type=Path, help="write the timings as JSON")
    ap.add_argument("--cull", type=int, default=0, help="obstacle_loop='culled' with cull_k=K (default 0: off)")
    args = ap.parse_args(argv)
    dt = jnp.float64 if args.precision == "float64" else jnp.float32
    gains = mirror = None  # the default portfolio
    if args.portfolio:
        path, _, k = args.portfolio.rpartition(":")
        rows = json.loads(Path(path).read_text())["chosen"][: int(k)]
        gains = Params(*(jnp.asarray([r[f] for r in rows], dt) for f in Params._fields))
        mirror = np.array([r["mirror"] != 0 for r in rows])
    meta = harness.machine_info(portfolio=args.portfolio or "default", top=args.top, precision=args.precision)
    spent: dict[str, float] = {}
    calls = []

    def timed(name, fn):
        def call(*a, **k):
            t = time.perf_counter()
            out = jax.block_until_ready(fn(*a, **k))
            spent[name] = spent.get(name, 0.0) + time.perf_counter() - t
            return out

        return call

    default = pf.Stages()
    stages = pf.Stages(**{field: timed(name, getattr(default, field)) for name, field in STAGES.items()})
    worlds, index = read_suite(args.suite)
    starts = jnp.asarray(np.stack([w.start for w in worlds]), dt)
    env = stack_envs([w.env(dt) for w in worlds])
    opts = dataclasses.replace(pf.PORTFOLIO_OPTIONS, max_steps=5000)
    if args.cull:
        opts = dataclasses.replace(opts, obstacle_loop="culled", cull_k=args.cull)
    settings = pf.PortfolioOptions(top=args.top)
    for rep in range(args.repeats + 1):
        spent.clear()
        t = time.perf_counter()
        res = pf.plan_portfolio(starts, env, gains, opts, settings, mirror=mirror, stages=stages)
        total = time.perf_counter() - t
        parts = ", ".join(f"{k} {v:.2f} s" for k, v in spent.items())
        label = "first (compiles)" if rep == 0 else "warm"
        print(f"{label}: {total:.2f} s ({parts}); {len(worlds) / total:.1f} plans/s", flush=True)
        calls.append({"call": label, "total_s": total, **{f"{k}_s": v for k, v in spent.items()}})
    ok = res.status == Status.REACHED
    ratio = res.length / index["shortest_lower"]
    quality = {
        "success": float(ok.mean()),
        "median": float(np.median(ratio[ok])),
        "p90": float(np.quantile(ratio[ok], 0.9)),
        "steps_per_world": float(np.asarray(res.steps).sum() / len(worlds)),
    }
    print(
        f"success {quality['success']:.3f}, length / shortest median {quality['median']:.4f}, "
        f"p90 {quality['p90']:.4f}; {quality['steps_per_world']:.0f} batch steps per world"
    )
    if args.out:
        harness.write_json(args.out, {"meta": {**meta, "worlds": len(worlds)}, "calls": calls, **quality})
    return 0


if __name__ == "__main__":
    main()
