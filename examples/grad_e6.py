"""Plot dD/d(gain) on E6 for each gain, D the smooth path length to arrival.

For each of xi, eta, r, m, n_aux, n_adapt, the gain is swept over +-20% of its
paper value (the others held at the paper's), and ``jax.vmap(jax.grad(...))``
gives the smooth ``arrival_length`` and its derivative at every point in one
compiled call. The top row shows D (line) over the exact D_trav = steps * c
(dots); the bottom row its derivative, the paper value marked. Gains whose run
does not reach the goal (small changes flip success; docs/reading.md) are left as
gaps and marked with a grey tick at the bottom of the top row.

    .venv/bin/python examples/grad_e6.py [--out out/grad_e6.png] [--points 41]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from iapf_jax import Options, Params, load_config  # noqa: E402
from iapf_jax.metrics import path_metrics  # noqa: E402
from iapf_jax.types import GAINS  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/grad_e6.png")
    ap.add_argument("--points", type=int, default=41)
    args = ap.parse_args()

    prob = load_config(ROOT / "configs" / "paper" / "e6.toml")
    opts = Options(max_steps=1800, loop="checkpointed", obstacle_loop="vectorized")
    scale = np.linspace(0.8, 1.2, args.points)
    # one flat batch: gain g varies along rows g * points ... (g + 1) * points - 1
    cols = {k: np.full(len(GAINS) * args.points, float(getattr(prob.params, k))) for k in Params._fields}
    for g, k in enumerate(GAINS):
        cols[k][g * args.points : (g + 1) * args.points] *= scale
    batch = Params(**{k: jnp.asarray(v) for k, v in cols.items()})

    def value_and_metrics(p):
        m = path_metrics(prob.start, p, prob.env, opts)
        return m.arrival_length, m

    fn = jax.jit(jax.vmap(jax.value_and_grad(value_and_metrics, has_aux=True)))
    (_, m), grads = fn(batch)

    fig, axes = plt.subplots(2, len(GAINS), figsize=(3.2 * len(GAINS), 5.6), sharex="col")
    for g, k in enumerate(GAINS):
        rows = slice(g * args.points, (g + 1) * args.points)
        x = cols[k][rows]
        reached = np.asarray(m.status[rows]) == 1
        ax = axes[0, g]
        only = lambda v, rows=rows, reached=reached: np.where(reached, np.asarray(v[rows]), np.nan)  # noqa: E731
        ax.plot(x, only(m.arrival_length), "-", label="arrival length (smooth)")
        ax.plot(x, only(m.d_trav), ".", ms=3, label="D_trav (exact)")
        ax.plot(
            x[~reached],
            np.full((~reached).sum(), np.nanmin(only(m.arrival_length))),
            "|",
            color="0.5",
            label="not reached",
        )
        ax.axvline(float(getattr(prob.params, k)), color="0.6", lw=0.8)
        ax.set_title(k)
        axes[1, g].plot(x, only(getattr(grads, k)), ".-", ms=3, color="C3")
        axes[1, g].axhline(0.0, color="0.6", lw=0.8)
        axes[1, g].axvline(float(getattr(prob.params, k)), color="0.6", lw=0.8)
        axes[1, g].set_xlabel(k)
    axes[0, 0].set_ylabel("D to arrival")
    axes[1, 0].set_ylabel("dD / d gain")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle("E6: path length to arrival and its gradient (jax.vmap(jax.grad), checkpointed loop)")
    fig.tight_layout()
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    at_paper = {k: float(getattr(grads, k)[g * args.points + args.points // 2]) for g, k in enumerate(GAINS)}
    print("dD/d gain at the paper's E6 gains:", {k: round(v, 5) for k, v in at_paper.items()})
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
