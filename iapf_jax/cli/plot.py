"""``iapf plot RESULTS``: figures of a sweep's results table (heatmap, start map, re-run paths)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from .. import plotting
from ..io.config import load_config
from ..io.store import config_digest
from ..io.tables import column, read_table
from ..potentials import get_method
from ..sweep import AXES, MAX_RECORD_ROWS, record_rows
from ..types import Options, Status
from .common import UsageError, add_cache, check_figure_path, dtype_of, parent, set_precision


def add_parser(sub) -> None:
    """Registers ``plot`` on the ``iapf`` subparsers ``sub``."""
    p = sub.add_parser("plot", help="figures of a sweep's results table", parents=[parent(add_cache)])
    p.add_argument("results", metavar="RESULTS", help="a table written by `iapf sweep` (.parquet or .csv)")
    p.add_argument("--kind", choices=["heatmap", "starts", "paths"], default="heatmap")
    p.add_argument("--x", default=None, metavar="AXIS", help="heatmap x axis (starts: default start_x)")
    p.add_argument("--y", default=None, metavar="AXIS", help="heatmap y axis (starts: default start_y)")
    p.add_argument("--metric", choices=list(plotting.METRIC_LABELS), default="success")
    p.add_argument(
        "--config", default=None, metavar="CFG", help="only rows of this config; paths and starts draw its obstacles"
    )
    p.add_argument("--rows", default=None, metavar="I,J,...", help="paths: run ids to re-run with record=True")
    p.add_argument("--out", default=None, metavar="PNG", help="figure path (.png, .pdf, .svg)")
    p.set_defaults(func=main)


def _numeric(table, name: str, path, flag: str) -> np.ndarray:
    if name not in table.column_names:
        raise UsageError(f"{flag} {name}: no such column in {path} (columns: {', '.join(table.column_names)})")
    col = table.column(name)
    if not (pa.types.is_integer(col.type) or pa.types.is_floating(col.type)):
        raise UsageError(f"{flag} {name}: column of {path} is not numeric ({col.type})")
    return col.to_numpy()


def _status(table, path) -> np.ndarray:
    if "status" not in table.column_names:
        raise UsageError(f"RESULTS needs column status: not in {path} (columns: {', '.join(table.column_names)})")
    return column(table, "status")


def _fig_path(args, default_suffix: str) -> Path:
    out = Path(args.out) if args.out else Path(args.results).with_name(Path(args.results).stem + default_suffix)
    return check_figure_path(out, "--out")


def _config_names(table) -> set[str]:
    """The configs a table's rows name (none without a config column)."""
    return set(table.column("config").to_pylist()) if "config" in table.column_names else set()


def _config_key(table, config) -> str:
    """The table's name for the config file ``config``: as given when the table names it so, else its stem."""
    return config if config in _config_names(table) else Path(config).stem


def _select_config(table, args):
    if args.config is None:
        return table
    names = _config_names(table)
    key = _config_key(table, args.config)
    if key not in names:
        raise UsageError(f"--config {args.config}: not in {args.results} (configs: {', '.join(sorted(names))})")
    return table.filter(pc.equal(table.column("config"), key))


def main(args) -> int:
    table, meta = read_table(args.results)
    _status(table, args.results)
    for col in ("steps", "d_trav"):
        _numeric(table, col, args.results, "RESULTS needs column")
    if args.kind == "paths":
        return _plot_paths(args, table, meta)
    if args.rows is not None:
        raise UsageError("--rows is for --kind paths")
    table = _select_config(table, args)
    if table.num_rows == 0:
        raise UsageError(f"{args.results}: no rows to plot" + (f" for --config {args.config}" if args.config else ""))
    status = _status(table, args.results)
    steps, d_trav = (table.column(c).to_numpy() for c in ("steps", "d_trav"))
    if args.kind == "heatmap":
        if args.x is None or args.y is None:
            raise UsageError("--kind heatmap needs --x AXIS and --y AXIS")
        out = _fig_path(args, f"-{args.metric}-{args.x}-{args.y}.png")
        x = _numeric(table, args.x, args.results, "--x")
        y = _numeric(table, args.y, args.results, "--y")
        ux, uy, grid, _ = plotting.aggregate(x, y, status, d_trav, steps, args.metric)
        fig = plotting.heatmap_figure(ux, uy, grid, args.x, args.y, args.metric, title=Path(args.results).name)
    else:
        out = _fig_path(args, "-starts.png")
        x = _numeric(table, args.x or "start_x", args.results, "--x")
        y = _numeric(table, args.y or "start_y", args.results, "--y")
        ux, uy, grid, count = plotting.aggregate(x, y, status, d_trav, steps, "success")
        gx, gy = (a.ravel() for a in np.meshgrid(ux, uy))
        has = count.ravel() > 0
        if args.config and meta is not None:
            _check_config_digest(meta, _config_key(table, args.config), args.config)
        env = load_config(args.config, dtype_of("float32")).env if args.config else None
        fig = plotting.starts_figure(gx[has], gy[has], grid.ravel()[has], env, title=Path(args.results).name)
    plotting.save(fig, out)
    print(f"wrote {out}", file=sys.stderr)
    return 0


