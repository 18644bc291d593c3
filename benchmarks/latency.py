"""What a user waits for: wall time of small `iapf` commands, against `iapf --help` on the same machine.

Each command runs in a fresh process (as a user starts it), `repeats` times,
interleaved; the median is reported. The persistent compilation cache
(`IAPF_CACHE_DIR`) is a fresh folder: the first sweep fills it ("cold"), the
next ones read it ("warm"); `--no-cache` compiles every time.

    python benchmarks/latency.py [--repeats 3] [--out benchmarks/latency.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from harness import cpu_model  # beside this file (it also sets JAX up; the timed commands run in their own processes)

HERE = Path(__file__).resolve().parent
E6 = HERE.parent / "configs" / "paper" / "e6.toml"


def timed(argv, env) -> float:
    t = time.perf_counter()
    subprocess.run(argv, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--runs", type=int, default=100, help="runs of the small sweep (default 100)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    iapf = [sys.executable, "-m", "iapf_jax.cli"]
    work = Path(tempfile.mkdtemp(prefix="iapf-latency-"))
    env = {k: v for k, v in os.environ.items() if k != "IAPF_NO_CACHE"}
    env["IAPF_CACHE_DIR"] = str(work / "cache")
    sweep = [*iapf, "sweep", str(E6), "--set", f"start_y=3:7:{args.runs}", "--no-progress"]
    times: dict[str, list[float]] = {
        "help": [],
        "sweep, cold cache": [],
        "sweep, warm cache": [],
        "sweep, --no-cache": [],
    }
    for i in range(args.repeats):
        times["help"].append(timed([*iapf, "--help"], env))
        env["IAPF_CACHE_DIR"] = str(work / f"cache-{i}")  # a fresh, empty cache
        times["sweep, cold cache"].append(timed([*sweep, "--out", str(work / f"c{i}.parquet")], env))
        times["sweep, warm cache"].append(timed([*sweep, "--out", str(work / f"w{i}.parquet")], env))
        times["sweep, --no-cache"].append(timed([*sweep, "--no-cache", "--out", str(work / f"n{i}.parquet")], env))
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"CPU: {cpu_model()}, {os.cpu_count()} cores; {args.runs}-run E6 sweep; median of {args.repeats}")
    for k, v in med.items():
        print(f"  {k:20s} {v:6.2f} s   {v / med['help']:5.2f}x help")
    if args.out:
        args.out.write_text(
            json.dumps({"cpu": cpu_model(), "runs": args.runs, "times_s": times, "median_s": med}, indent=1)
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
