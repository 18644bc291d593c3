"""``iapf sweep`` and ``iapf plot``: batched sweeps to a table on disk, and their figures.

A sweep writes each finished chunk to ``OUT.parts/chunk-NNNNNN.parquet`` next to
a ``manifest.json`` holding the sweep's spec; at the end the chunks are joined
into ``OUT`` through a temporary file and a rename, and the parts folder is
removed. A killed sweep so leaves no half-written table, and ``--resume``
reruns only the missing chunks (after checking the spec matches) and gives the
same table.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import shutil
import sys
import time
from pathlib import Path

from ._io import atomic_path
from .cli import STATUS_NAMES, UsageError, atomic_write_bytes, check_output_path, dtype_of, set_precision

_MANIFEST_VERSION = 1
_META_KEY = b"iapf_sweep"
_FIG_SUFFIXES = (".png", ".pdf", ".svg")


def add_parser(sub) -> None:
    """Registers ``sweep`` and ``plot`` on the ``iapf`` subparsers ``sub``."""
    p = sub.add_parser("sweep", help="run a batched parameter sweep to a parquet/CSV table")
    p.add_argument("configs", nargs="+", metavar="CONFIG", help="TOML config file(s); each is swept")
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="NAME=START:STOP:NUM|v1,v2,...",
        help="a grid axis (repeatable; axes are crossed)",
    )
    p.add_argument(
        "--random",
        dest="randoms",
        action="append",
        default=[],
        metavar="NAME=LO:HI",
        help="a uniformly sampled axis (repeatable; drawn jointly --samples times)",
    )
    p.add_argument("--samples", type=int, default=0, metavar="N", help="number of random draws")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the random draws (default 0)")
    p.add_argument("--precision", choices=["float32", "float64"], default="float32")
    p.add_argument("--chunk", type=int, default=4096, metavar="N", help="runs per compiled batch (default 4096)")
    p.add_argument("--max-steps", type=int, default=None, metavar="N", help="step limit (default: each config's)")
    p.add_argument("--method", choices=["iapf", "tapf"], default="iapf")
    p.add_argument("--no-aux", action="store_true", help="switch off the auxiliary force v (eq 18)")
    p.add_argument("--out", required=True, metavar="PATH", help="the results table")
    p.add_argument("--format", choices=["parquet", "csv"], default=None, help="default: from the suffix of --out")
    p.add_argument("--resume", action="store_true", help="continue an interrupted sweep from PATH.parts/")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("plot", help="figures of a sweep's results table")
    p.add_argument("results", metavar="RESULTS", help="a table written by `iapf sweep` (.parquet or .csv)")
    p.add_argument("--kind", choices=["heatmap", "starts", "paths"], default="heatmap")
    p.add_argument("--x", default=None, metavar="AXIS", help="heatmap x axis (starts: default start_x)")
    p.add_argument("--y", default=None, metavar="AXIS", help="heatmap y axis (starts: default start_y)")
    p.add_argument("--metric", choices=["success", "d_trav", "steps"], default="success")
    p.add_argument(
        "--config", default=None, metavar="CFG", help="only rows of this config; paths and starts draw its obstacles"
    )
    p.add_argument("--rows", default=None, metavar="I,J,...", help="paths: run ids to re-run with record=True")
    p.add_argument("--out", default=None, metavar="PNG", help="figure path (.png, .pdf, .svg)")
    p.set_defaults(func=_cmd_plot)


# ----------------------------------------------------------------------------- sweep


def _out_format(out: Path, fmt: str | None) -> str:
    by_suffix = {".csv": "csv", ".parquet": "parquet", ".pq": "parquet"}.get(out.suffix.lower())
    if fmt and by_suffix and fmt != by_suffix:
        raise UsageError(f"--format {fmt} does not match --out {out} (a {by_suffix} name)")
    if not fmt and not by_suffix:
        raise UsageError(f"--out {out}: name it .parquet or .csv, or pass --format")
    check_output_path(out, "--out")
    return fmt or by_suffix


def _spec(args):
    from .sweep import SweepSpec, parse_random, parse_set

    return SweepSpec(
        axes=tuple(parse_set(s) for s in args.sets),
        random=tuple(parse_random(s) for s in args.randoms),
        samples=args.samples,
        seed=args.seed,
    )


def _case_names(paths: list[str], problems) -> list[str]:
    names = [p.name for p in problems]
    return names if len(set(names)) == len(names) else [str(p) for p in paths]


def _manifest(args, spec, problems, names, options_list) -> dict:
    configs = []
    for path, name in zip(args.configs, names):
        configs.append({"path": str(path), "name": name, "sha256": hashlib.sha256(Path(path).read_bytes()).hexdigest()})
    return {
        "version": _MANIFEST_VERSION,
        "spec": spec.to_json(),
        "configs": configs,
        "precision": args.precision,
        "chunk": args.chunk,
        "options": [dataclasses.asdict(o) for o in options_list],
        "runs": spec.runs * len(problems),
    }


def _check_resume(parts: Path, manifest: dict, resume: bool) -> None:
    mpath = parts / "manifest.json"
    if not parts.exists():
        return
    if not resume:
        raise UsageError(f"{parts} holds an unfinished sweep: pass --resume to continue it, or delete it")
    try:
        old = json.loads(mpath.read_text())
    except (OSError, ValueError):
        raise UsageError(f"{mpath}: missing or unreadable; delete {parts} to start afresh") from None
    for key, value in manifest.items():
        if old.get(key) != value:
            raise UsageError(f"--resume: the sweep in {parts} differs in {key!r}; delete it or rerun it as it was")


class _Progress:
    """A plain-text progress bar on a stream: runs done, runs/s, time left."""

    def __init__(self, total: int, done: int, stream, enabled: bool):
        self.total, self.first, self.stream, self.enabled = total, done, stream, enabled
        self.t0 = self.last = time.perf_counter()
        self.tty = enabled and hasattr(stream, "isatty") and stream.isatty()

    def __call__(self, done: int, final: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not final and now - self.last < (0.2 if self.tty else 5.0):
            return
        self.last = now
        rate = (done - self.first) / max(now - self.t0, 1e-9)
        left = (self.total - done) / rate if rate > 0 else float("nan")
        frac = done / self.total if self.total else 1.0
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        line = f"[{bar}] {100 * frac:5.1f}% {done}/{self.total} runs  {rate:,.0f} runs/s  left {_hms(left)}"
        end = "\n" if final or not self.tty else ""
        print(("\r" if self.tty else "") + line, end=end, file=self.stream, flush=True)


def _hms(sec: float) -> str:
    if not math.isfinite(sec):
        return "?"
    sec = round(sec)
    return f"{sec // 3600}:{sec // 60 % 60:02d}:{sec % 60:02d}"


def _write_table(table, path: Path, fmt: str, metadata: dict) -> None:
    """Writes the final table through a temporary file in the same folder and a rename."""
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    with atomic_path(path) as tmp:
        if fmt == "parquet":
            meta = dict(table.schema.metadata or {})
            meta[_META_KEY] = json.dumps(metadata).encode()
            pq.write_table(table.replace_schema_metadata(meta), tmp)
        else:
            pacsv.write_csv(table, tmp)


def _cmd_sweep(args) -> int:
    set_precision(args.precision)
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from .config import load_config
    from .sweep import Case, chunks, columns_to_table, iter_chunks
    from .types import Options

    out = Path(args.out)
    fmt = _out_format(out, args.format)
    if args.chunk < 1:
        raise UsageError(f"--chunk must be >= 1, got {args.chunk}")
    if args.max_steps is not None and args.max_steps < 1:
        raise UsageError(f"--max-steps must be >= 1, got {args.max_steps}")
    spec = _spec(args)
    # a chunk larger than one problem's runs would only run padding
    args.chunk = min(args.chunk, max(spec.runs, 1))
    dtype = dtype_of(args.precision)
    problems = [load_config(p, dtype) for p in args.configs]
    names = _case_names(args.configs, problems)
    cases = [Case(n, p.start, p.params, p.env) for n, p in zip(names, problems)]
    options_list = [
        Options(method=args.method, aux=not args.no_aux, max_steps=args.max_steps or p.max_steps) for p in problems
    ]
    manifest = _manifest(args, spec, problems, names, options_list)
    parts = Path(str(out) + ".parts")
    _check_resume(parts, manifest, args.resume)
    parts.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(parts / "manifest.json", json.dumps(manifest, indent=1).encode())

    def part(ch) -> Path:
        return parts / f"chunk-{ch.index:06d}.parquet"

    all_chunks = chunks(spec, len(cases), args.chunk)
    total = manifest["runs"]
    done = sum(ch.hi - ch.lo for ch in all_chunks if part(ch).exists())
    if done:
        print(f"resuming: {done} of {total} runs already done", file=sys.stderr)
    bar = _Progress(total, done, sys.stderr, not args.no_progress)
    for ch, cols in iter_chunks(
        cases, spec, options=options_list, chunk=args.chunk, dtype=np.dtype(dtype), skip=lambda ch: part(ch).exists()
    ):
        sink = pa.BufferOutputStream()
        pq.write_table(columns_to_table(cols), sink)
        atomic_write_bytes(part(ch), sink.getvalue().to_pybytes())
        done += ch.hi - ch.lo
        bar(done)
    bar(done, final=True)

    table = pa.concat_tables([pq.read_table(part(ch)) for ch in all_chunks])
    _write_table(table, out, fmt, manifest)
    shutil.rmtree(parts)
    print(f"wrote {out} ({table.num_rows} rows, {fmt})", file=sys.stderr)
    print(summary(table))
    return 0


def summary(table) -> str:
    """Counts per status, success rate and D_trav statistics of the reached runs."""
    import numpy as np

    status = table.column("status").to_numpy()
    d_trav = table.column("d_trav").to_numpy().astype(np.float64)
    n = len(status)
    lines = [f"runs: {n}"]
    for code, name in STATUS_NAMES.items():
        k = int(np.sum(status == code))
        if k or code:
            lines.append(f"  {name:>9}: {k:>10}  ({100 * k / max(n, 1):.2f}%)")
    reached = status == 1
    lines.append(f"success rate: {100 * np.mean(reached) if n else 0.0:.2f}%")
    if reached.any():
        d = d_trav[reached]
        lines.append(
            f"D_trav of reached runs: mean {d.mean():.4f}  std {d.std():.4f}  min {d.min():.4f}  "
            f"median {np.median(d):.4f}  max {d.max():.4f}"
        )
    else:
        lines.append("D_trav of reached runs: (none reached)")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- plot


def read_results(path):
    """Reads a results table (.csv by suffix, else parquet); returns (table, metadata dict or None)."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    path = Path(path)
    if not path.is_file():
        raise UsageError(f"{path}: no such results file")
    try:
        table = pacsv.read_csv(path) if path.suffix.lower() == ".csv" else pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as err:
        raise UsageError(f"{path}: not a readable results table: {str(err).splitlines()[0]}") from None
    meta = (table.schema.metadata or {}).get(_META_KEY)
    return table, (json.loads(meta) if meta else None)


