"""``iapf reproduce``: the paper's Table III and figures from configs/paper/e1..e6.toml."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from .config import ConfigError, load_config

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


def default_config_dir() -> Path:
    """The repository's ``configs/paper`` folder."""
    return Path(__file__).resolve().parents[1] / "configs" / "paper"


def load_paper_problems(config_dir=None, dtype=None):
    """Loads e1.toml ... e6.toml from ``config_dir`` (default: the repo's)."""
    d = Path(config_dir) if config_dir else default_config_dir()
    if not d.is_dir():
        raise ConfigError(f"{d}: no such folder (pass --configs DIR with e1.toml ... e6.toml)")
    return [load_config(d / f"{name}.toml", dtype) for name in PAPER_TABLE3]


def run_all(problems):
    """Runs I-APF, T-APF and I-APF without v on each problem, recording paths and forces.

    Returns:
      a list (per problem) of dicts label -> Result.
    """
    import jax

    from .planner import plan
    from .types import Options

    jplan = jax.jit(plan, static_argnames="options")
    variants = {"I-APF": dict(method="iapf"), "T-APF": dict(method="tapf"), "I-APF (no v)": dict(aux=False)}
    out = []
    for prob in problems:
        runs = {}
        for label, kw in variants.items():
            opts = Options(max_steps=prob.max_steps, record=True, **kw)
            runs[label] = jax.device_get(jplan(prob.start, prob.params, prob.env, opts))
        out.append(runs)
    return out


def table_rows(problems, runs):
    """One dict per environment: ours beside the paper's, and whether they match."""
    from .cli import STATUS_NAMES

    rows = []
    for prob, r in zip(problems, runs):
        ia, ta, nv = r["I-APF"], r["T-APF"], r["I-APF (no v)"]
        p_steps, p_erg, p_dtrav = PAPER_TABLE3[prob.name]
        steps, erg, dtrav = int(ia.steps), float(ia.e_rg), float(ia.d_trav)
        match = (int(ia.status) == 1 and steps == p_steps and round(erg, 4) == p_erg
                 and round(dtrav, 2) == p_dtrav)
        rows.append({
            "env": prob.name, "m": float(prob.params.m),
            "status": STATUS_NAMES[int(ia.status)], "steps": steps, "paper_steps": p_steps,
            "e_rg": erg, "paper_e_rg": p_erg, "d_trav": dtrav, "paper_d_trav": p_dtrav,
            "min_clearance": float(ia.min_clearance), "match": bool(match),
            "tapf_status": STATUS_NAMES[int(ta.status)], "tapf_final_x": float(ta.final[0]),
            "no_v_status": STATUS_NAMES[int(nv.status)], "no_v_final_x": float(nv.final[0]),
        })
    return rows


def markdown_table(rows) -> str:
    """Table III (ours beside the paper's) as markdown."""
    head = ("| Env | m | Steps | paper | E_rg | paper | D_trav | paper | min clearance | match "
            "| T-APF | I-APF without v |\n|---|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        lines.append(
            f"| {r['env'].upper()} | {r['m']:g} | {r['steps']} | {r['paper_steps']} | {r['e_rg']:.4f} | "
            f"{r['paper_e_rg']:.4f} | {r['d_trav']:.2f} | {r['paper_d_trav']:.2f} | {r['min_clearance']:.3f} | "
            f"{'yes' if r['match'] else 'NO'} | {r['tapf_status']} at x={r['tapf_final_x']:.2f} | "
            f"{r['no_v_status']} at x={r['no_v_final_x']:.2f} |")
    d = np.mean([r["d_trav"] for r in rows])
    e = np.mean([r["e_rg"] for r in rows])
    lines.append(f"| mean | | | | {e:.4f} | {PAPER_MEANS[1]:.4f} | {d:.2f} | {PAPER_MEANS[0]:.2f} | | | | |")
    return "\n".join(lines)


def surfaces(problem, n: int = 161):
    """T-APF and I-APF potential grids over [-0.5, 10.5] x [0, 10] for ``problem``."""
    import jax
    import jax.numpy as jnp

    from .potentials import iapf_potential, tapf_potential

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


def main(out: Path, as_json: bool = False, configs=None, precision: str = "float64") -> int:
    """Runs the reproduction; prints the table; writes figures and tables to ``out``.

    Returns:
      0 when every environment matches Table III, else 1.
    """
    from . import plotting
    from .cli import atomic_write_bytes, dtype_of

    problems = load_paper_problems(configs, dtype_of(precision))
    print(f"planning E1-E6 ({precision}): I-APF, T-APF, I-APF without v ...", file=sys.stderr)
    runs = run_all(problems)
    rows = table_rows(problems, runs)
    md = markdown_table(rows)
    if as_json:
        for r in rows:
            print(json.dumps(r))
    else:
        print(md)
    out = Path(out)
    atomic_write_bytes(out / "table3.md", (md + "\n").encode())
    atomic_write_bytes(out / "table3.json", (json.dumps(rows, indent=1) + "\n").encode())

    titles = [f"{p.name.upper()}: I-APF {r['steps']} steps, T-APF {r['tapf_status']}" for p, r in zip(problems, rows)]
    paths = [{k: np.asarray(v.trajectory)[: int(v.steps) + 1] for k, v in run.items()} for run in runs]
    written = [plotting.save(plotting.paths_figure(problems, paths, titles), out / "paths.png")]
    for label, name in (("I-APF", "forces.png"), ("I-APF (no v)", "forces_no_v.png")):
        fig = plotting.forces_figure(
            problems, [r[label].forces for r in runs], [r[label].steps for r in runs],
            [f"{p.name.upper()}: {label}" for p in problems])
        written.append(plotting.save(fig, out / name))
    grids, titles = [], []
    for prob in (problems[0], problems[5]):
        t, i = surfaces(prob)
        grids += [t, i]
        titles += [f"T-APF potential, {prob.name.upper()}", f"I-APF potential, {prob.name.upper()}"]
    written.append(plotting.save(plotting.surfaces_figure(grids, titles), out / "surfaces.png"))
    print("wrote " + ", ".join(str(p) for p in [out / "table3.md", out / "table3.json", *written]), file=sys.stderr)
    ok = all(r["match"] for r in rows)
    if not ok:
        print("iapf: Table III NOT reproduced (see the match column)", file=sys.stderr)
    return 0 if ok else 1
