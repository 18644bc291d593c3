"""Lane utilisation (useful steps / executed lane-steps) of plan_batch's engines on a sweep with mixed outcomes.

E6, float32, starts and gains varied so that runs end at very different steps:
the refilled lane pool (``engine="pool"``) against plain ``jax.vmap(plan)``
(``engine="vmap"``), timed with the harness, and a count of the runs whose
status, steps and final position are bit-equal between the two.

    python benchmarks/utilisation.py [--quick | --smoke] [--out utilisation.json]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax.numpy as jnp  # (harness, below, sets JAX up before its first computation)
import numpy as np

from iapf_jax import Options
from iapf_jax.batch import lane_utilisation, plan_batch_stats

from harness import add_mode_flags, config, jax_runner, log, machine_info, measure, mode_of, write_json

ENGINES = ("pool", "vmap")
SIZES = {"full": (40_000, 3000, 5), "quick": (4000, 3000, 2), "smoke": (256, 300, 1)}  # (runs, max_steps, repeats)


def study(n: int, max_steps: int, repeats: int) -> list[dict]:
    """A sweep with mixed outcomes (E6, starts and gains varied): pool against plain vmap."""
    prob = config("E6", jnp.float32)
    rng = np.random.default_rng(0)
    starts = jnp.asarray(np.stack([rng.uniform(-1.0, 3.0, n), rng.uniform(1.0, 9.0, n)], 1), jnp.float32)
    params = prob.params._replace(
        xi=jnp.asarray(rng.uniform(0.05, 0.5, n), jnp.float32), m=jnp.asarray(rng.uniform(0.5, 10.0, n), jnp.float32)
    )
    opts = Options(max_steps=max_steps)
    runners = {e: jax_runner(plan_batch_stats, (starts, params, prob.env), options=opts, engine=e) for e in ENGINES}
    timings = measure(runners, repeats)
    rows, results = [], {}
    for engine, t in timings.items():
        res, stats = t.result
        results[engine] = res
        counts = np.bincount(np.asarray(res.status), minlength=5)
        executed = int((np.asarray(stats.iterations, np.int64) * np.asarray(stats.lanes, np.int64)).sum())
        rows.append(
            {
                "engine": engine,
                "runs": n,
                "max_steps": max_steps,
                "useful_steps": int(np.asarray(res.steps, np.int64).sum()),
                "executed_lane_steps": executed,
                "utilisation": lane_utilisation(res, stats),
                "median_s": t.median_s,
                "compile_s": t.compile_s,
                "reached": int(counts[1]),
                "trapped": int(counts[2]),
                "collided": int(counts[3]),
                "max_steps_hit": int(counts[4]),
            }
        )
        util = rows[-1]["utilisation"]
        log(f"  {engine:5s} utilisation {util:.3f}  {t.median_s:.3f}s  outcomes {counts[1:].tolist()}")
    same = np.ones(n, bool)
    for k in ("status", "steps", "final"):
        a, b = np.asarray(getattr(results["pool"], k)), np.asarray(getattr(results["vmap"], k))
        same &= (a == b).reshape(n, -1).all(axis=1)
    for r in rows:
        r["runs_equal_pool_vmap"] = int(same.sum())
    return rows


def report(util: list[dict] | None) -> list[str]:
    """The README section."""
    if not util:
        return []
    u0 = util[0]
    lines = [
        "## Lane utilisation (useful steps / executed lane-steps)",
        "",
        f"E6, float32, {u0['runs']:,} runs with starts in [-1, 3] x [1, 9], xi in [0.05, 0.5], m in "
        f"[0.5, 10], max_steps {u0['max_steps']}. Outcomes (reached / trapped / collided / max_steps): "
        f"{u0['reached']} / {u0['trapped']} / {u0['collided']} / {u0['max_steps_hit']}. "
        f"Runs whose status, steps and final position are bit-equal between the two engines: "
        f"{u0['runs_equal_pool_vmap']:,} of {u0['runs']:,} (float32: the engines compile the step "
        "at different widths, so the last bit can differ and, rarely, flip an outcome; the tests check exact "
        "equality in float64).",
        "",
        "| engine | utilisation | useful steps | executed lane-steps | seconds |",
        "|---|---:|---:|---:|---:|",
    ]
    for u in util:
        lines.append(
            f"| {u['engine']} | {u['utilisation']:.3f} | {u['useful_steps']:,} | "
            f"{u['executed_lane_steps']:,} | {u['median_s']:.3f} |"
        )
    return lines + [""]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_mode_flags(ap)
    ap.add_argument("--out", type=Path, default=None, help="JSON output (default: print only)")
    args = ap.parse_args(argv)
    meta = machine_info(mode=mode_of(args))
    rows = study(*SIZES[mode_of(args)])
    print("\n".join(report(rows)))
    if args.out:
        write_json(args.out, {"meta": meta, "utilisation": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
