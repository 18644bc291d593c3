"""Many runs at once: ``jax.vmap`` of the single-run planner over a flat batch.

This is the one place where a batch axis appears; everything below it is
written for one run.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .planner import plan
from .types import Array, Env, Options, Params, Result


def _axes(params: Params, env: Env):
    p_axes = Params(*(0 if jnp.ndim(x) == 1 else None for x in params))
    e_axes = Env(goal=0 if jnp.ndim(env.goal) == 2 else None, obstacles=None, obstacle_radius=None, robot_radius=None)
    return p_axes, e_axes


def plan_batch(starts: Array, params: Params, env: Env, options: Options = Options()) -> Result:
    """Plans B runs at once.

    Args:
      starts: (B, 2) start points.
      params: :class:`Params` whose leaves are scalars (shared) or (B,) arrays.
      env: :class:`Env`; ``goal`` is (2,) (shared) or (B, 2); obstacles shared.
      options: static :class:`Options` (shared by the batch).

    Returns:
      a :class:`Result` whose leaves have a leading batch axis B.
    """
    p_axes, e_axes = _axes(params, env)
    return jax.vmap(plan, in_axes=(0, p_axes, e_axes, None))(starts, params, env, options)
