"""Progress bars on stderr (tqdm): on a terminal by default, never in pipes or CI unless asked (``--progress``)."""

from __future__ import annotations

import os
import sys

from tqdm import tqdm

__all__ = ["add_progress", "bar", "wanted"]


def add_progress(p, what: str = "a progress bar") -> None:
    """``--progress`` / ``--no-progress`` on parser ``p`` (default: a bar when stderr is a terminal)."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--progress",
        action="store_true",
        default=None,
        help=f"{what} on stderr, also in pipes and CI (default: only on a terminal)",
    )
    g.add_argument("--no-progress", dest="progress", action="store_false", default=None, help="no progress bar")


def wanted(args) -> bool:
    """Whether to show the bar: ``--progress`` / ``--no-progress``, else when stderr is a terminal outside CI."""
    choice = getattr(args, "progress", None)
    if choice is not None:
        return bool(choice)
    return sys.stderr.isatty() and not os.environ.get("CI")


def bar(total: int, enabled: bool, unit: str, initial: int = 0, desc: str | None = None) -> tqdm:
    """A tqdm bar on stderr with a rate and time left (disabled: every call a no-op)."""
    tty = sys.stderr.isatty()
    return tqdm(
        total=total,
        initial=initial,
        unit=unit,
        desc=desc,
        file=sys.stderr,
        disable=not enabled,
        dynamic_ncols=tty,
        mininterval=0.2 if tty else 5.0,  # a pipe or a CI log gets a line every few seconds
        smoothing=0.1,
        unit_scale=total >= 10_000,
    )
