"""``python -m iapf_jax.cli``: the ``iapf`` command."""

from . import entry

if __name__ == "__main__":  # not when a spawned process (a Dask worker) imports this module as its main
    entry()
