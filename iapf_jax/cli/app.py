"""The ``iapf`` parser and :func:`main`: every verb of :data:`VERBS`, errors as one line and an exit status."""

from __future__ import annotations

import argparse
import os
import sys

from ..cache import cache_disabled
from ..process import configure
from ..programs import enable_compilation_cache, enable_program_store, program_store, use_program_store
from . import plot, reproduce, run, serve, suite, sweep, tune
from .common import USER_ERRORS, Parser, planner_precision

VERBS = (run, reproduce, sweep, plot, tune, suite, serve)


def build_parser() -> argparse.ArgumentParser:
    """The ``iapf`` parser with every verb of :data:`VERBS`."""
    parser = Parser(prog="iapf", description="The Improved APF path planner (JAX).")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for verb in VERBS:
        verb.add_parser(sub)
    return parser


def use_cache() -> bool:
    """Switches the persistent compilation cache (and the program store) on; a folder that cannot be made
    is a warning, not an error. Returns whether it is on."""
    try:
        enable_compilation_cache(on_compile=_tell_compile)
        return True
    except OSError as err:
        print(f"iapf: warning: no compilation cache ({err.filename or ''}: {err.strerror or err})", file=sys.stderr)
        return False


def _tell_compile(note: str, estimate_s: float | None, kept: bool = True) -> None:
    """One line on stderr before the first compile of a command (what would otherwise look like a hang)."""
    about = f", about {estimate_s:.0f} s" if estimate_s else ""
    when = "once per machine and version" if kept else "every run with --no-cache"
    print(f"iapf: compiling {note} ({when}{about}) ...", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``iapf`` console script; returns the exit status."""
    previous = program_store()
    try:
        return _main(argv)
    finally:
        use_program_store(previous)  # a caller in the same process (a test, a script) gets its own back


def _main(argv):
    try:
        args = build_parser().parse_args(argv)
        best = getattr(args, "planner", None) == "best"
        precision = getattr(args, "precision", None)
        if precision is None and hasattr(args, "planner"):
            precision = planner_precision(args.planner, None)
        configure("best" if best else "paper", precision, verbose=False, strict=False)
        if args.no_cache or cache_disabled() or not use_cache():  # nothing kept: only the message
            enable_program_store(None, on_compile=lambda note, est: _tell_compile(note, est, kept=False))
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