def _column(table, name: str, path, flag: str):
    import pyarrow as pa

    if name not in table.column_names:
        raise UsageError(f"{flag} {name}: no such column in {path} (columns: {', '.join(table.column_names)})")
    col = table.column(name)
    if not (pa.types.is_integer(col.type) or pa.types.is_floating(col.type)):
        raise UsageError(f"{flag} {name}: column of {path} is not numeric ({col.type})")
    return col.to_numpy()


def _fig_path(args, default_suffix: str) -> Path:
    out = Path(args.out) if args.out else Path(args.results).with_name(Path(args.results).stem + default_suffix)
    if out.suffix.lower() not in _FIG_SUFFIXES:
        raise UsageError(f"--out {out}: the file name must end in .png, .pdf or .svg")
    check_output_path(out, "--out")
    return out


def _select_config(table, args):
    import pyarrow.compute as pc

    if args.config is None:
        return table
    names = set(table.column("config").to_pylist()) if "config" in table.column_names else set()
    key = args.config if args.config in names else Path(args.config).stem
    if key not in names:
        raise UsageError(f"--config {args.config}: not in {args.results} (configs: {', '.join(sorted(names))})")
    return table.filter(pc.equal(table.column("config"), key))


def _cmd_plot(args) -> int:
    import numpy as np

    from . import sweep_plots

    table, meta = read_results(args.results)
    for col in ("status", "steps", "d_trav"):
        _column(table, col, args.results, "RESULTS needs column")
    if args.kind == "paths":
        return _plot_paths(args, table, meta)
    if args.rows is not None:
        raise UsageError("--rows is for --kind paths")
    table = _select_config(table, args)
    status, steps, d_trav = (table.column(c).to_numpy() for c in ("status", "steps", "d_trav"))
    if args.kind == "heatmap":
        if args.x is None or args.y is None:
            raise UsageError("--kind heatmap needs --x AXIS and --y AXIS")
        out = _fig_path(args, f"-{args.metric}-{args.x}-{args.y}.png")
        x = _column(table, args.x, args.results, "--x")
        y = _column(table, args.y, args.results, "--y")
        ux, uy, grid, _ = sweep_plots.aggregate(x, y, status, d_trav, steps, args.metric)
        fig = sweep_plots.heatmap_figure(ux, uy, grid, args.x, args.y, args.metric, title=Path(args.results).name)
    else:
        out = _fig_path(args, "-starts.png")
        x = _column(table, args.x or "start_x", args.results, "--x")
        y = _column(table, args.y or "start_y", args.results, "--y")
        ux, uy, grid, count = sweep_plots.aggregate(x, y, status, d_trav, steps, "success")
        gx, gy = (a.ravel() for a in np.meshgrid(ux, uy))
        has = count.ravel() > 0
        env = _load_problem(args.config, "float32").env if args.config else None
        fig = sweep_plots.starts_figure(gx[has], gy[has], grid.ravel()[has], env, title=Path(args.results).name)
    from . import plotting

    plotting.save(fig, out)
    print(f"wrote {out}", file=sys.stderr)
    return 0


def _load_problem(config, precision: str):
    from .config import load_config

    return load_config(config, dtype_of(precision))


def _plot_paths(args, table, meta) -> int:
    import numpy as np

    from . import sweep_plots
    from .sweep import AXES, MAX_RECORD_ROWS, Case, record_rows

    if args.config is None or args.rows is None:
        raise UsageError("--kind paths needs --config CFG and --rows I,J,...")
    if meta is None:
        raise UsageError(f"--kind paths: {args.results} has no sweep metadata (a CSV table); "
                         "re-running its rows needs the Parquet table, which records method, options and precision")
    try:
        rows = [int(s) for s in args.rows.split(",")]
    except ValueError:
        raise UsageError(f"--rows {args.rows}: expected comma-separated run ids") from None
    if not 0 < len(rows) <= MAX_RECORD_ROWS:
        raise UsageError(f"--rows: between 1 and {MAX_RECORD_ROWS} runs, got {len(rows)}")
    out = _fig_path(args, "-paths.png")
    runs = _column(table, "run", args.results, "RESULTS needs column")
    precision = (meta or {}).get("precision", "float32")
    set_precision(precision)
    problem = _load_problem(args.config, precision)
    names = set(table.column("config").to_pylist()) if "config" in table.column_names else set()
    key = args.config if args.config in names else problem.name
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
    values = {a: np.asarray([float(table.column(a)[i].as_py()) for i in sel], np.float64) for a in axes}
    opts = _options_of(meta, key, problem)
    case = Case(key, problem.start, problem.params, problem.env)
    res = record_rows(case, values, opts, dtype_of(precision))
    paths = [res.trajectory[k, : int(res.steps[k]) + 1] for k in range(len(rows))]
    labels = [f"run {r}: {STATUS_NAMES[int(res.status[k])]}, {int(res.steps[k])} steps" for k, r in enumerate(rows)]
    env = problem.env._replace(
        goal=np.stack(
            [
                values.get("goal_x", np.full(len(rows), float(problem.env.goal[0]))),
                values.get("goal_y", np.full(len(rows), float(problem.env.goal[1]))),
            ],
            1,
        )
    )
    fig = sweep_plots.paths_figure(env, paths, labels, res.trajectory[:, 0], title=f"{key}: runs {args.rows}")
    from . import plotting

    plotting.save(fig, out)
    print(f"wrote {out}", file=sys.stderr)
    return 0


def _options_of(meta, key: str, problem):
    """The sweep's options for config ``key`` (from the table's metadata, else the config's)."""
    from .types import Options

    if meta:
        for cfg, opts in zip(meta.get("configs", []), meta.get("options", [])):
            if cfg.get("name") == key:
                fields = {f.name for f in dataclasses.fields(Options)}
                return Options(**{k: v for k, v in opts.items() if k in fields})
    return Options(max_steps=problem.max_steps)
