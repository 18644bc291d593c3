"""Where the step's time goes: a per-kernel profile of the lane pool against the C loop.

The E6 float32 pool (the throughput benchmark's workload: the roofline's batch)
is compiled once, run under ``jax.profiler.trace`` and the trace read back with
``jax.profiler.ProfileData``: XLA:CPU records one event per kernel (a fusion, a
copy, a scatter) it runs. For each kernel of the segment loop (called once per
step) it reports the time per lane-step, and, from the optimised HLO, the
operations its fused computation holds: exponentials, divisions, square roots,
selects and compares (the costly ones on a CPU), per obstacle where the kernel
loops over the obstacles. The C loop's counts are those of
``../shared/bench/roofline.c`` as written (the compiler may turn ``1/sqrtf``
and ``1/(1 + E)`` into approximations under ``-ffast-math``).

The trace adds a fixed cost to every kernel event; the untraced throughput of
the same program, measured just before, is printed beside it, and the shares
are scaled to it. Run it alone (nothing else busy):

    python benchmarks/step_profile.py [--batch 32768] [--out benchmarks/step_profile.json]
"""

from __future__ import annotations

import argparse
import collections
import re
import statistics
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from iapf_jax import Options
from iapf_jax.batch import _plan_batch_stats, auto_lanes, auto_segment
from iapf_jax.planner import Rules

import harness  # noqa: F401  (sets the host devices before JAX starts)
from harness import cpu_model, workload, write_json

# The ops whose count is reported (HLO opcode -> column).
COSTLY = {
    "exponential": "exp",
    "divide": "div",
    "sqrt": "sqrt",
    "rsqrt": "rsqrt",
    "select": "select",
    "compare": "compare",
    "minimum": "min",
    "maximum": "max",
}
# roofline.c, per obstacle and per lane-step (the loop body as written)
C_PER_OBSTACLE = {"exp": 1, "div": 2, "sqrt": 1, "rsqrt": 0, "select": 0, "compare": 0, "min": 0, "max": 0}
C_PER_STEP_REST = {"exp": 1, "div": 2, "sqrt": 1, "rsqrt": 0, "select": 2, "compare": 1, "min": 0, "max": 0}


def fused_ops(hlo: str) -> dict[str, collections.Counter]:
    """Opcode counts of every fused computation (by the name of the fusion instruction that calls it)."""
    comps = {m.group(1): m.group(2) for m in re.finditer(r"^(%[\w.\-]+) \([^\n]*\{\n(.*?)^\}", hlo, re.S | re.M)}
    out = {}
    for m in re.finditer(r"^\s+%([\w.\-]+) = [^\n]*? fusion\([^\n]*calls=(%[\w.\-]+)", hlo, re.M):
        body = comps.get(m.group(2), "")
        out[m.group(1)] = collections.Counter(re.findall(r"= \S+ ([a-z\-]+)\(", body))
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=32768)
    ap.add_argument("--chunk", type=int, default=4096)
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    b, chunk = args.batch, args.chunk
    w = workload("E6", "float32", b, args.steps)
    n_obs = int(np.shape(w.env.obstacles)[0])
    opts = Options(max_steps=w.steps)
    lanes, segment = auto_lanes(n_obs, opts), auto_segment(opts.max_steps)
    devs = tuple(jax.devices())
    static = (opts, "pool", lanes, segment, devs)
    chunks = [
        (
            w.starts[i : i + chunk],
            w.prob.params._replace(xi=w.xi[i : i + chunk]),
            w.env,
        )
        for i in range(0, b, chunk)
    ]
    compiled = _plan_batch_stats.lower(*chunks[0], np.int32(chunk), *static, Rules(), 0).compile()

    def run_all():
        out = [compiled(*c, np.int32(chunk)) for c in chunks]
        jax.block_until_ready(out)
        return out

    run_all()
    times = []
    for _ in range(3):
        t = time.perf_counter()
        res = run_all()
        times.append(time.perf_counter() - t)
    steps = sum(int(np.asarray(r.steps).sum()) for r, _ in res)
    untraced_s = statistics.median(times)
    executed = sum(int((np.asarray(s.iterations, np.int64) * np.asarray(s.lanes, np.int64)).sum()) for _, s in res)

    with tempfile.TemporaryDirectory() as d:
        with jax.profiler.trace(d):
            t = time.perf_counter()
            run_all()
            traced_s = time.perf_counter() - t
        path = next(Path(d).rglob("*.xplane.pb"))
        profile = jax.profiler.ProfileData.from_file(str(path))
        total: collections.Counter = collections.Counter()
        calls: collections.Counter = collections.Counter()
        for plane in profile.planes:
            for line in plane.lines:
                for ev in line.events:
                    total[ev.name] += ev.duration_ns
                    calls[ev.name] += 1
    ops = fused_ops(compiled.as_text())
    kernels = {k for k in total if k in ops or re.fullmatch(r"(copy|wrapped_\w+|while)(\.\d+)?", k)}
    step_calls = max(calls[k] for k in kernels)  # the segment loop's kernels run once per step
    per_step = sorted((k for k in kernels if calls[k] == step_calls), key=lambda k: -total[k])
    kernel_ns = sum(total[k] for k in kernels if not k.startswith("while"))
    step_ns = sum(total[k] for k in per_step)
    scale = untraced_s / traced_s  # the trace's own cost, spread over the kernels
    rows = []
    for k in per_step:
        c = ops.get(k, collections.Counter())
        counts = {col: c.get(op, 0) for op, col in COSTLY.items()}
        per_obs = counts["exp"] >= n_obs  # a kernel that loops over the obstacles
        rows.append(
            {
                "kernel": k,
                "ns_per_lane_step": total[k] * scale / executed,
                "share_of_step": total[k] / step_ns,
                "ops": counts,
                "ops_per_obstacle": {col: round(v / n_obs, 2) for col, v in counts.items()} if per_obs else None,
            }
        )
    result = {
        "machine": f"{cpu_model()}, {len(devs)} host devices",
        "workload": f"E6 float32, {b:,} runs of the roofline's batch, chunks of {chunk:,}, "
        f"{lanes} lanes, segment {segment}",
        "useful_steps": steps,
        "executed_lane_steps": executed,
        "untraced_M_steps_per_s": steps / untraced_s / 1e6,
        "traced_s": traced_s,
        "untraced_s": untraced_s,
        "step_kernels": len(per_step),
        "step_share_of_kernel_time": step_ns / kernel_ns,
        "ns_per_lane_step_all_step_kernels": step_ns * scale / executed,
        "c_ops_per_obstacle": C_PER_OBSTACLE,
        "c_ops_per_lane_step_outside_the_obstacle_loop": C_PER_STEP_REST,
        "kernels": rows,
    }
    print(f"CPU: {result['machine']}; {result['workload']}")
    print(
        f"untraced {result['untraced_M_steps_per_s']:.1f} M steps/s; the step's {len(per_step)} kernels are "
        f"{result['step_share_of_kernel_time']:.0%} of kernel time, "
        f"{result['ns_per_lane_step_all_step_kernels']:.1f} ns per lane-step (all devices together)"
    )
    print("| kernel | ns / lane-step | share | exp | div | sqrt | rsqrt | select | compare | min | max |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        o = r["ops"]
        print(
            f"| {r['kernel']} | {r['ns_per_lane_step']:.2f} | {r['share_of_step']:.0%} | "
            + " | ".join(str(o[c]) for c in COSTLY.values())
            + " |"
        )
    if args.out:
        write_json(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
