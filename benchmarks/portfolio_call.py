"""One ``plan_portfolio`` call over many suite worlds, as ``--planner best`` runs it: the median wall time
of a warm call (compile apart), and, with ``--profile``, where it goes (cProfile, by own time).

The suite's families (seed 2026, ``--n`` worlds each), float64, the default portfolio and margin, in a
process set up as ``iapf run --planner best`` (its XLA flags):

    python benchmarks/portfolio_call.py [--n 125] [--repeats 3] [--suite DIR] [--profile] [--cull K [--cull-every R]]
        [--precision float64|float32]

``--suite DIR`` (``iapf suite generate``) plans that suite's worlds and prints the length / shortest-path
ratios (median, p90) and the least clearance (p10). ``--cull K``: the runs with ``obstacle_loop="culled"``
and ``cull_k=K`` (a neighbour list of K obstacles chosen every R moves). ``--precision float32``: the
worlds, gains and options in float32 (x64 stays on, as in ``iapf run --precision float32``). ``--guide``:
with the coarse guide's pass (``PortfolioOptions(guide=True)``, ``iapf run --planner best``'s default).
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import pstats
import statistics
import time

from iapf_jax.process import configure

configure("best", "float64")  # before JAX starts: the flags of `iapf run --planner best`

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import iapf_jax as ia  # noqa: E402
from iapf_jax.io.suite import read_suite  # noqa: E402
from iapf_jax.portfolio import PORTFOLIO_OPTIONS, PortfolioOptions, default_gains, default_mirror  # noqa: E402

from machine import cpu_model  # noqa: E402  (beside this file; harness would set the paper profile)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=125, help="worlds per family (default 125: 1,000 worlds)")
    ap.add_argument("--repeats", type=int, default=3, help="timed calls after the warm-up (default 3)")
    ap.add_argument("--profile", action="store_true", help="also profile one call (cProfile, own time)")
    ap.add_argument("--suite", help="a suite folder (iapf suite generate) instead of --n: length ratios too")
    ap.add_argument("--cull", type=int, default=0, help="neighbour list of K obstacles (default 0: the full sum)")
    ap.add_argument("--cull-every", type=int, default=8, help="moves between neighbour lists (default 8)")
    ap.add_argument("--precision", choices=["float64", "float32"], default="float64")
    ap.add_argument("--guide", action="store_true", help="PortfolioOptions(guide=True): the coarse guide's pass")
    args = ap.parse_args()
    jax.config.update("jax_enable_x64", True)
    dt = jnp.float64 if args.precision == "float64" else jnp.float32
    if args.suite:  # with its shortest-path bounds
        ws, index = read_suite(args.suite)
        shortest = np.asarray(index["shortest_lower"])
    else:
        ws, shortest = ia.generate(list(ia.worlds.FAMILIES), args.n, seed=2026), None
    starts = jnp.asarray(np.stack([w.start for w in ws]), dt)
    env = ia.stack_envs([w.env(dt) for w in ws])
    opts = dataclasses.replace(PORTFOLIO_OPTIONS, max_steps=5000)
    if args.cull:
        opts = dataclasses.replace(opts, obstacle_loop="culled", cull_k=args.cull, cull_every=args.cull_every)
    gains, mirror = default_gains(dt), default_mirror()

    def call():
        return ia.plan_portfolio(starts, env, gains, opts, PortfolioOptions(guide=args.guide), mirror=mirror)

    t = time.perf_counter()
    res = call()
    first = time.perf_counter() - t
    times = []
    for _ in range(args.repeats):
        t = time.perf_counter()
        call()
        times.append(time.perf_counter() - t)
    med = statistics.median(times)
    print(f"CPU: {cpu_model()}, {len(jax.devices())} host devices; {len(ws)} worlds, {args.precision}")
    print(f"first call {first:.1f} s (compile included); warm: median {med:.3f} s of {args.repeats} "
          f"(min {min(times):.3f}, max {max(times):.3f}), {len(ws) / med:,.0f} plans/s; "
          f"reached {np.mean(res.status == ia.Status.REACHED):.1%}; "
          f"guided answers {np.sum(res.winner <= -2)}")  # fmt: skip
    if shortest is not None:
        ratio = np.asarray(res.length) / shortest
        ok = np.isfinite(ratio)
        print(f"length / shortest: median {np.median(ratio[ok]):.4f}, p90 {np.percentile(ratio[ok], 90):.4f}; "
              f"least clearance p10 {np.percentile(np.asarray(res.clearance)[ok], 10):.4f}")  # fmt: skip
    if args.profile:
        prof = cProfile.Profile()
        prof.enable()
        call()
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(15)


if __name__ == "__main__":
    main()
