"""What the portfolio's clearance margin costs: worlds with a path and path length against margin 1e-3.

N worlds of each of 7 suite families (seed 2026), float64, the default portfolio:

    python benchmarks/margin.py [--n 40]
"""

from __future__ import annotations

import argparse
import time

import jax.numpy as jnp
import numpy as np

import iapf_jax as ia
from iapf_jax.portfolio import PortfolioOptions

from harness import cpu_model  # beside this file (it also sets JAX up)

FAMILIES = ["clutter_low", "clutter_high", "wall_gap", "narrow", "u_trap", "goal_cluster", "points"]
MARGINS = [0.001, 0.01, 0.02, 0.05, 0.1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=40, help="worlds per family (default 40)")
    args = ap.parse_args()
    ws = ia.generate(FAMILIES, args.n, seed=2026)
    env = ia.stack_envs([ia.make_env(w.goal, w.obstacles, robot_radius=w.robot_radius) for w in ws])
    starts = jnp.asarray(np.stack([w.start for w in ws]))
    print(f"cpu: {cpu_model()}; {len(ws)} worlds ({args.n} of each of {len(FAMILIES)} families, seed 2026)")
    base = None
    for m in MARGINS:
        t = time.perf_counter()
        r = ia.plan_portfolio(starts, env, settings=PortfolioOptions(margin=m))
        ok = r.status == ia.Status.REACHED
        base = r if base is None else base
        both = ok & (base.status == ia.Status.REACHED)
        ratio = r.length[both] / base.length[both]
        print(
            f"margin {m:5}: with a path {ok.sum()}/{len(ws)}; length / at {MARGINS[0]}: mean {ratio.mean():.4f} "
            f"max {ratio.max():.3f}; least clearance {np.nanmin(r.clearance[ok]):.4f} "
            f"({time.perf_counter() - t:.0f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
