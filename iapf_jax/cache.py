"""The persistent compilation cache: compiled planners kept on disk, so a repeated command skips XLA.

JAX keys every entry by the program (shapes, dtypes, the static options baked
into it), the XLA flags and the backend; entries also go to a folder per JAX,
jaxlib and iapf-jax version, so an upgrade never reads a stale one.
"""

from __future__ import annotations

import atexit
import hashlib
import json
import os
import time
from pathlib import Path

import jax
import jaxlib

from ._version import __version__

__all__ = [
    "ENV_DIR",
    "ENV_OFF",
    "cache_disabled",
    "check_entries",
    "default_cache_dir",
    "enable_jax_cache",
    "remove_empty_entries",
]

ENV_DIR = "IAPF_CACHE_DIR"  # where the cache lives (overrides the default)
ENV_OFF = "IAPF_NO_CACHE"  # set (to anything but "" or "0") to switch the cache off
_RECORD_AT_EXIT: set[str] = set()  # cache folders whose new entries are recorded when the process ends


def default_cache_dir() -> Path:
    """``$IAPF_CACHE_DIR``, else ``$XDG_CACHE_HOME/iapf-jax``, else ``~/.cache/iapf-jax``."""
    if os.environ.get(ENV_DIR):
        return Path(os.environ[ENV_DIR]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "iapf-jax"


def cache_disabled() -> bool:
    """Whether ``$IAPF_NO_CACHE`` switches the cache off."""
    return os.environ.get(ENV_OFF, "") not in ("", "0")


DIGESTS = "iapf-digests.json"  # beside JAX's entries: {entry: [size, mtime_ns, sha256]}


def _sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


SETTLE_S = 2.0  # an entry changed more recently may be being written (JAX writes in place, unlocked)


def check_entries(folder, record_only: bool = False, settle_s: float = SETTLE_S) -> int:
    """Checks JAX's cache entries in ``folder`` against the digests recorded when they were first seen, and
    removes the damaged ones; returns how many were removed.

    JAX reads its entries unchecked: a 0-byte entry (a full disk) makes every later process warn and compile
    again, and a changed byte inside a valid compressed stream can abort the process (``LLVM ERROR``). So
    each entry's SHA-256 is recorded in ``iapf-digests.json`` the first time it is seen (by the process that
    wrote it, at exit, or by the next one), with its size and modification time; an entry whose size or time
    changed since is hashed again and removed if its digest no longer matches (JAX then compiles it again
    and the next check records the new one). 0-byte entries are removed. An entry changed in the last
    ``settle_s`` seconds is left alone (another process may be writing it). ``record_only`` records new
    entries and removes or re-records nothing (what a process does at exit for the entries it wrote, with
    no settling time).

    What this does not find: damage from before an entry was first seen (a write cut short is recorded as
    it is), and a change that keeps the size and the modification time (bit rot); delete the folder then.
    """
    folder = Path(folder)
    path = folder / DIGESTS
    try:
        known = json.loads(path.read_text())
        if not isinstance(known, dict):
            known = {}
    except (OSError, ValueError):
        known = {}
    try:
        entries = [e for e in os.scandir(folder) if e.name.endswith("-cache") and e.is_file()]
    except OSError:
        return 0
    now = time.time()
    removed, seen, changed = 0, {}, False
    for e in entries:
        try:
            st = e.stat()
            old = known.get(e.name)
            old = old if isinstance(old, list) and len(old) == 3 else None
            if now - st.st_mtime < settle_s:  # maybe being written: keep what is known, judge it next time
                if old is not None:
                    seen[e.name] = old
                continue
            if st.st_size == 0:
                if not record_only:
                    os.unlink(e.path)
                    removed += 1
                continue
            if old is not None and old[:2] == [st.st_size, st.st_mtime_ns]:
                seen[e.name] = old
                continue
            if old is not None and record_only:  # changed since recorded: the next check judges it
                seen[e.name] = old
                continue
            digest = _sha256(e.path)
            if old is not None and old[2] != digest:
                os.unlink(e.path)  # changed since it was written: JAX would run it as it is
                removed += 1
                changed = True
                continue
            seen[e.name] = [st.st_size, st.st_mtime_ns, digest]
            changed = True
        except OSError:
            pass
    if changed or len(seen) != len(known):
        try:
            atomic_write_text(path, json.dumps(seen))
        except OSError:  # a read-only or full cache: nothing recorded, nothing lost
            pass
    return removed


def remove_empty_entries(folder) -> int:
    """Removes the 0-byte entries of JAX's cache in ``folder`` (what a full disk leaves); returns how many."""
    removed = 0
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return 0
    for e in entries:
        try:
            if e.name.endswith("-cache") and e.is_file() and e.stat().st_size == 0:
                os.unlink(e.path)
                removed += 1
        except OSError:
            pass
    return removed


def atomic_write_text(path: Path, text: str) -> None:
    """Writes ``text`` to ``path`` through a temporary file and a rename (never a half-written file)."""
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def enable_jax_cache(path=None) -> Path:
    """Switches JAX's persistent compilation cache on in ``path`` (default :func:`default_cache_dir`), in its
    folder for this JAX, jaxlib and iapf-jax version; returns that folder.

    Every program is cached, however short its compile (a sweep of E6 compiles in seconds; the default
    threshold of JAX would skip smaller ones). :func:`iapf_jax.programs.enable_compilation_cache` (what the
    ``iapf`` command and ``ia.enable_compilation_cache`` call) adds the program store.
    """
    root = Path(path).expanduser() if path is not None else default_cache_dir()
    folder = root / f"jax-{jax.__version__}-jaxlib-{jaxlib.__version__}-iapf-{__version__}"
    folder.mkdir(parents=True, exist_ok=True)
    check_entries(folder)
    if str(folder) not in _RECORD_AT_EXIT:  # the entries this process writes get their digests at its exit
        _RECORD_AT_EXIT.add(str(folder))
        # its own writes are done (JAX writes as it compiles): no settling time; an entry of another
        # process caught mid-write is recorded short, found changed by the next check and compiled again
        atexit.register(check_entries, folder, True, 0.0)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder
