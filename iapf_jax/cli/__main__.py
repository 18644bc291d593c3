"""``python -m iapf_jax.cli``: the ``iapf`` command."""

from . import entry

entry()
