"""``iapf reproduce``: the paper's Table III and figures from the shipped configs/paper/e1..e6.toml."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from .. import paper, plotting
from ..io.atomic import atomic_write_bytes
from ..io.config import load_paper_problems
from ..programs import compile_note
from .common import add_cache, add_json, add_precision, check_output_path, dtype_of, dumps, parent, set_precision
from .progress import add_progress, bar, wanted


def add_parser(sub) -> None:
    """Registers ``reproduce`` on the ``iapf`` subparsers ``sub``."""
    parents = [parent(add_cache, add_precision, lambda p: add_json(p, "print the table as JSON lines"), add_progress)]
    p = sub.add_parser("reproduce", help="reproduce the paper's Table III and figures", parents=parents)
    p.add_argument("--out", default="out/reproduce", metavar="DIR", help="where the figures go (default: %(default)s)")
    p.add_argument(
        "--configs", default=None, metavar="DIR", help="folder with e1.toml ... e6.toml (default: the shipped ones)"
    )
    p.set_defaults(func=main)


def main(args) -> int:
    """Runs the reproduction; prints the table; writes figures and tables to ``--out``.

    Returns:
      0 when every environment matches Table III, else 1.
    """
    set_precision(args.precision)
    check_output_path(args.out, "--out", folder=True)
    out = Path(args.out)
    problems = load_paper_problems(args.configs, dtype_of(args.precision))
    print(f"planning E1-E6 ({args.precision}): I-APF, T-APF, I-APF without v ...", file=sys.stderr)
    with compile_note("the paper's planners for E1-E6", f"reproduce/{args.precision}"):
        with bar(len(problems) * len(paper.VARIANTS), wanted(args), "run") as pb:
            runs = paper.run_all(problems, on_done=pb.update)
    rows = paper.table_rows(problems, runs)
    md = paper.markdown_table(rows)
    if args.json:
        for r in rows:
            print(dumps(r))
    else:
        print(md)
    atomic_write_bytes(out / "table3.md", (md + "\n").encode())
    atomic_write_bytes(out / "table3.json", (dumps(rows, indent=1) + "\n").encode())

    titles = [f"{p.name.upper()}: I-APF {r['steps']} steps, T-APF {r['tapf_status']}" for p, r in zip(problems, rows)]
    paths = [{k: np.asarray(v.trajectory)[: int(v.steps) + 1] for k, v in run.items()} for run in runs]
    written = [plotting.save(plotting.paths_figure(problems, paths, titles), out / "paths.png")]
    for label, name in (("I-APF", "forces.png"), ("I-APF (no v)", "forces_no_v.png")):
        fig = plotting.forces_figure(
            problems,
            [r[label].forces for r in runs],
            [r[label].steps for r in runs],
            [f"{p.name.upper()}: {label}" for p in problems],
        )
        written.append(plotting.save(fig, out / name))
    grids, grid_titles = [], []
    for prob in (problems[0], problems[5]):
        t, i = paper.surfaces(prob)
        grids += [t, i]
        grid_titles += [f"T-APF potential, {prob.name.upper()}", f"I-APF potential, {prob.name.upper()}"]
    written.append(plotting.save(plotting.surfaces_figure(grids, grid_titles), out / "surfaces.png"))
    print("wrote " + ", ".join(str(p) for p in [out / "table3.md", out / "table3.json", *written]), file=sys.stderr)
    ok = all(r["match"] for r in rows)
    if not ok:
        print("iapf: Table III NOT reproduced (see the match column)", file=sys.stderr)
    return 0 if ok else 1
