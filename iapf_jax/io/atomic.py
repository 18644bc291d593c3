"""Atomic output: a file appears whole under its name, or not at all."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

__all__ = [
    "atomic_path",
    "atomic_write_bytes",
    "process_alive",
    "remove_stale_temporaries",
]


@contextlib.contextmanager
def atomic_path(path):
    """Yields a temporary path beside ``path`` (same suffix); renames it onto ``path`` on success.

    On an exception the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    try:
        try:
            yield tmp
            os.replace(tmp, path)
        except OSError as err:
            if err.filename is None:  # e.g. a full disk inside a writer that does not say where
                raise OSError(err.errno, err.strerror or str(err), str(path)) from err
            raise
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_bytes(path, data: bytes) -> None:
    """Writes ``data`` to ``path`` via a temporary file and rename (never half-written)."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def remove_stale_temporaries(folder, target=None) -> int:
    """Removes the temporary files that :func:`atomic_path` left in ``folder`` when its process was killed.

    Only those of ``target`` (a path) when given, else every one in the folder;
    never one whose writing process is still alive. Returns how many were removed.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return 0
    pattern = f".{Path(target).stem}.tmp-*" if target is not None else ".*.tmp-*"
    removed = 0
    for tmp in folder.glob(pattern):
        pid = tmp.name.rpartition(".tmp-")[2].split(".")[0]
        if tmp.is_file() and not (pid.isdigit() and int(pid) != os.getpid() and process_alive(int(pid))):
            tmp.unlink(missing_ok=True)
            removed += 1
    return removed


def process_alive(pid: int) -> bool:
    """Whether a process with this pid exists (on this machine)."""
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, OverflowError):  # none, or a number no pid can be
        return False
    except PermissionError:
        return True
    return True
