"""Small batches: iapf_jax against numba_parallel from 16 to 1,024 runs, and what sets the crossover.

The throughput benchmark's workload (the roofline's batch, ``max_steps`` 300)
for E6 and E1 in float32 and float64. A small batch runs for a few
milliseconds, so each timed sample here is as many back-to-back calls as fill
about 50 ms (the same count for both implementations; ``harness.measure``
with ``calls``), the two interleaved, median of ``--repeats`` samples;
compile time apart.

    python benchmarks/small_batch.py [--repeats 7] [--out benchmarks/small_batch.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

import harness

BATCHES = (16, 32, 64, 100, 128, 256, 512, 1024)
GROUPS = (("E6", "float32"), ("E6", "float64"), ("E1", "float32"), ("E1", "float64"))
IMPLS = ("iapf_jax", "numba_parallel")


def point(env_name: str, dtype: str, batch: int, repeats: int) -> dict:
    w = harness.workload(env_name, dtype, batch, 300)
    runners = {k: harness.RUNNERS[k](w) for k in IMPLS}
    t = time.perf_counter()
    jax.block_until_ready(runners["iapf_jax"].run())
    calls = max(1, int(0.05 / max(time.perf_counter() - t, 1e-6)))  # about 50 ms of calls per sample
    timings = harness.measure(runners, repeats, calls=calls)
    useful = {k: int(np.asarray(t.result["steps"], np.int64).sum()) for k, t in timings.items()}
    rate = {k: useful[k] / t.median_s for k, t in timings.items()}
    return {
        "env": env_name,
        "dtype": dtype,
        "batch": batch,
        "calls_per_sample": calls,
        **{f"{k}_steps_per_s": v for k, v in rate.items()},
        "ratio": rate["iapf_jax"] / rate["numba_parallel"],
        "iapf_jax_us_per_step_of_the_batch": 1e6 * timings["iapf_jax"].median_s / (useful["iapf_jax"] / batch),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    harness.machine_info()
    rows = []
    for env_name, dtype in GROUPS:
        print(f"### {env_name}, {dtype}\n\n| runs | iapf_jax M steps/s | numba M steps/s | ratio | us per batch step |")
        print("|---:|---:|---:|---:|---:|")
        for b in BATCHES:
            r = point(env_name, dtype, b, args.repeats)
            rows.append(r)
            print(
                f"| {b:,} | {r['iapf_jax_steps_per_s'] / 1e6:.2f} | {r['numba_parallel_steps_per_s'] / 1e6:.2f} | "
                f"{r['ratio']:.2f}x | {r['iapf_jax_us_per_step_of_the_batch']:.1f} |",
                flush=True,
            )
        print()
    if args.out:
        args.out.write_text(json.dumps({"machine": harness.cpu_model(), "rows": rows}, indent=1) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
