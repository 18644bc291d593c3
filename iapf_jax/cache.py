"""The persistent compilation cache: compiled planners kept on disk, so a repeated command skips XLA.

JAX keys every entry by the program (shapes, dtypes, the static options baked
into it), the XLA flags and the backend; entries also go to a folder per JAX,
jaxlib and iapf-jax version, so an upgrade never reads a stale one.
"""

from __future__ import annotations

import os
from pathlib import Path

import jax
import jaxlib

from ._version import __version__

__all__ = [
    "ENV_DIR",
    "ENV_OFF",
    "cache_disabled",
    "default_cache_dir",
    "enable_jax_cache",
    "remove_empty_entries",
]

ENV_DIR = "IAPF_CACHE_DIR"  # where the cache lives (overrides the default)
ENV_OFF = "IAPF_NO_CACHE"  # set (to anything but "" or "0") to switch the cache off


def default_cache_dir() -> Path:
    """``$IAPF_CACHE_DIR``, else ``$XDG_CACHE_HOME/iapf-jax``, else ``~/.cache/iapf-jax``."""
    if os.environ.get(ENV_DIR):
        return Path(os.environ[ENV_DIR]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "iapf-jax"


def cache_disabled() -> bool:
    """Whether ``$IAPF_NO_CACHE`` switches the cache off."""
    return os.environ.get(ENV_OFF, "") not in ("", "0")


def remove_empty_entries(folder) -> int:
    """Removes the 0-byte entries of JAX's cache in ``folder`` (what a full disk leaves); returns how many.

    JAX reads such an entry, warns, compiles, and leaves it, so every later process would warn and compile
    again. Only sizes are read (a stat per entry). A non-empty damaged entry is not found here (that needs
    decompressing every entry): JAX warns and compiles it each time; delete the folder to mend it.
    """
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
    remove_empty_entries(folder)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder
