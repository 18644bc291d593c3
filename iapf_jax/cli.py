"""The ``iapf`` command line: ``run``, ``reproduce`` (and the commands registered below).

Bad input exits with status 2 and one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from ._io import atomic_path
from .config import ConfigError


class UsageError(Exception):
    """Bad command-line input; printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line instead of usage + error
        raise UsageError(f"{self.prog}: {message}")


STATUS_NAMES = {0: "running", 1: "reached", 2: "trapped", 3: "collided", 4: "max_steps"}


def set_precision(precision: str) -> None:
    """Turns x64 on for float64; call before any array is built.

    It never turns x64 off: float32 runs pass float32 arrays explicitly (the
    planner computes in the dtype of its inputs), so an in-process float32
    command cannot change the precision of later float64 work.
    """
    import jax

    if precision == "float64":
        jax.config.update("jax_enable_x64", True)


def dtype_of(precision: str):
    import jax.numpy as jnp

    return jnp.float64 if precision == "float64" else jnp.float32


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Writes ``data`` to ``path`` via a temporary file and rename (never half-written)."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def result_record(res, index=None) -> dict:
    """JSON-ready dict of one :class:`Result` (or of row ``index`` of a batched one)."""
    import numpy as np

    pick = (lambda x: np.asarray(x)) if index is None else (lambda x: np.asarray(x)[index])
    status = int(pick(res.status))
    final = pick(res.final)
    num = lambda x: float(x) if np.isfinite(x) else None  # noqa: E731  (JSON has no inf: null)
    return {
        "status": STATUS_NAMES[status],
        "steps": int(pick(res.steps)),
        "e_rg": num(pick(res.e_rg)),
        "d_trav": num(pick(res.d_trav)),
        "min_clearance": num(pick(res.min_clearance)),  # None without obstacles
        "final": [float(final[0]), float(final[1])],
    }


def _plan_problem(problem, options):
    import jax

    from .planner import plan

    return jax.jit(plan, static_argnames="options")(problem.start, problem.params, problem.env, options)


def _cmd_run(args) -> int:
    set_precision(args.precision)
    from .config import load_config
    from .types import Options

    problems = [load_config(p, dtype_of(args.precision)) for p in args.configs]
    if args.plot:
        _check_plot_path(args.plot)
    rows, trajs = [], []
    for path, prob in zip(args.configs, problems):
        opts = Options(method=args.method, aux=not args.no_aux, max_steps=prob.max_steps, record=bool(args.plot))
        res = _plan_problem(prob, opts)
        row = {"config": str(path), "name": prob.name, "method": args.method, "aux": opts.aux and args.method == "iapf",
               "precision": args.precision, **result_record(res)}
        rows.append(row)
        if args.plot:
            trajs.append(res.trajectory[: int(res.steps) + 1])
        if args.json:
            print(json.dumps(row), flush=True)
    if not args.json:
        print(format_table(rows, ["name", "method", "status", "steps", "e_rg", "d_trav", "min_clearance", "final"]))
    if args.plot:
        from . import plotting

        label = args.method.upper() + ("" if args.method == "tapf" or not args.no_aux else " (no v)")
        fig = plotting.paths_figure(problems, [{label: t} for t in trajs])
        plotting.save(fig, args.plot)
        print(f"wrote {args.plot}", file=sys.stderr)
    return 0


def _check_plot_path(path) -> None:
    suffix = Path(path).suffix.lower()
    if suffix not in (".png", ".pdf", ".svg"):
        raise UsageError(f"--plot {path}: the file name must end in .png, .pdf or .svg")
    check_output_path(path, "--plot")


def check_output_path(path, flag: str, folder: bool = False) -> None:
    """Fails early (UsageError) when ``path`` cannot become the output file (or folder)."""
    path = Path(path)
    if folder:
        if path.exists() and not path.is_dir():
            raise UsageError(f"{flag} {path}: exists and is not a folder")
        return
    if path.is_dir():
        raise UsageError(f"{flag} {path}: is a folder, expected a file name")
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK):
        raise UsageError(f"{flag} {path}: cannot create a file there ({parent} is not a writable folder)")


