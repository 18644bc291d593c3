"""The ``iapf`` command line: ``run | reproduce | sweep | plot | tune | suite``, one module per verb.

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
import threading


def _leave_on_sigint() -> None:
    """Blocks SIGINT in this thread (and so in every thread started after, XLA's included) and leaves on it.

    A daemon thread waits for the signal with ``sigwait``; it runs even while
    the main thread is inside a long XLA compile (which holds no GIL), writes
    one line and ends the process with 130 at once. No KeyboardInterrupt is
    raised into JAX or a ``__del__`` (where it would print "Exception
    ignored ..." or race the interpreter's teardown).
    """
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})

    def wait() -> None:
        signal.sigwait({signal.SIGINT})
        os.write(2, b"iapf: interrupted\n")
        os._exit(130)

    threading.Thread(target=wait, name="iapf-sigint", daemon=True).start()


def entry() -> None:
    """The ``iapf`` console script: :func:`main`, with Ctrl-C ending it at once with one line and 130.

    SIGINT always interrupts, also when inherited as ignored (a background job
    of a script), from the first moment (before JAX loads) to the last. What a
    sweep saved is on disk already: each part is written whole, and a part
    being written stays a temporary file that the next run removes.
    """
    if hasattr(signal, "pthread_sigmask"):  # POSIX
        signal.signal(signal.SIGINT, signal.SIG_DFL)  # an inherited SIG_IGN would discard it before sigwait sees it
        _leave_on_sigint()
    else:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    from .app import main  # after the handler: this import loads JAX

    code = main()
    if code == 130:  # a KeyboardInterrupt raised by code, not a signal
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)
    sys.exit(code)


def __getattr__(name: str):
    if name in ("main", "build_parser", "VERBS"):
        return getattr(importlib.import_module(".app", __name__), name)
    raise AttributeError(f"module 'iapf_jax.cli' has no attribute {name!r}")
