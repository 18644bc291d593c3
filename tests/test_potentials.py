"""Potentials and forces: jax.grad against independent hand-derived forces; finite at singular points."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import iapf_jax as ia
from iapf_jax import potentials as pot

E6 = [(3, 4), (4, 4), (5, 4), (5, 4.5), (5, 5), (5, 5.5), (5, 6), (4, 6), (3, 6), (9, 5), (9, 4), (9, 6)]
POINTS = [(0.0, 5.0), (4.2, 5.1), (6.0, 3.3), (8.7, 5.4), (9.9, 5.02), (2.0, 8.0)]


def _setup(dtype=jnp.float64, radius=0.0):
    env = ia.make_env([10.0, 5.0], E6, np.full(len(E6), radius), dtype=dtype)
    params = ia.Params(xi=0.21, eta=2.0, r=4.0, m=6.0, n_aux=3.0)
    return jax.tree.map(lambda x: jnp.asarray(x, dtype), params), env


def _iapf_force_by_hand(q, params, env):
    """F = -grad U written out with numpy: dU_i/dS = -0.5 eta_i (s/S^2 + m s (1 - s)/S)."""
    q, o = np.asarray(q), np.asarray(env.obstacles)
    g, rad = np.asarray(env.goal), np.asarray(env.obstacle_radius)
    xi, eta, r, m, n_adapt = (float(getattr(params, k)) for k in ("xi", "eta", "r", "m", "n_adapt"))
    s_og = np.linalg.norm(o - g, axis=1) - rad
    r_i = r / (1 + np.exp(n_adapt * (r - s_og)))
    eta_i = np.where(r <= s_og, eta, eta * r_i / r)
    d = np.linalg.norm(q - o, axis=1)
    S = d - rad
    sig = 1 / (1 + np.exp(m * (S - r_i)))
    dU_dS = -0.5 * eta_i * (sig / S**2 + m * sig * (1 - sig) / S)
    f_rep = -np.sum(dU_dS[:, None] * (q - o) / d[:, None], axis=0)
    return -xi * (q - g) + f_rep, f_rep


def _tapf_force_by_hand(q, params, env):
    """Eq 4 with eq 2: F_rep = eta (1/S - 1/r) / S^2 * (q - o)/S inside r."""
    q, o, g = np.asarray(q), np.asarray(env.obstacles), np.asarray(env.goal)
    eta, r, xi = float(params.eta), float(params.r), float(params.xi)
    S = np.linalg.norm(q - o, axis=1)
    mag = np.where(S <= r, eta * (1 / S - 1 / r) / S**2, 0.0)
    return -xi * (q - g) + np.sum(mag[:, None] * (q - o) / S[:, None], axis=0)


@pytest.mark.parametrize("radius", [0.0, 0.1])
@pytest.mark.parametrize("q", POINTS)
def test_iapf_grad_equals_hand_derived(q, radius):
    params, env = _setup(radius=radius)
    q = jnp.asarray(q)
    f_grad = -jax.grad(ia.potentials.iapf_potential)(q, params, env)
    f_hand, f_rep_hand = _iapf_force_by_hand(q, params, env)
    np.testing.assert_allclose(f_grad, f_hand, rtol=1e-10, atol=1e-12)
    fx, fy, v, fynew, f_rep, _ = ia.planner.force_terms(q, params, env)
    np.testing.assert_allclose([fx, fy], f_hand, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(f_rep, f_rep_hand, rtol=1e-10, atol=1e-12)
    # eq 18 with the reproducing sign (docs/reading.md, R3), and eq 19
    v_hand = f_rep_hand[0] / (1 + np.exp(3.0 * f_hand[0] - f_hand[1]))
    np.testing.assert_allclose(v, v_hand, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(fynew, f_hand[1] + v_hand, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("q", POINTS)
def test_tapf_grad_equals_eq4(q):
    params, env = _setup()
    q = jnp.asarray(q)
    np.testing.assert_allclose(
        -jax.grad(ia.potentials.tapf_potential)(q, params, env),
        _tapf_force_by_hand(q, params, env),
        rtol=1e-10,
        atol=1e-12,
    )


def test_tapf_repulsion_vanishes_beyond_r():
    params, env = _setup()
    q = jnp.asarray([-5.0, 12.0])  # > r = 4 from every obstacle
    assert float(ia.potentials.tapf_repulsive_potential(q, params, env)) == 0.0
    assert np.all(np.asarray(jax.grad(ia.potentials.tapf_repulsive_potential)(q, params, env)) == 0.0)


def test_eq22_is_the_gradient_without_the_exp_factor():
    """docs/reading.md R2: eq 22 as printed equals the true gradient with m e^{m(S-r)} replaced by m."""
    params, env = _setup()
    q = jnp.asarray([4.2, 5.1])
    o = np.asarray(env.obstacles)
    r_i, eta_i = (np.asarray(a) for a in ia.potentials.adaptive_gains(params, env))
    S = np.linalg.norm(np.asarray(q) - o, axis=1)
    e = np.exp(6.0 * (S - r_i))
    printed = np.sum(
        (0.5 * eta_i * (1 / (S**3 * (1 + e)) + 6.0 / (S**2 * (1 + e) ** 2)))[:, None] * (np.asarray(q) - o), axis=0
    )
    np.testing.assert_allclose(ia.potentials.iapf_repulsive_force_eq22(q, params, env), printed, rtol=1e-10)
    true = -jax.grad(ia.potentials.iapf_repulsive_potential)(q, params, env)
    assert np.max(np.abs(np.asarray(true) - printed)) > 1e-3


def test_adaptive_gains_match_the_papers_e3_values():
    """Text of Sec. IV: eta_new 0.0949 and r_new 0.1897 at obstacle (9, 5) of E3; E1 r_new 2.924."""
    params = ia.Params(xi=0.65, eta=2.0, r=4.0, n_adapt=1.0)
    params = jax.tree.map(lambda x: jnp.asarray(x, jnp.float64), params)
    r_i, eta_i = ia.potentials.adaptive_gains(params, ia.make_env([10, 5], [(5, 5), (9, 5)], dtype=jnp.float64))
    assert round(float(eta_i[1]), 4) == 0.0949 and round(float(r_i[1]), 4) == 0.1897
    assert round(float(r_i[0]), 3) == 2.924 and float(eta_i[0]) == 2.0


@pytest.mark.parametrize("fn", [ia.potentials.iapf_potential, ia.potentials.tapf_potential])
@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_finite_at_singular_points(fn, dtype):
    """On an obstacle centre, on an obstacle surface, at the goal, with a huge sigmoid exponent."""
    params, env = _setup(dtype, radius=0.25)
    # one compiled call for every point and m (jitted: eager Hessians cost seconds of dispatch)
    qs = jnp.asarray([[5.0, 5.0], [5.25, 5.0], [10.0, 5.0], [9.0, 4.0]], dtype)
    ms = jnp.asarray([6.0, 1e6], dtype)

    @jax.jit
    def at(q, m):
        p = params._replace(m=m)
        val, grad = jax.value_and_grad(fn)(q, p, env)
        return val, grad, jax.hessian(fn)(q, p, env)

    val, grad, hess = jax.vmap(jax.vmap(at, in_axes=(0, None)), in_axes=(None, 0))(qs, ms)
    assert val.shape == (2, 4) and grad.shape == (2, 4, 2) and hess.shape == (2, 4, 2, 2)
    assert val.dtype == dtype and hess.dtype == dtype
    for x in (val, grad, hess):
        assert np.all(np.isfinite(x)), np.argwhere(~np.isfinite(np.asarray(x)))


def test_safe_norm_gradient_at_zero():
    assert np.all(np.asarray(jax.grad(pot.safe_norm)(jnp.zeros(2))) == 0.0)
    np.testing.assert_allclose(jax.grad(pot.safe_norm)(jnp.asarray([3.0, 4.0])), [0.6, 0.8])


@pytest.mark.parametrize("x", [1e-6, 0.37, 2.0, -3.5, 1e6])
def test_reciprocal_value_and_derivatives_are_those_of_1_over_x(x):
    """The custom JVP (derivative from the quotient) changes how, not what: value, first and second derivative."""
    x = jnp.float64(x)
    assert pot.reciprocal(x) == 1.0 / x
    np.testing.assert_allclose(jax.grad(pot.reciprocal)(x), -1.0 / x**2, rtol=1e-14)
    np.testing.assert_allclose(jax.grad(jax.grad(pot.reciprocal))(x), 2.0 / x**3, rtol=1e-14)
    np.testing.assert_allclose(jax.jvp(pot.reciprocal, (x,), (jnp.float64(3.0),))[1], -3.0 / x**2, rtol=1e-14)