def format_table(rows: list[dict], cols: list[str]) -> str:
    """A plain-text table of ``rows`` (dicts) with columns ``cols``."""

    def fmt(v):
        if v is None:
            return "-"
        if isinstance(v, float):
            return f"{v:.4f}"
        if isinstance(v, list):
            return "(" + ", ".join(f"{x:.4f}" for x in v) + ")"
        return str(v)

    cells = [[fmt(r.get(c, "")) for c in cols] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) if cells else len(c) for i, c in enumerate(cols)]
    line = lambda vals: "  ".join(v.rjust(w) for v, w in zip(vals, widths))  # noqa: E731
    return "\n".join([line(cols), line(["-" * w for w in widths])] + [line(r) for r in cells])


def _cmd_reproduce(args) -> int:
    set_precision(args.precision)
    from . import reproduce

    check_output_path(args.out, "--out", folder=True)

    return reproduce.main(out=Path(args.out), as_json=args.json, configs=args.configs, precision=args.precision)


def build_parser() -> argparse.ArgumentParser:
    from . import sweep_cli, tune_cli  # here, not at the top: they import this module

    parser = _Parser(prog="iapf", description="The Improved APF path planner (JAX).")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("run", help="plan the path of each config")
    p.add_argument("configs", nargs="+", metavar="CONFIG", help="TOML config file(s)")
    p.add_argument("--method", choices=["iapf", "tapf"], default="iapf")
    p.add_argument("--no-aux", action="store_true", help="switch off the auxiliary force v (eq 18)")
    p.add_argument("--precision", choices=["float64", "float32"], default="float64")
    p.add_argument("--json", action="store_true", help="one JSON object per line per config")
    p.add_argument("--plot", metavar="PATH", help="draw the path(s) to PATH (.png, .pdf or .svg)")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("reproduce", help="reproduce the paper's Table III and figures")
    p.add_argument("--out", default="out/reproduce", metavar="DIR", help="where the figures go (default: %(default)s)")
    p.add_argument("--json", action="store_true", help="print the table as JSON lines")
    p.add_argument("--precision", choices=["float64", "float32"], default="float64")
    p.add_argument("--configs", default=None, metavar="DIR",
                   help="folder with e1.toml ... e6.toml (default: the repo's configs/paper)")
    p.set_defaults(func=_cmd_reproduce)

    # Further commands register themselves here (each module has add_parser(sub)).
    sweep_cli.add_parser(sub)
    tune_cli.add_parser(sub)
    return parser


def _add_xla_flag(name: str, value: str) -> None:
    flags = os.environ.get("XLA_FLAGS", "")
    if name not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {name}={value}".strip()


def _set_xla_flags(precision: str | None) -> None:
    """XLA flags, set before JAX starts its backend (no JAX computation has run yet).

    One host device per core, so ``plan_batch`` can split a batch over them. In
    float64, code generation without FMA (``--xla_cpu_max_isa=AVX``): XLA:CPU
    contracts a*b + c into an FMA in some vector widths and not in others, so a
    run's last bit could depend on the batch it ran in; without FMA a run in
    ``iapf sweep --precision float64`` equals the same run in ``iapf run``
    bit for bit (measured: 1 of 512 runs differed with FMA, 0 without; about 6%
    slower). float32 work keeps FMA.
    """
    _add_xla_flag("--xla_force_host_platform_device_count", str(os.cpu_count() or 1))
    if precision == "float64":
        _add_xla_flag("--xla_cpu_max_isa", "AVX")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``iapf`` console script; returns the exit status."""
    try:
        args = build_parser().parse_args(argv)
        _set_xla_flags(getattr(args, "precision", None))
        return args.func(args)
    except (UsageError, ConfigError) as err:
        print(f"iapf: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # an output path that cannot be written, found only when writing
        where = f"{err.filename}: " if err.filename else ""
        print(f"iapf: error: {where}{err.strerror or err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("iapf: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
