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
    "enable_compilation_cache",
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


def enable_compilation_cache(path=None, programs: bool = True, on_compile=None) -> Path:
    """Keeps every compiled program in ``path`` (default :func:`default_cache_dir`); returns the folder used.

    Call it once, before the first compilation. Every program is cached, however
    short its compile (a sweep of E6 compiles in seconds; the default threshold
    of JAX would skip smaller ones). With ``programs`` the planner's own programs
    are also kept traced and compiled, in its ``programs`` subfolder
    (:mod:`iapf_jax.programs`; ``on_compile`` as there): a fresh process then
    skips JAX's tracing too.
    """
    root = Path(path).expanduser() if path is not None else default_cache_dir()
    folder = root / f"jax-{jax.__version__}-jaxlib-{jaxlib.__version__}-iapf-{__version__}"
    folder.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    if programs:
        from .programs import enable_program_store

        enable_program_store(folder / "programs", on_compile=on_compile)
    return folder
