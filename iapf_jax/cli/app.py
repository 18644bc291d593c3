"""The ``iapf`` parser and :func:`main`: every verb of :data:`VERBS`, errors as one line and an exit status."""

from __future__ import annotations

import argparse
import os
import sys

from ..cache import cache_disabled, enable_compilation_cache
from ..process import configure
from . import plot, reproduce, run, suite, sweep, tune
from .common import USER_ERRORS, Parser

VERBS = (run, reproduce, sweep, plot, tune, suite)


def build_parser() -> argparse.ArgumentParser:
    """The ``iapf`` parser with every verb of :data:`VERBS`."""
    parser = Parser(prog="iapf", description="The Improved APF path planner (JAX).")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for verb in VERBS:
        verb.add_parser(sub)
    return parser


def use_cache() -> None:
    """Switches the persistent compilation cache on; a folder that cannot be made is a warning, not an error."""
    try:
        enable_compilation_cache()
    except OSError as err:
        print(f"iapf: warning: no compilation cache ({err.filename or ''}: {err.strerror or err})", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``iapf`` console script; returns the exit status."""
    try:
        args = build_parser().parse_args(argv)
        best = getattr(args, "planner", None) == "best"
        configure("best" if best else "paper", getattr(args, "precision", None))
        if not args.no_cache and not cache_disabled():
            use_cache()
        return args.func(args)
    except USER_ERRORS as err:
        print(f"iapf: error: {err}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # a closed stdout (`iapf ... | head`): what was asked for is done
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so that Python's final flush does not complain
        return 0
    except OSError as err:  # an output path that cannot be written, found only when writing
        where = f"{err.filename}: " if err.filename else ""
        print(f"iapf: error: {where}{err.strerror or err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("iapf: interrupted", file=sys.stderr)
        return 130
