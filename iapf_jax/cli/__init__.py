"""The ``iapf`` command line: ``run | reproduce | sweep | plot | tune``, one module per verb.

Each verb module has ``add_parser(sub)`` and ``main(args) -> exit status``;
:mod:`.app` puts them together. Bad input exits with status 2 and one line on
stderr, never a traceback. Nothing in the package imports this one.

This module stays light (no JAX) so that :func:`entry`, the console script,
owns Ctrl-C from the first moment.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys


def _interrupted_while_loading(signum, frame) -> None:
    os.write(2, b"iapf: interrupted\n")
    os._exit(130)


def entry() -> None:
    """The ``iapf`` console script: :func:`main`, with Ctrl-C ending it at once with one line and 130.

    SIGINT always interrupts, also when inherited as ignored (a background job
    of a script). While JAX loads (about a second), it leaves at once; after
    that it raises KeyboardInterrupt, which :func:`main` turns into one line and
    130, and the process then leaves without the interpreter's teardown, which
    can race XLA's compile threads (seen: a segfault after "interrupted"). What
    a sweep saved is on disk already: each part is written whole.
    """
    signal.signal(signal.SIGINT, _interrupted_while_loading)
    from .app import main  # after the handler: this import loads JAX

    signal.signal(signal.SIGINT, signal.default_int_handler)
    code = main()
    if code == 130:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)
    sys.exit(code)


def __getattr__(name: str):
    if name in ("main", "build_parser", "VERBS"):
        return getattr(importlib.import_module(".app", __name__), name)
    raise AttributeError(f"module 'iapf_jax.cli' has no attribute {name!r}")
