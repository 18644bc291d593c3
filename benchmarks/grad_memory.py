"""Memory and time of reverse mode through 5,000 planner steps: ``scan`` vs ``checkpointed``.

For each loop kind and batch size, compiles ``jax.grad`` of the smooth
``arrival_length`` (E6, ``max_steps`` = 5000, so the loop runs 5,001 iterations)
with respect to all gains and the start, and reads XLA's own accounting of the
compiled program (``compiled.memory_analysis()``: the temporary buffers, which
hold the residuals saved for the backward pass). Then times the compiled
gradient: one warm-up call dropped, ``block_until_ready``, the median of
``--repeat`` calls. Results go to ``benchmarks/grad_memory.json``.

    .venv/bin/python benchmarks/grad_memory.py [--steps 5000] [--batch 1 32] [--repeat 5]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

from iapf_jax import Options, load_config  # noqa: E402
from iapf_jax.io.config import config_dir  # noqa: E402
from iapf_jax.loops import checkpoint_block  # noqa: E402
from iapf_jax.metrics import path_metrics  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def measure(loop: str, steps: int, batch: int, repeat: int) -> dict:
    prob = load_config(config_dir("paper") / "e6.toml")
    opts = Options(max_steps=steps, loop=loop, obstacle_loop="vectorized")

    def arrival(params, start):
        return path_metrics(start, params, prob.env, opts).arrival_length

    grad = jax.grad(arrival, argnums=(0, 1))
    if batch > 1:
        starts = prob.start + jnp.stack([jnp.zeros(batch), jnp.linspace(-0.2, 0.2, batch)], axis=1)
        grad = jax.vmap(grad, in_axes=(None, 0))
    else:
        starts = prob.start
    t0 = time.perf_counter()
    compiled = jax.jit(grad).lower(prob.params, starts).compile()
    compile_s = time.perf_counter() - t0
    mem = compiled.memory_analysis()
    jax.block_until_ready(compiled(prob.params, starts))  # warm-up, dropped
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(prob.params, starts))
        times.append(time.perf_counter() - t0)
    return {
        "loop": loop,
        "iterations": steps + 1,
        "block": checkpoint_block(steps + 1) if loop == "checkpointed" else None,
        "batch": batch,
        "temp_bytes": int(mem.temp_size_in_bytes),
        "argument_bytes": int(mem.argument_size_in_bytes),
        "output_bytes": int(mem.output_size_in_bytes),
        "compile_s": compile_s,
        "grad_median_s": statistics.median(times),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 32])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "grad_memory.json"))
    args = ap.parse_args()
    device = jax.devices()[0].device_kind
    rows = [measure(loop, args.steps, b, args.repeat) for b in args.batch for loop in ("scan", "checkpointed")]
    print(f"device: {device}; E6, grad of arrival_length, {args.steps + 1} loop iterations")
    print(f"{'loop':>13} {'batch':>5} {'block':>5} {'temp MiB':>9} {'B/iter/run':>10} {'compile s':>9} {'grad s':>8}")
    for r in rows:
        per = r["temp_bytes"] / r["iterations"] / r["batch"]
        print(
            f"{r['loop']:>13} {r['batch']:>5} {str(r['block'] or '-'):>5} {r['temp_bytes'] / 2**20:>9.2f} "
            f"{per:>10.1f} {r['compile_s']:>9.2f} {r['grad_median_s']:>8.3f}"
        )
    Path(args.out).write_text(json.dumps({"device": device, "steps": args.steps, "rows": rows}, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
