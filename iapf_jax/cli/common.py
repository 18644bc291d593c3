"""What the verbs of ``iapf`` share: the parser class, parent parsers, errors, precision and output checks."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..io.config import ConfigError
from ..io.store import StoreError
from ..io.tables import TableError
from ..plotting import FIGURE_SUFFIXES
from ..potentials import METHODS
from ..sweep import SweepError
from ..types import Status
from ..util import finite_or_none as finite_or_none  # re-exported: the verbs import it from here


class UsageError(Exception):
    """Bad command-line input; printed as one line, exit status 2."""


# Errors that are the user's input, not a bug: one line on stderr, exit status 2.
USER_ERRORS = (UsageError, ConfigError, SweepError, TableError, StoreError)


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (a :class:`UsageError`) instead of usage + error."""

    def error(self, message):
        raise UsageError(f"{self.prog}: {message}")


def parent(*adders) -> argparse.ArgumentParser:
    """A parent parser (``parents=[...]``) holding the arguments that ``adders`` add."""
    p = argparse.ArgumentParser(add_help=False)
    for add in adders:
        add(p)
    return p


def add_precision(p, default: str | None = "float64") -> None:
    """``--precision``; ``default=None``: the planner's own (:func:`planner_precision`)."""
    what = "default: %(default)s" if default else "default: float32 for --planner best, float64 for the paper's"
    p.add_argument("--precision", choices=["float64", "float32"], default=default, help=what)


def planner_precision(planner: str, precision: str | None) -> str:
    """``precision``, or the planner's default when None: float32 for ``best`` (the same success, paths
    and clearance on the evaluation suite at 1.25-1.4x the plans/s; docs/any-map.md), float64 for the
    paper's planner (Table III is float64)."""
    if precision is not None:
        return precision
    return "float32" if planner == "best" else "float64"


def add_method(p) -> None:
    p.add_argument("--method", choices=list(METHODS), default="iapf")
    p.add_argument("--no-aux", action="store_true", help="switch off the auxiliary force v (eq 18)")


def add_cache(p) -> None:
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="do not use the persistent compilation cache ($IAPF_CACHE_DIR, else ~/.cache/iapf-jax; "
        "IAPF_NO_CACHE=1 also switches it off)",
    )


def add_json(p, what: str = "one JSON object per line") -> None:
    p.add_argument("--json", action="store_true", help=what)


def set_precision(precision: str) -> None:
    """Turns x64 on for float64; call before any array is built.

    It never turns x64 off: float32 runs pass float32 arrays explicitly (the
    planner computes in the dtype of its inputs), so an in-process float32
    command cannot change the precision of later float64 work.
    """
    if precision == "float64":
        jax.config.update("jax_enable_x64", True)


def dtype_of(precision: str):
    """The JAX dtype of a ``--precision`` value."""
    return jnp.float64 if precision == "float64" else jnp.float32


def check_output_path(path, flag: str, folder: bool = False) -> None:
    """Fails early (UsageError) when ``path`` cannot become the output file (or folder)."""
    path = Path(path)
    if folder:
        if path.exists() and not path.is_dir():
            raise UsageError(f"{flag} {path}: exists and is not a folder")
        if path.is_dir():  # its files go in it
            if not os.access(path, os.W_OK | os.X_OK):
                raise UsageError(f"{flag} {path}: is not a writable folder")
            return
    elif path.is_dir():
        raise UsageError(f"{flag} {path}: is a folder, expected a file name")
    parent_dir = path.parent
    while not parent_dir.exists() and parent_dir != parent_dir.parent:
        parent_dir = parent_dir.parent
    if not parent_dir.is_dir() or not os.access(parent_dir, os.W_OK):
        what = "a folder" if folder else "a file"
        raise UsageError(f"{flag} {path}: cannot create {what} there ({parent_dir} is not a writable folder)")


def check_figure_path(path, flag: str) -> Path:
    """A figure path (.png, .pdf or .svg) that can be written; UsageError otherwise."""
    path = Path(path)
    if path.suffix.lower() not in FIGURE_SUFFIXES:
        *head, last = FIGURE_SUFFIXES
        raise UsageError(f"{flag} {path}: the file name must end in {', '.join(head)} or {last}")
    check_output_path(path, flag)
    return path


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

    def line(vals):
        return "  ".join(v.rjust(w) for v, w in zip(vals, widths))

    return "\n".join([line(cols), line(["-" * w for w in widths])] + [line(r) for r in cells])


def _json_safe(obj):
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return finite_or_none(obj)
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    return obj


def dumps(obj, **kwargs) -> str:
    """Strict JSON of ``obj``: every non-finite float becomes null (``json.dumps`` would write NaN/Infinity)."""
    return json.dumps(_json_safe(obj), allow_nan=False, **kwargs)


def result_record(res, index=None) -> dict:
    """JSON-ready dict of one :class:`Result` (or of row ``index`` of a batched one)."""

    def pick(x):
        return np.asarray(x) if index is None else np.asarray(x)[index]

    final = pick(res.final)
    return {
        "status": Status(int(pick(res.status))).label,
        "steps": int(pick(res.steps)),
        "e_rg": finite_or_none(pick(res.e_rg)),
        "d_trav": finite_or_none(pick(res.d_trav)),
        "min_clearance": finite_or_none(pick(res.min_clearance)),  # None without obstacles
        "final": [finite_or_none(final[0]), finite_or_none(final[1])],
    }
