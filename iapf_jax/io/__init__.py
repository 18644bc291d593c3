"""Input and output: configs, atomic files, result tables, the resumable sweep store and its manifest.

Imports the numerical core, never the command line.
"""

import importlib

# The submodules, loaded on first use (``iapf_jax.io.config.load_config``).
SUBMODULES = ("atomic", "config", "manifest", "motion_suite", "store", "suite", "tables")


def __getattr__(name: str):
    if name not in SUBMODULES:
        raise AttributeError(f"module 'iapf_jax.io' has no attribute {name!r}")
    return importlib.import_module(f".{name}", __name__)


def __dir__():
    return sorted(set(globals()) | set(SUBMODULES))
