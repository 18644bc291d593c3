"""The C ceiling: a hand-vectorised C version of the E6 float32 step (OpenMP), run by a shell script.

The script is not part of this repository: pass it as ``--roofline PATH`` (or
set ``IAPF_ROOFLINE``); without one, or without gcc, the study is skipped. It is
called as ``bash PATH BATCH STEPS`` and must print ``lane-steps/s=<number>``.

    python benchmarks/roofline.py --roofline /path/to/roofline.sh [--out roofline.json]
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from harness import add_mode_flags, log, mode_of, write_json

ENV_VAR = "IAPF_ROOFLINE"
SIZES = {"full": (16384, 1000), "quick": (16384, 1000), "smoke": (1024, 100)}  # (batch, steps)


def script_path(arg: str | os.PathLike | None) -> Path | None:
    """``arg``, else ``$IAPF_ROOFLINE``, else None."""
    p = arg or os.environ.get(ENV_VAR)
    return Path(p) if p else None


def run(script: Path | None, batch: int, steps: int) -> dict | None:
    """Runs the script; None (with a message) when there is none, no gcc, or it fails."""
    if script is None:
        log(f"  roofline skipped: no script (pass --roofline PATH or set {ENV_VAR})")
        return None
    if not script.is_file():
        log(f"  roofline skipped: {script} is not a file")
        return None
    if shutil.which("gcc") is None:
        log("  roofline skipped: no gcc")
        return None
    proc = subprocess.run(["bash", str(script), str(batch), str(steps)], capture_output=True, text=True, timeout=600)
    m = re.search(r"lane-steps/s=([0-9.e+]+)", proc.stdout)
    if proc.returncode or not m:
        log(f"  roofline failed: {proc.stdout} {proc.stderr}")
        return None
    log(f"  {proc.stdout.strip()}")
    return {
        "batch": batch,
        "steps": steps,
        "steps_per_s": float(m.group(1)),
        "output": proc.stdout.strip(),
        "script": str(script),
    }


def report(rf: dict | None, rows: list[dict]) -> list[str]:
    """The README section; ``rows`` are the throughput rows (the best iapf_jax E6 float32 one is compared)."""
    if not rf:
        return []
    sel = [r for r in rows if r["env"] == "E6" and r["dtype"] == "float32" and r["impl"] == "iapf_jax"]
    best = max(sel, key=lambda r: r["steps_per_s"]) if sel else None
    lines = [
        "## Roofline",
        "",
        f"`bash {rf.get('script', 'roofline.sh')} {rf['batch']} {rf['steps']}` (hand-vectorised C, OpenMP, "
        f"float32, E6, same run): {rf['steps_per_s'] / 1e6:.2f} M steps/s.",
    ]
    if best:
        lines.append(
            f"Best iapf_jax E6 float32 figure above: {best['steps_per_s'] / 1e6:.2f} M steps/s at batch "
            f"{best['batch']:,} = **{best['steps_per_s'] / rf['steps_per_s']:.2f} of the roofline**."
        )
    lines.append(
        "This C figure is measured from the benchmark's own process, with JAX idle beside it, which can slow "
        "it; `benchmarks/ceiling.py` runs each in its own process, interleaved (docs/performance.md)."
    )
    return lines + ["", "```", rf["output"], "```", ""]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--roofline", default=None, help=f"the roofline script (default: ${ENV_VAR}; none: skipped)")
    add_mode_flags(ap)
    ap.add_argument("--out", type=Path, default=None, help="JSON output (default: print only)")
    args = ap.parse_args(argv)
    script = script_path(args.roofline)
    rf = run(script, *SIZES[mode_of(args)])
    if args.out and rf:
        write_json(args.out, {"roofline": rf})
    return 0 if rf or script is None else 1  # no script: skipped, not failed


if __name__ == "__main__":
    sys.exit(main())
