"""Chooses the default gain portfolio of ``--planner best`` on a *training* suite (never the evaluation suite).

    python benchmarks/portfolio_train.py [--quick] --out benchmarks/portfolio_train.json

Every candidate gain set (a grid over xi, m, n_aux, c, the radius of
influence r (the paper's 4, 1.5 and 0.6) and eta (the paper's 2, and 0.1 for
narrow passages), each also mirrored) plans every world of a training suite (seed 7, all families, with
I-APF+ and shortcutting: ``iapf_jax.portfolio.score_gains``), giving a
worlds x candidates matrix of path length / shortest path (inf: no
collision-free path). A greedy pass then builds the portfolio: each time it
adds the candidate that most lowers the sum over worlds of the best ratio so
far (a world no chosen set solves counts as ``--penalty``) plus
``--cost-weight`` x worlds x the candidate's work (thousands of steps per
world: its batch run, and its recording when it reaches), and stops at
``--k`` sets or when no candidate lowers that sum. ``--reuse`` chooses again
from the saved matrices without scoring. Prints the table and the Python literal of
``iapf_jax.portfolio.DEFAULT_PORTFOLIO``.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import time
from pathlib import Path

from iapf_jax.process import configure  # noqa: E402

configure("best", "float64")  # as `iapf run --planner best` sets them (see suite_bench.py)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from iapf_jax import Params  # noqa: E402
from iapf_jax.io.suite import read_suite, write_suite  # noqa: E402
from iapf_jax.layout import stack_envs  # noqa: E402
from iapf_jax.portfolio import PORTFOLIO_OPTIONS, PortfolioOptions, score_gains  # noqa: E402
from iapf_jax.worlds import FAMILIES, generate  # noqa: E402

import harness  # noqa: E402  (host devices and x64 before JAX starts)
from harness import log, write_json  # noqa: E402

GRID = {
    "xi": [0.21, 0.4],
    "m": [1.0, 6.0],
    "n_aux": [1.0, 3.0, 10.0],
    "c": [0.01, 0.02, 0.05, 0.1, 0.2],
    "r": [4.0, 1.5, 0.6],
    "eta": [2.0, 0.1],
    "mirror": [0.0, 1.0],
}
FIXED = {"n_adapt": 1.0, "tol": 0.01}


def candidates() -> list[dict]:
    keys = list(GRID)
    return [dict(zip(keys, v), **FIXED) for v in itertools.product(*(GRID[k] for k in keys))]


def greedy(ratio: np.ndarray, k: int, penalty: float, cost: np.ndarray | None = None, weight: float = 0.0) -> list[int]:
    """Indices of up to ``k`` columns of ``ratio`` (W, C) chosen greedily.

    Minimises sum_w min_chosen ratio + weight * W * sum_chosen cost (cost (C,):
    a candidate's work per world, in thousands of steps; weight 0: quality only).
    Stops early when no candidate lowers the objective.
    """
    r = np.where(np.isfinite(ratio), ratio, penalty)
    c = np.zeros(r.shape[1]) if cost is None else weight * r.shape[0] * np.asarray(cost, float)
    best = np.full(r.shape[0], penalty)
    chosen: list[int] = []
    for _ in range(k):
        gain = [np.sum(np.minimum(best, r[:, j])) + c[j] for j in range(r.shape[1])]
        j = int(np.argmin(gain))
        if j in chosen or gain[j] >= np.sum(best) - 1e-9:
            break
        chosen.append(j)
        best = np.minimum(best, r[:, j])
    return chosen


def work(ratio: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """(C,) thousands of steps per world a candidate costs: its batch run, and its recording when reached.

    Approximate: recording is counted where the candidate gave a collision-free
    path (finite ratio), though a reached run whose path collides is recorded
    too, and recording rounds a run up to 32-step segments.
    """
    return (steps * (1.0 + np.isfinite(ratio))).mean(0) / 1000.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="10 worlds per family instead of 25")
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=7, help="training suite seed (the evaluation suite uses 2026)")
    ap.add_argument("--k", type=int, default=6, help="most gain sets in the portfolio")
    ap.add_argument("--penalty", type=float, default=3.0, help="ratio counted for an unsolved world")
    ap.add_argument(
        "--cost-weight",
        type=float,
        default=0.03,
        help="length ratio per world that 1,000 steps per world of work cost (0: length alone; default %(default)s)",
    )
    ap.add_argument(
        "--reuse", action="store_true", help="choose again from the saved ratios.npy and steps.npy, without scoring"
    )
    args = ap.parse_args(argv)
    meta = harness.machine_info(mode="quick" if args.quick else "full")
    per = 10 if args.quick else 25
    suite = Path(f"benchmarks/out/suite-train-{per}-s{args.seed}")
    if not suite.exists():
        log(f"generating the training suite into {suite} ...")
        write_suite(generate(list(FAMILIES), per, args.seed), suite)
    worlds, index = read_suite(suite)
    cands = candidates()
    log(f"{len(worlds)} training worlds x {len(cands)} candidate gain sets")
    dt = jnp.float64
    starts = jnp.asarray(np.stack([w.start for w in worlds]), dt)
    env = stack_envs([w.env(dt) for w in worlds])
    gains = Params(**{f: jnp.asarray([c[f] for c in cands], dt) for f in Params._fields})
    mirror = np.array([c["mirror"] != 0 for c in cands])
    if args.reuse:
        saved = [suite / "ratios.npy", suite / "steps.npy"]
        missing = [str(f) for f in saved if not f.exists()]
        if missing:
            raise SystemExit(f"--reuse: {', '.join(missing)} not found; run once without --reuse to score")
        ratio, steps = (np.load(f) for f in saved)
        if ratio.shape != (len(worlds), len(cands)) or steps.shape != ratio.shape:
            raise SystemExit(
                f"--reuse: saved matrices are {ratio.shape} and {steps.shape}, this grid needs "
                f"{(len(worlds), len(cands))}; run once without --reuse to score"
            )
    else:
        t = time.perf_counter()
        opts = dataclasses.replace(PORTFOLIO_OPTIONS, max_steps=5000)  # the options plan_portfolio runs with
        length, steps = score_gains(starts, env, gains, opts, PortfolioOptions(), mirror=mirror, with_steps=True)
        log(f"scored in {time.perf_counter() - t:.0f} s")
        ratio = length / index["shortest_lower"][:, None]
        np.save(suite / "ratios.npy", ratio)  # worlds x candidates, for choosing again without scoring again
        np.save(suite / "steps.npy", steps)  # worlds x candidates: moves of every run, reached or not
    cost = work(ratio, steps)
    chosen = greedy(ratio, args.k, args.penalty, cost, args.cost_weight)
    rows = []
    best = np.full(len(worlds), np.inf)
    for j in chosen:
        best = np.minimum(best, ratio[:, j])
        ok = np.isfinite(best)
        rows.append(
            {
                **cands[j],
                "alone_success": float(np.isfinite(ratio[:, j]).mean()),
                "portfolio_success": float(ok.mean()),
                "portfolio_median": float(np.median(best[ok])),
                "portfolio_p90": float(np.quantile(best[ok], 0.9)),
                "work_ksteps_per_world": float(cost[j]),
                "portfolio_work_ksteps_per_world": float(cost[chosen[: len(rows) + 1]].sum()),
            }
        )
        log(
            "+ " + " ".join(f"{f}={cands[j][f]:g}" for f in GRID) + ": alone "
            f"{rows[-1]['alone_success']:.1%}; portfolio of {len(rows)}: success {ok.mean():.1%}, "
            f"median {rows[-1]['portfolio_median']:.4f}, p90 {rows[-1]['portfolio_p90']:.4f}; "
            f"work {rows[-1]['portfolio_work_ksteps_per_world']:.2f} k steps per world"
        )
    fields = (*Params._fields, "mirror")
    literal = ",\n".join(f"        [{', '.join(repr(float(cands[j][f])) for f in fields)}]" for j in chosen)
    print(f"DEFAULT_PORTFOLIO = np.array(\n    [\n{literal},\n    ]\n)")
    write_json(
        Path(args.out),
        {
            "meta": {
                **meta,
                "seed": args.seed,
                "worlds": len(worlds),
                "k": args.k,
                "penalty": args.penalty,
                "cost_weight": args.cost_weight,
                "reused_matrices": args.reuse,
            },
            "chosen": rows,
            "candidates": cands,
            "success_alone": np.isfinite(ratio).mean(0).tolist(),
        },
    )
    return 0


if __name__ == "__main__":
    main()
