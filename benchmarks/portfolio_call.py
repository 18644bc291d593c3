"""One ``plan_portfolio`` call over many suite worlds, as ``--planner best`` runs it: the median wall time
of a warm call (compile apart), and, with ``--profile``, where it goes (cProfile, by own time).

The suite's families (seed 2026, ``--n`` worlds each), float64, the default portfolio and margin, in a
process set up as ``iapf run --planner best`` (its XLA flags):

    python benchmarks/portfolio_call.py [--n 125] [--repeats 3] [--profile]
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
from iapf_jax.portfolio import PORTFOLIO_OPTIONS, PortfolioOptions, default_gains, default_mirror  # noqa: E402

from machine import cpu_model  # noqa: E402  (beside this file; harness would set the paper profile)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=125, help="worlds per family (default 125: 1,000 worlds)")
    ap.add_argument("--repeats", type=int, default=3, help="timed calls after the warm-up (default 3)")
    ap.add_argument("--profile", action="store_true", help="also profile one call (cProfile, own time)")
    args = ap.parse_args()
    jax.config.update("jax_enable_x64", True)
    ws = ia.generate(list(ia.worlds.FAMILIES), args.n, seed=2026)
    starts = np.stack([w.start for w in ws])
    env = ia.stack_envs([w.env(jnp.float64) for w in ws])
    opts = dataclasses.replace(PORTFOLIO_OPTIONS, max_steps=5000)
    gains, mirror = default_gains(jnp.float64), default_mirror()

    def call():
        return ia.plan_portfolio(starts, env, gains, opts, PortfolioOptions(), mirror=mirror)

    t = time.perf_counter()
    res = call()
    first = time.perf_counter() - t
    times = []
    for _ in range(args.repeats):
        t = time.perf_counter()
        call()
        times.append(time.perf_counter() - t)
    med = statistics.median(times)
    print(f"CPU: {cpu_model()}, {len(jax.devices())} host devices; {len(ws)} worlds, float64")
    print(f"first call {first:.1f} s (compile included); warm: median {med:.3f} s of {args.repeats} "
          f"(min {min(times):.3f}, max {max(times):.3f}), {len(ws) / med:,.0f} plans/s; "
          f"reached {np.mean(res.status == ia.Status.REACHED):.1%}")  # fmt: skip
    if args.profile:
        prof = cProfile.Profile()
        prof.enable()
        call()
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(15)


if __name__ == "__main__":
    main()
