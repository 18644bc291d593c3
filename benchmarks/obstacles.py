"""Cost per planner-step against obstacle count: iapf_jax (plan_batch, defaults) and numba_parallel.

float32, the throughput study's E6 batch, obstacles on a ring of radius 30 about
(5, 5) so that every term is computed and no run stops early.

    python benchmarks/obstacles.py [--quick | --smoke] [--out obstacles.json]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax.numpy as jnp  # (harness, below, sets JAX up before its first computation)
import numpy as np

from iapf_jax import make_env

from harness import RUNNERS, Workload, add_mode_flags, log, machine_info, measure, mode_of, workload, write_json

IMPLS = ("iapf_jax", "numba_parallel")
SIZES = {  # (obstacle counts, batch, max_steps, repeats)
    "full": ([1, 2, 4, 8, 16, 32, 64, 128, 256], 16384, 100, 5),
    "quick": ([1, 16, 64, 256], 4096, 100, 3),
    "smoke": ([1, 16], 256, 20, 1),
}


def study(counts, batch: int, steps: int, repeats: int) -> list[dict]:
    """Cost per lane-step against obstacle count (obstacles on a far ring: every run computes all terms)."""
    rows = []
    base = workload("E6", "float32", batch, steps)
    for n_obs in counts:
        ang = np.linspace(0, 2 * np.pi, n_obs, endpoint=False)
        obs = np.stack([5 + 30 * np.cos(ang), 5 + 30 * np.sin(ang)], 1)
        w = Workload(base.prob, base.starts, base.xi, steps, make_env(base.prob.env.goal, obs, dtype=jnp.float32))
        timings = measure({k: RUNNERS[k](w) for k in IMPLS}, repeats)
        for k, t in timings.items():
            ns = t.median_s / int(np.asarray(t.result["steps"], np.int64).sum()) * 1e9
            rows.append(
                {
                    "impl": k,
                    "obstacles": n_obs,
                    "batch": batch,
                    "max_steps": steps,
                    "ns_per_step": ns,
                    "ns_per_step_obstacle": ns / n_obs,
                    "compile_s": t.compile_s,
                    "lower_s": t.lower_s,
                }
            )
            log(
                f"  N={n_obs:4d} {k:15s} {ns:9.1f} ns/step  {ns / n_obs:7.2f} ns/step/obstacle"
                f"  compile {t.compile_s:.2f}s"
            )
    return rows


def report(obs: list[dict] | None) -> list[str]:
    """The README section (the plot is :func:`plot`)."""
    if not obs:
        return []
    lines = [
        "## Cost against obstacle count",
        "",
        f"float32, batch {obs[0]['batch']:,}, max_steps {obs[0]['max_steps']}, obstacles on a ring of radius "
        "30 (every term is computed, no run stops early). ns per planner-step, and per step and obstacle:",
        "",
        "| obstacles | iapf_jax ns/step | iapf_jax ns/step/obstacle | numba ns/step | numba ns/step/obstacle |",
        "|---:|---:|---:|---:|---:|",
    ]
    for n in sorted({o["obstacles"] for o in obs}):
        a = next(o for o in obs if o["obstacles"] == n and o["impl"] == "iapf_jax")
        b = next(o for o in obs if o["obstacles"] == n and o["impl"] == "numba_parallel")
        lines.append(
            f"| {n} | {a['ns_per_step']:.1f} | {a['ns_per_step_obstacle']:.2f} | "
            f"{b['ns_per_step']:.1f} | {b['ns_per_step_obstacle']:.2f} |"
        )
    return lines + ["", "![cost against obstacles](obstacles.png)", ""]


def plot(obs: list[dict] | None, path: Path) -> None:
    if not obs:
        return
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 4))
    for impl in IMPLS:
        sel = sorted((o for o in obs if o["impl"] == impl), key=lambda o: o["obstacles"])
        ax.plot([o["obstacles"] for o in sel], [o["ns_per_step"] for o in sel], "o-", label=impl)
    ax.set(xscale="log", yscale="log", xlabel="obstacles", ylabel="ns per planner-step")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_mode_flags(ap)
    ap.add_argument("--out", type=Path, default=None, help="JSON output (default: print only)")
    ap.add_argument("--plot", type=Path, default=None, help="also draw the plot there (PNG)")
    args = ap.parse_args(argv)
    meta = machine_info(mode=mode_of(args))
    rows = study(*SIZES[mode_of(args)])
    print("\n".join(report(rows)))
    if args.plot:
        plot(rows, args.plot)
    if args.out:
        write_json(args.out, {"meta": meta, "obstacles": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
