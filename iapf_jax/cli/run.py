"""``iapf run CONFIG...``: plan the path of each config; a table, JSON lines and/or a figure."""

from __future__ import annotations

import sys

from .. import plotting
from ..io.config import load_config
from ..planner import plan, plan_path
from ..types import Options
from .common import (
    add_cache,
    UsageError,
    add_json,
    add_method,
    add_precision,
    check_figure_path,
    dtype_of,
    format_table,
    parent,
)
from .common import dumps, result_record, set_precision

_COLUMNS = ["name", "method", "status", "steps", "e_rg", "d_trav", "min_clearance", "final"]


def add_parser(sub) -> None:
    """Registers ``run`` on the ``iapf`` subparsers ``sub``."""
    parents = [
        parent(add_cache, add_method, add_precision, lambda p: add_json(p, "one JSON object per line per config"))
    ]
    p = sub.add_parser("run", help="plan the path of each config", parents=parents)
    p.add_argument("configs", nargs="+", metavar="CONFIG", help="TOML config file(s)")
    p.add_argument("--plot", metavar="PATH", help="draw the path(s) to PATH (.png, .pdf or .svg)")
    p.set_defaults(func=main)


def main(args) -> int:
    set_precision(args.precision)
    problems = [load_config(p, dtype_of(args.precision)) for p in args.configs]
    if args.plot:
        check_figure_path(args.plot, "--plot")
    rows, trajs = [], []
    for path, prob in zip(args.configs, problems):
        opts = Options(method=args.method, aux=not args.no_aux, max_steps=prob.max_steps)
        if args.plot:  # buffers sized to the run, not to max_steps
            try:
                res = plan_path(prob.start, prob.params, prob.env, opts)
            except ValueError as err:
                raise UsageError(f"--plot {args.plot}: {path}: {err}") from None
        else:
            res = plan(prob.start, prob.params, prob.env, opts)
        row = {
            "config": str(path),
            "name": prob.name,
            "method": args.method,
            "aux": opts.aux and args.method == "iapf",
            "precision": args.precision,
            **result_record(res),
        }
        rows.append(row)
        if res.trajectory is not None:
            trajs.append(res.trajectory[: int(res.steps) + 1])
        if args.json:
            print(dumps(row), flush=True)
    if not args.json:
        print(format_table(rows, _COLUMNS))
    if args.plot:
        label = args.method.upper() + ("" if args.method == "tapf" or not args.no_aux else " (no v)")
        plotting.save(plotting.paths_figure(problems, [{label: t} for t in trajs]), args.plot)
        print(f"wrote {args.plot}", file=sys.stderr)
    return 0