def _plot_paths(args, table, meta) -> int:
    if args.config is None or args.rows is None:
        raise UsageError("--kind paths needs --config CFG and --rows I,J,...")
    if meta is None:
        raise UsageError(
            f"--kind paths: {args.results} has no sweep metadata (a CSV table); "
            "re-running its rows needs the Parquet table, which records method, options and precision"
        )
    try:
        rows = [int(s) for s in args.rows.split(",")]
    except ValueError:
        raise UsageError(f"--rows {args.rows}: expected comma-separated run ids") from None
    if not 0 < len(rows) <= MAX_RECORD_ROWS:
        raise UsageError(f"--rows: between 1 and {MAX_RECORD_ROWS} runs, got {len(rows)}")
    out = _fig_path(args, "-paths.png")
    runs = _numeric(table, "run", args.results, "RESULTS needs column")
    precision = meta.get("precision", "float32")
    if precision not in ("float32", "float64"):
        raise UsageError(f"malformed sweep metadata (precision {precision!r})")
    set_precision(precision)
    problem = load_config(args.config, dtype_of(precision))
    key = _config_key(table, args.config)  # the config's stem is problem.name
    configs = table.column("config").to_pylist() if "config" in table.column_names else [key] * len(runs)
    where = {int(r): i for i, r in enumerate(runs)}
    axes = [c for c in table.column_names if c in AXES]
    sel = []
    for r in rows:
        if r not in where:
            raise UsageError(f"--rows: run {r} is not in {args.results}")
        if configs[where[r]] != key:
            raise UsageError(f"--rows: run {r} is of config {configs[where[r]]!r}, not {key!r}")
        sel.append(where[r])
    _check_config_digest(meta, key, args.config)
    values = {a: np.asarray([float(table.column(a)[i].as_py()) for i in sel], np.float64) for a in axes}
    res = record_rows(problem, values, _options_of(meta, key, problem), dtype_of(precision))
    assert res.trajectory is not None  # record_rows records
    paths = [res.trajectory[k, : int(res.steps[k]) + 1] for k in range(len(rows))]
    labels = [f"run {r}: {Status(int(res.status[k])).label}, {int(res.steps[k])} steps" for k, r in enumerate(rows)]
    goal = np.stack(
        [values.get(f"goal_{xy}", np.full(len(rows), float(problem.env.goal[j]))) for j, xy in enumerate("xy")], 1
    )
    fig = plotting.runs_figure(
        problem.env._replace(goal=jnp.asarray(goal)),
        paths,
        labels,
        res.trajectory[:, 0],
        title=f"{key}: runs {args.rows}",
    )
    plotting.save(fig, out)
    print(f"wrote {out}", file=sys.stderr)
    return 0


def _options_of(meta: dict, key: str, problem) -> Options:
    """The sweep's options for config ``key`` (from the table's metadata, else the config's)."""
    fields = {f.name for f in dataclasses.fields(Options)}
    try:
        for cfg, opts in zip(meta.get("configs", []), meta.get("options", [])):
            if cfg.get("name") == key:
                options = Options(**{k: v for k, v in opts.items() if k in fields})
                get_method(options.method)
                return options
    except (AttributeError, TypeError, ValueError) as err:
        raise UsageError(f"malformed sweep metadata (options of {key!r}): {err}") from None
    return Options(max_steps=problem.max_steps)


def _check_config_digest(meta: dict, key: str, config) -> None:
    """UsageError unless ``config`` is byte for byte the file the sweep ran for ``key`` (its sha256)."""
    try:
        recorded = next((c.get("sha256") for c in meta.get("configs", []) if c.get("name") == key), None)
    except (AttributeError, TypeError):
        raise UsageError("malformed sweep metadata (configs)") from None
    if recorded is not None and recorded != config_digest(config):
        raise UsageError(
            f"--config {config}: differs from the config the sweep ran for {key!r} (sha256); re-running its rows "
            "needs that file"
        )
