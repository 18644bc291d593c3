"""Scale of `iapf sweep`: a 1,000,000-run sweep on E6, its wall time and peak memory.

The sweep runs in a child process (the CLI, exactly as a user runs it), so its
peak resident memory is the child's ``ru_maxrss`` (``resource.getrusage
(RUSAGE_CHILDREN)``) and none of this script's own memory counts. Wall time
includes start-up and the one compilation; the CLI's own runs/s (printed on the
child's stderr, logged to the log file) excludes nothing either. Not a timed
test: run it by hand.

    .venv/bin/python benchmarks/scale.py                  # 1,000,000 runs
    .venv/bin/python benchmarks/scale.py --scale 0.1      # 100,000 runs

Writes a JSON record to ``--results`` (default out/bench/scale.json).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# 40 x 50 x 10 x 50 = 1,000,000 runs: start points over the E6 map (some on
# obstacles: collided at step 0), attractive gain and sigmoid steepness.
AXES_1M = [("start_x", 0.0, 8.0, 40), ("start_y", 0.5, 9.5, 50), ("xi", 0.1, 0.4, 10), ("m", 1.0, 10.0, 50)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=1.0, help="fraction of the 1M runs (shrinks the m axis)")
    ap.add_argument("--max-steps", type=int, default=400)
    ap.add_argument("--chunk", type=int, default=32768)
    ap.add_argument("--precision", default="float32")
    ap.add_argument("--config", default=str(ROOT / "configs" / "paper" / "e6.toml"))
    ap.add_argument("--out", default=str(ROOT / "out" / "bench" / "scale.parquet"))
    ap.add_argument("--results", default=str(ROOT / "out" / "bench" / "scale.json"))
    ap.add_argument("--log", default=str(ROOT / "out" / "bench" / "scale.log"))
    args = ap.parse_args()

    axes = [list(a) for a in AXES_1M]
    axes[-1][3] = max(1, round(axes[-1][3] * args.scale))
    runs = 1
    for a in axes:
        runs *= a[3]
    iapf = str(Path(sys.executable).with_name("iapf"))
    cmd = [
        iapf,
        "sweep",
        args.config,
        "--precision",
        args.precision,
        "--chunk",
        str(args.chunk),
        "--max-steps",
        str(args.max_steps),
        "--out",
        args.out,
    ]
    for name, lo, hi, num in axes:
        cmd += ["--set", f"{name}={lo}:{hi}:{num}"]
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    for stale in (Path(args.out), Path(args.out + ".parts")):
        if stale.is_file():
            stale.unlink()
        elif stale.is_dir():
            import shutil

            shutil.rmtree(stale)

    env = dict(os.environ)
    # Two host devices on a 2-core CPU: plan_batch then runs one lane pool per core.
    env.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    print(" ".join(cmd), flush=True)
    t0 = time.perf_counter()
    with open(args.log, "w") as log:
        proc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, check=False)
    wall = time.perf_counter() - t0
    peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss  # KiB on Linux
    record = {
        "runs": runs,
        "axes": axes,
        "max_steps": args.max_steps,
        "chunk": args.chunk,
        "precision": args.precision,
        "config": args.config,
        "returncode": proc.returncode,
        "wall_s": round(wall, 2),
        "runs_per_s": round(runs / wall, 1),
        "peak_rss_mib": round(peak_kib / 1024, 1),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "xla_flags": env["XLA_FLAGS"],
        "command": cmd,
    }
    Path(args.results).parent.mkdir(parents=True, exist_ok=True)
    Path(args.results).write_text(json.dumps(record, indent=1) + "\n")
    print(json.dumps(record, indent=1))
    print(Path(args.log).read_text()[-1500:])
    return proc.returncode


if __name__ == "__main__":
    sys.exit(main())
