"""iapf_jax's step as a fraction of the C ceiling, each in its own process, interleaved.

Rounds alternate ``bash roofline.sh BATCH STEPS REPEATS`` (the hand-vectorised
C step on E6, float32, OpenMP; it prints its best repeat) and a fresh Python
process that times ``plan_batch`` on the throughput benchmark's E6 float32
point (the roofline's batch, 10^5 runs, ``max_steps`` 100; one warm-up call,
then the best of ``--repeats``, ``block_until_ready``). This driver never
imports JAX, so nothing idles beside the C run. Both figures are printed for
every round, with the ratio of the bests and of the medians.

    python benchmarks/ceiling.py --roofline ../shared/bench/roofline.sh [--rounds 3] [--out benchmarks/ceiling.json]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
from pathlib import Path

from machine import cpu_model  # beside this file; no JAX import

HERE = Path(__file__).resolve().parent


def child(batch: int, steps: int, repeats: int) -> None:
    import time

    import jax

    import harness  # sets the host devices before JAX starts

    w = harness.workload("E6", "float32", batch, steps)
    run = harness.RUNNERS["iapf_jax"](w)
    useful = int(run.run()["steps"].sum())  # warm-up (compiled by the runner)
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(run.run())
        best = min(best, time.perf_counter() - t)
    print(json.dumps({"steps_per_s": useful / best, "useful_steps": useful, "best_s": best}))


def c_ceiling(script: Path, batch: int, steps: int, repeats: int) -> float:
    out = subprocess.run(
        ["bash", str(script), str(batch), str(steps), str(repeats)], capture_output=True, text=True, check=True
    ).stdout
    print(f"  C: {out.strip()}", flush=True)
    return float(re.search(r"lane-steps/s=([0-9.e+]+)", out).group(1))


def main() -> int:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(*(int(a) for a in sys.argv[2:5]))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--roofline", type=Path, default=os.environ.get("IAPF_ROOFLINE"), required=False)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--batch", type=int, default=100_000)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    if not args.roofline or not Path(args.roofline).is_file():
        print("ceiling: pass --roofline PATH (or set IAPF_ROOFLINE) to roofline.sh", file=sys.stderr)
        return 2
    c_rates, jax_rates = [], []
    for k in range(args.rounds):
        c_rates.append(c_ceiling(args.roofline, 65536, 1000, 5))
        proc = subprocess.run(
            [sys.executable, __file__, "--child", str(args.batch), str(args.steps), str(args.repeats)],
            capture_output=True,
            text=True,
            check=True,
        )
        row = json.loads(proc.stdout.strip().splitlines()[-1])
        jax_rates.append(row["steps_per_s"])
        rate = row["steps_per_s"] / 1e6
        print(f"round {k + 1}: iapf_jax {rate:.1f} M steps/s, C {c_rates[-1] / 1e6:.1f} M", flush=True)
    result = {
        "machine": f"{cpu_model()}, {os.cpu_count()} cores",
        "workload": f"E6 float32, {args.batch:,} runs of the roofline's batch, max_steps {args.steps}",
        "c_steps_per_s": c_rates,
        "iapf_jax_steps_per_s": jax_rates,
        "fraction_of_best": max(jax_rates) / max(c_rates),
        "fraction_of_median": statistics.median(jax_rates) / statistics.median(c_rates),
    }
    print(
        f"CPU: {result['machine']}. iapf_jax best {max(jax_rates) / 1e6:.1f} M steps/s, C best "
        f"{max(c_rates) / 1e6:.1f} M: {result['fraction_of_best']:.2f} of the ceiling "
        f"({result['fraction_of_median']:.2f} on medians)"
    )
    if args.out:
        args.out.write_text(json.dumps(result, indent=1) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
