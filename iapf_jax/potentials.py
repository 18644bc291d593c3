"""Potentials of one position ``q`` (shape (2,)); forces are ``-jax.grad`` of them.

Every function here is pure and scalar-valued, so ``jax.grad`` gives the force,
``jax.vmap`` maps it over positions and ``jax.hessian`` works too. Distances that
can reach zero are guarded by masking the *input* (the jax-md ``safe_mask``
habit), so neither values nor gradients become NaN on an obstacle, at the goal
or for huge sigmoid exponents.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .types import Array, Env, Params

# Smallest surface distance used in 1/S terms: a robot closer than this is on the
# obstacle (and the planner reports a collision), so the clamp never changes a
# collision-free path.
_MIN_DIST = 1e-6


def safe_sqrt(sq: Array) -> Array:
    """sqrt of a squared norm ``sq`` >= 0, with a gradient of 0 (not NaN) at 0 (masked input)."""
    ok = sq > 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, sq, 1.0)), 0.0)


def safe_norm(x: Array, axis: int = -1) -> Array:
    """Euclidean norm whose gradient is 0 (not NaN) at x == 0."""
    return safe_sqrt(jnp.sum(x * x, axis=axis))


def surface_distances(q: Array, env: Env) -> Array:
    """(N,) distances from ``q`` (2,) to each obstacle surface (may be < 0 inside)."""
    return safe_norm(q - env.obstacles) - env.obstacle_radius


def attractive_potential(q: Array, params: Params, env: Env) -> Array:
    """Quadratic attraction, eq 1 (its force is eq 16's -xi (q - q_g))."""
    d = q - env.goal
    return 0.5 * params.xi * jnp.sum(d * d)


def adaptive_gains(params: Params, env: Env) -> tuple[Array, Array]:
    """Per-obstacle radius r_i and gain eta_i, eqs 20-21, fixed for a run.

    Eq 20 applies to every obstacle (ERRATA 6) with its own ``n_adapt`` (ERRATA 5);
    S_og is measured from the goal to the obstacle surface.

    Returns:
      r_i: (N,) adaptive radii; eta_i: (N,) adaptive gains.
    """
    s_og = safe_norm(env.obstacles - env.goal) - env.obstacle_radius
    r_i = params.r * jax.nn.sigmoid(-params.n_adapt * (params.r - s_og))
    eta_i = jnp.where(params.r <= s_og, params.eta, params.eta * r_i / params.r)
    return r_i, eta_i


def iapf_repulsive_terms(s: Array, r_i: Array, eta_i: Array, m: Array) -> Array:
    """Per-obstacle I-APF repulsion, eqs 13-14 with r_i, eta_i (eqs 20-21).

    U_i = 0.5 eta_i / (S_i (1 + exp(m (S_i - r_i)))), for surface distances ``s``.
    """
    s_safe = jnp.maximum(s, _MIN_DIST)
    return 0.5 * eta_i * jax.nn.sigmoid(-m * (s_safe - r_i)) / s_safe


def iapf_repulsive_potential(q: Array, params: Params, env: Env) -> Array:
    """Sum of the I-APF repulsive potentials at ``q`` (2,); a scalar."""
    r_i, eta_i = adaptive_gains(params, env)
    return jnp.sum(iapf_repulsive_terms(surface_distances(q, env), r_i, eta_i, params.m))


def iapf_potential(q: Array, params: Params, env: Env) -> Array:
    """Total I-APF potential: eq 1 plus eqs 13-14 (with eqs 20-21)."""
    return attractive_potential(q, params, env) + iapf_repulsive_potential(q, params, env)


def tapf_repulsive_terms(s: Array, r: Array, eta: Array) -> Array:
    """Per-obstacle T-APF repulsion, eq 3: 0.5 eta (1/S - 1/r)^2 inside r, else 0."""
    inside = s <= r
    s_safe = jnp.where(inside, jnp.maximum(s, _MIN_DIST), r)
    return 0.5 * eta * (1.0 / s_safe - 1.0 / r) ** 2


def tapf_repulsive_potential(q: Array, params: Params, env: Env) -> Array:
    """Sum of the T-APF repulsive potentials at ``q`` (2,); a scalar."""
    return jnp.sum(tapf_repulsive_terms(surface_distances(q, env), params.r, params.eta))


def tapf_potential(q: Array, params: Params, env: Env) -> Array:
    """Total T-APF potential, eq 5."""
    return attractive_potential(q, params, env) + tapf_repulsive_potential(q, params, env)


def iapf_repulsive_force_eq22(q: Array, params: Params, env: Env) -> Array:
    """The paper's *printed* closed form of the I-APF repulsive force, eq 22.

    It is not the gradient of eqs 13-14 (it drops a factor exp(m (S - r_i)) in its
    second term; ERRATA 2) and does not reproduce Table III. Kept only to compare
    with the exact ``-jax.grad`` force.

    Returns:
      (2,) force.
    """
    r_i, eta_i = adaptive_gains(params, env)
    s = jnp.maximum(surface_distances(q, env), _MIN_DIST)
    e1 = 1.0 + jnp.exp(jnp.minimum(params.m * (s - r_i), 80.0))
    coef = -0.5 * eta_i / (s**3 * e1) - 0.5 * params.m * eta_i / (s**2 * e1**2)
    return jnp.sum(coef[:, None] * (env.obstacles - q), axis=0)
