"""Small host-side numerics shared by the package (jax-md's ``util.py`` habit)."""

from __future__ import annotations

import numpy as np

__all__ = ["finite_or_none", "pow2"]


def pow2(x) -> np.ndarray:
    """``x`` (ints >= 1) rounded up to powers of two (NumPy, int64); 0 and below give 1."""
    return 1 << np.ceil(np.log2(np.maximum(np.asarray(x), 1))).astype(np.int64)


def finite_or_none(x) -> float | None:
    """``float(x)``, or None where it is not finite (JSON has no inf or NaN)."""
    x = float(x)
    return x if np.isfinite(x) else None
