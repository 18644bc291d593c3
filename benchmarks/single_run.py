"""A check that several host devices do not slow a single run: plan() on E6 (float32), 1 and all host devices.

Each device count runs in a fresh process (``XLA_FLAGS`` is read when JAX
starts): this script again with ``--child``, timed with the harness.

    python benchmarks/single_run.py [--smoke] [--out single_run.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import jax  # (harness, below, sets JAX up before its first computation)
import jax.numpy as jnp

from iapf_jax import Options, plan

from harness import HOST_DEVICES_FLAG, add_mode_flags, config, jax_runner, log, measure, mode_of, write_json

SIZES = {"full": 20, "quick": 20, "smoke": 3}  # timed repeats


def child(repeats: int) -> dict:
    """In this process: compile and time plan() on E6."""
    prob = config("E6", jnp.float32)
    runner = jax_runner(plan, (prob.start, prob.params, prob.env), options=Options())
    t = measure({"plan": runner}, repeats)["plan"]
    return {"devices": len(jax.devices()), "compile_s": t.compile_s, "run_s": t.median_s}


def study(repeats: int) -> list[dict]:
    """plan() on E6 (one run, float32) with 1 and with os.cpu_count() host devices, in fresh processes."""
    rows = []
    for n in sorted({1, os.cpu_count() or 1}):
        env = {**os.environ, "XLA_FLAGS": f"{HOST_DEVICES_FLAG}={n}"}
        cmd = [sys.executable, str(Path(__file__).resolve()), "--child", "--repeats", str(repeats)]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
        if proc.returncode:
            log(f"  single-run check failed: {proc.stderr[-500:]}")
            continue
        rows.append(json.loads(proc.stdout.strip().splitlines()[-1]))
        log(
            f"  plan() E6 with {n} host device(s): compile {rows[-1]['compile_s']:.2f}s,"
            f" run {rows[-1]['run_s'] * 1e3:.2f} ms"
        )
    return rows


def report(single: list[dict] | None) -> list[str]:
    """The README section."""
    if not single:
        return []
    lines = [
        "## Single run with several host devices",
        "",
        "`plan()` on E6, float32, in fresh processes:",
        "",
        "| host devices | compile s | run ms |",
        "|---:|---:|---:|",
    ]
    for s in single:
        lines.append(f"| {s['devices']} | {s['compile_s']:.2f} | {s['run_s'] * 1e3:.2f} |")
    return lines + [""]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_mode_flags(ap)
    ap.add_argument("--out", type=Path, default=None, help="JSON output (default: print only)")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--repeats", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    repeats = args.repeats or SIZES[mode_of(args)]
    if args.child:
        print(json.dumps(child(repeats)), flush=True)
        return 0
    rows = study(repeats)
    print("\n".join(report(rows)))
    if args.out:
        write_json(args.out, {"single_run": rows})
    return 0 if rows else 1


if __name__ == "__main__":
    sys.exit(main())
