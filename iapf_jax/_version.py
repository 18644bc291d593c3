"""The version of iapf-jax (read by pyproject.toml and the compilation cache)."""

__version__ = "0.2.0"
