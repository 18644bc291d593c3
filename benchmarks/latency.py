"""What a user waits for: wall time of `iapf` commands in fresh processes, against `iapf --help` beside them.

Each command runs in a fresh process (as a user starts it), ``repeats`` times, interleaved with ``iapf
--help``; medians are reported, and each as a multiple of the help's median (the machine's own yardstick:
``import jax`` and Python's start-up). The cache (``IAPF_CACHE_DIR``: JAX's compilation cache and the
program store) is a fresh folder for every "empty cache" row; "warm" rows read one that ran the same
command before. Rows:

- ``best 30 discs``: ``iapf run W30 --planner best --json`` (empty cache, warm cache);
- ``best 31 after 30``: a 31-disc world in a cache that has planned only the 30-disc one;
- ``reproduce``: ``iapf reproduce`` (warm cache);
- ``sweep``: a ``--runs``-run E6 sweep (empty cache, warm, ``--no-cache``);
- ``serve``: the answer time of ``iapf serve`` for 30-disc worlds, one request at a time, after its first
  (seconds per request as the client sees them, median over ``--requests``).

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

import numpy as np

from harness import cpu_model  # beside this file (it also sets JAX up; the timed commands run in their own processes)

HERE = Path(__file__).resolve().parent
E6 = HERE.parent / "configs" / "paper" / "e6.toml"


def disc_world(n: int, seed: int) -> dict:
    """``n`` non-overlapping discs (radius 0.15-0.45) between a start at x = 0 and a goal at x = 10."""
    rng = np.random.default_rng(seed)
    discs: list[tuple[float, float, float]] = []
    while len(discs) < n:
        x, y, r = rng.uniform(1.5, 8.5), rng.uniform(0.5, 9.5), rng.uniform(0.15, 0.45)
        if all((x - a) ** 2 + (y - b) ** 2 > (r + c + 0.3) ** 2 for a, b, c in discs):
            discs.append((round(x, 4), round(y, 4), round(r, 4)))
    return {"start": [0.0, 5.0], "goal": [10.0, 5.0], "obstacles": [list(d) for d in discs]}


def write_world(path: Path, env: dict) -> Path:
    path.write_text(
        "[env]\n"
        f"start = {env['start']}\ngoal = {env['goal']}\n"
        f"obstacles = {json.dumps(env['obstacles'])}\n"
        "[params]\ntol = 0.01\nmax_steps = 5000\n"
    )
    return path


def timed(argv, env) -> float:
    t = time.perf_counter()
    subprocess.run(argv, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def serve_times(iapf, env, worlds: list[dict]) -> list[float]:
    """Client-side seconds per answer of one ``iapf serve`` (the first request, which loads, left out)."""
    proc = subprocess.Popen(
        [*iapf, "serve"], env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
        text=True, bufsize=1,
    )  # fmt: skip
    out = []
    try:
        for i, w in enumerate(worlds):
            t = time.perf_counter()
            proc.stdin.write(json.dumps({"id": i, "env": w}) + "\n")
            proc.stdin.flush()
            answer = json.loads(proc.stdout.readline())
            if "error" in answer:
                raise RuntimeError(f"iapf serve: {answer['error']}")
            out.append(time.perf_counter() - t)
    finally:
        proc.stdin.close()
        proc.wait(timeout=60)
    return out[1:]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--runs", type=int, default=100, help="runs of the small sweep (default 100)")
    ap.add_argument("--requests", type=int, default=21, help="serve requests (the first is left out)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    iapf = [sys.executable, "-m", "iapf_jax.cli"]
    work = Path(tempfile.mkdtemp(prefix="iapf-latency-"))
    w30, w31 = write_world(work / "w30.toml", disc_world(30, 30)), write_world(work / "w31.toml", disc_world(31, 31))
    env = {k: v for k, v in os.environ.items() if k not in ("IAPF_NO_CACHE", "XLA_FLAGS")}
    best = [*iapf, "run", "--planner", "best", "--json"]
    sweep = [*iapf, "sweep", str(E6), "--set", f"start_y=3:7:{args.runs}", "--no-progress"]
    rows = [
        "help",
        "best 30 discs, empty cache",
        "best 30 discs, warm cache",
        "best 31 after 30, warm cache",
        "reproduce, warm cache",
        "sweep, empty cache",
        "sweep, warm cache",
        "sweep, --no-cache",
    ]
    times: dict[str, list[float]] = {k: [] for k in rows}
    for i in range(args.repeats):
        times["help"].append(timed([*iapf, "--help"], env))
        env["IAPF_CACHE_DIR"] = str(work / f"best-{i}")  # fresh and empty
        times["best 30 discs, empty cache"].append(timed([*best, str(w30)], env))
        times["best 30 discs, warm cache"].append(timed([*best, str(w30)], env))
        times["best 31 after 30, warm cache"].append(timed([*best, str(w31)], env))
        times["help"].append(timed([*iapf, "--help"], env))
        env["IAPF_CACHE_DIR"] = str(work / f"reproduce-{i}")
        timed([*iapf, "reproduce", "--out", str(work / "rep")], env)  # fills the cache
        times["reproduce, warm cache"].append(timed([*iapf, "reproduce", "--out", str(work / "rep")], env))
        env["IAPF_CACHE_DIR"] = str(work / f"sweep-{i}")
        times["sweep, empty cache"].append(timed([*sweep, "--out", str(work / f"c{i}.parquet")], env))
        times["sweep, warm cache"].append(timed([*sweep, "--out", str(work / f"w{i}.parquet")], env))
        times["sweep, --no-cache"].append(timed([*sweep, "--no-cache", "--out", str(work / f"n{i}.parquet")], env))
    env["IAPF_CACHE_DIR"] = str(work / "best-0")  # has the 32-obstacle bucket's programs
    served = serve_times(iapf, env, [disc_world(30, 100 + i) for i in range(args.requests)])
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"CPU: {cpu_model()}, {os.cpu_count()} cores; median of {args.repeats} (help: {len(times['help'])})")
    for k, v in med.items():
        print(f"  {k:30s} {v:6.2f} s   {v / med['help']:5.2f}x help")
    print(
        f"  serve, 30-disc worlds          median {1e3 * statistics.median(served):.1f} ms per answer, "
        f"max {1e3 * max(served):.1f} ms ({len(served)} requests after the first)"
    )
    if args.out:
        out = {"cpu": cpu_model(), "cores": os.cpu_count(), "runs": args.runs, "times_s": times, "median_s": med}
        out["ratio_to_help"] = {k: v / med["help"] for k, v in med.items()}
        out["serve_s"] = served
        args.out.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
