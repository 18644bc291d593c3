"""The default portfolio of I-APF+ gain sets for arbitrary maps, and the options its runs use.

Both were chosen by measurement on a training suite (seed 7, 200 worlds; never
the evaluation suite, seed 2026) by ``benchmarks/portfolio_train.py``: a greedy
pass that weighs path length against work and stops when no candidate gain set
pays for itself. The rationale and the figures are in docs/any-map.md
("The gain portfolio").
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..types import Options, Params

__all__ = ["DEFAULT_PORTFOLIO", "PORTFOLIO_OPTIONS", "default_gains", "default_mirror"]

# Rows of (xi, eta, r, m, n_aux, n_adapt, c, tol, mirror); mirror 1: the set runs in the world mirrored
# about the start's y (see plan_portfolio). Three sets with c = 0.1-0.2 (docs/any-map.md, "The gain portfolio").
DEFAULT_PORTFOLIO = np.array(
    [
        [0.4, 2.0, 0.6, 1.0, 3.0, 1.0, 0.1, 0.01, 1.0],
        [0.21, 0.1, 1.5, 1.0, 10.0, 1.0, 0.2, 0.01, 0.0],
        [0.21, 0.1, 1.5, 6.0, 1.0, 1.0, 0.2, 0.01, 1.0],
    ]
)

# The runs' options: I-APF+ with the trapped test every 25 moves (the paper's planner keeps 100): at
# c = 0.2 a window of 100 moves is 20 units of travel (measured: docs/any-map.md, "The gain portfolio").
PORTFOLIO_OPTIONS = Options(method="iapf_plus", trap_window=25)


def default_gains(dtype=None) -> Params:
    """The gains of :data:`DEFAULT_PORTFOLIO` as a :class:`~iapf_jax.types.Params` of (K,) arrays."""
    dtype = dtype or jnp.zeros(()).dtype
    return Params(*(jnp.asarray(col, dtype) for col in DEFAULT_PORTFOLIO[:, : len(Params._fields)].T))


def default_mirror() -> np.ndarray:
    """(K,) bool: which sets of :data:`DEFAULT_PORTFOLIO` run in the mirrored world."""
    return DEFAULT_PORTFOLIO[:, len(Params._fields)] != 0
