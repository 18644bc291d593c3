"""The paper's Table III: its values, our runs of E1-E6 beside them, and the potential grids of its figures.

Pure: problems come in (``iapf_jax.io.config.load_paper_problems`` reads the
shipped configs), rows and arrays go out; ``iapf reproduce`` prints and writes them.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .planner import plan
from .potentials import iapf_potential, tapf_potential
from .types import Options, Problem, Result, Status

__all__ = [
    "PAPER_MEANS",
    "PAPER_TABLE3",
    "VARIANTS",
    "markdown_table",
    "matches",
    "run_all",
    "surfaces",
    "table_rows",
]

# Table III of the paper: steps, E_rg, D_trav (m is in the configs).
PAPER_TABLE3 = {
    "e1": (1072, 0.0016, 10.72),
    "e2": (1020, 0.0098, 10.20),
    "e3": (1038, 0.0091, 10.38),
    "e4": (1197, 0.0059, 11.97),
    "e5": (1407, 0.0098, 14.07),
    "e6": (1422, 0.0099, 14.22),
}
PAPER_MEANS = (11.93, 0.0077)  # D_trav, E_rg (abstract)


# The three planners of the comparison, by label: options beside max_steps and record.
VARIANTS: dict[str, dict[str, Any]] = {
    "I-APF": {"method": "iapf"},
    "T-APF": {"method": "tapf"},
    "I-APF (no v)": {"aux": False},
}


def run_all(problems: list[Problem], on_done=None) -> list[dict[str, Result]]:
    """Runs every planner of :data:`VARIANTS` on each problem, recording paths and forces.

    ``on_done()`` (optional) is called after each run (a progress bar's step).

    Returns:
      a list (per problem) of dicts label -> Result (host arrays).
    """
    out = []
    for prob in problems:
        runs = {}
        for label, kw in VARIANTS.items():
            opts = Options(max_steps=prob.max_steps, record=True, **kw)
            runs[label] = jax.device_get(plan(prob.start, prob.params, prob.env, opts))
            if on_done is not None:
                on_done()
        out.append(runs)
    return out


def matches(result: Result, name: str) -> bool:
    """Whether an I-APF result equals Table III's row ``name`` to the paper's printed digits."""
    p_steps, p_erg, p_dtrav = PAPER_TABLE3[name]
    return (
        int(result.status) == Status.REACHED
        and int(result.steps) == p_steps
        and round(float(result.e_rg), 4) == p_erg
        and round(float(result.d_trav), 2) == p_dtrav
    )


def table_rows(problems, runs):
    """One dict per environment: ours beside the paper's, and whether they match."""
    rows = []
    for prob, r in zip(problems, runs):
        ia, ta, nv = r["I-APF"], r["T-APF"], r["I-APF (no v)"]
        p_steps, p_erg, p_dtrav = PAPER_TABLE3[prob.name]
        rows.append(
            {
                "env": prob.name,
                "m": float(prob.params.m),
                "status": Status(int(ia.status)).label,
                "steps": int(ia.steps),
                "paper_steps": p_steps,
                "e_rg": float(ia.e_rg),
                "paper_e_rg": p_erg,
                "d_trav": float(ia.d_trav),
                "paper_d_trav": p_dtrav,
                "min_clearance": float(ia.min_clearance),
                "match": matches(ia, prob.name),
                "tapf_status": Status(int(ta.status)).label,
                "tapf_final_x": float(ta.final[0]),
                "no_v_status": Status(int(nv.status)).label,
                "no_v_final_x": float(nv.final[0]),
            }
        )
    return rows


def markdown_table(rows) -> str:
    """Table III (ours beside the paper's) as markdown."""
    head = (
        "| Env | m | Steps | paper | E_rg | paper | D_trav | paper | min clearance | match "
        "| T-APF | I-APF without v |\n|---|---|---|---|---|---|---|---|---|---|---|---|"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"| {r['env'].upper()} | {r['m']:g} | {r['steps']} | {r['paper_steps']} | {r['e_rg']:.4f} | "
            f"{r['paper_e_rg']:.4f} | {r['d_trav']:.2f} | {r['paper_d_trav']:.2f} | {r['min_clearance']:.3f} | "
            f"{'yes' if r['match'] else 'NO'} | {r['tapf_status']} at x={r['tapf_final_x']:.2f} | "
            f"{r['no_v_status']} at x={r['no_v_final_x']:.2f} |"
        )
    d = np.mean([r["d_trav"] for r in rows])
    e = np.mean([r["e_rg"] for r in rows])
    lines.append(f"| mean | | | | {e:.4f} | {PAPER_MEANS[1]:.4f} | {d:.2f} | {PAPER_MEANS[0]:.2f} | | | | |")
    return "\n".join(lines)


def surfaces(problem, n: int = 161):
    """T-APF and I-APF potential grids (X, Y, U), each (n, n), over [-0.5, 10.5] x [0, 10] for ``problem``."""
    dtype = problem.start.dtype
    xs = jnp.linspace(-0.5, 10.5, n, dtype=dtype)
    ys = jnp.linspace(0.0, 10.0, n, dtype=dtype)
    X, Y = jnp.meshgrid(xs, ys)
    q = jnp.stack([X.ravel(), Y.ravel()], axis=1)
    out = []
    for fn in (tapf_potential, iapf_potential):
        u = jax.jit(jax.vmap(fn, in_axes=(0, None, None)))(q, problem.params, problem.env)
        out.append((np.asarray(X), np.asarray(Y), np.asarray(u).reshape(X.shape)))
    return out
