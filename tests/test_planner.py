"""The single-run planner: transforms agree, stop rules, and properties on random environments."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import iapf_jax as ia
from iapf_jax import Status

jplan = jax.jit(ia.plan, static_argnames="options")
F64 = jnp.float64


def _problem(name="e6", dtype=F64):
    from iapf_jax.io.config import config_dir

    return ia.load_config(config_dir() / f"{name}.toml", dtype)


def _same(a, b):
    for x, y in zip(a, b):
        if x is None:
            assert y is None
        else:
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_jit_equals_eager():
    p = _problem("e3")
    opts = ia.Options(max_steps=p.max_steps, record=True)
    _same(jplan(p.start, p.params, p.env, opts), ia.plan(p.start, p.params, p.env, opts))


def test_vmap_equals_single_runs():
    p = _problem("e1")
    xis = jnp.asarray([0.1, 0.15, 0.3], F64)
    starts = jnp.asarray([[0.0, 5.0], [0.0, 4.0], [1.0, 6.0]], F64)
    batched = jax.jit(jax.vmap(lambda s, xi: ia.plan(s, p.params._replace(xi=xi), p.env)))(starts, xis)
    for i in range(3):
        one = jplan(starts[i], p.params._replace(xi=xis[i]), p.env, ia.Options())
        _same(jax.tree.map(lambda x, i=i: x[i], batched), one)


def test_unrolled_equals_vectorized_obstacle_loop():
    """Same function written two ways: same steps and status; finals equal to rounding."""
    p = _problem("e6")
    a = jplan(p.start, p.params, p.env, ia.Options(obstacle_loop="unrolled"))
    b = jplan(p.start, p.params, p.env, ia.Options(obstacle_loop="vectorized"))
    assert int(a.steps) == int(b.steps) == 1422 and int(a.status) == int(b.status) == Status.REACHED
    np.testing.assert_allclose(a.final, b.final, atol=1e-9)


def test_record_buffers_are_consistent():
    p = _problem("e1")
    res = jplan(p.start, p.params, p.env, ia.Options(record=True, max_steps=2000))
    k = int(res.steps)
    traj, forces = np.asarray(res.trajectory), np.asarray(res.forces)
    assert traj.shape == (2001, 2) and forces.shape == (2000, 4)
    np.testing.assert_array_equal(traj[0], p.start)
    np.testing.assert_array_equal(traj[k:], np.broadcast_to(res.final, (2001 - k, 2)))
    moves = np.linalg.norm(np.diff(traj[: k + 1], axis=0), axis=1)
    np.testing.assert_allclose(moves, 0.01, rtol=1e-9)
    np.testing.assert_allclose(float(res.d_trav), moves.sum(), rtol=1e-12)
    assert np.all(forces[k:] == 0) and np.all(np.abs(forces[:k, 0]) > 0)
    np.testing.assert_allclose(forces[:k, 3], forces[:k, 1] + forces[:k, 2])  # eq 19
    # each move is c along (F_x, F_ynew), eqs 10-11
    heading = np.arctan2(forces[:k, 3], forces[:k, 0])
    np.testing.assert_allclose(
        np.diff(traj[: k + 1], axis=0), 0.01 * np.stack([np.cos(heading), np.sin(heading)], 1), atol=1e-12
    )


def test_max_steps_status():
    p = _problem("e6")
    res = jplan(p.start, p.params, p.env, ia.Options(max_steps=250))
    assert int(res.status) == Status.MAX_STEPS and int(res.steps) == 250


def test_collision_status():
    """A robot radius that makes the E2 path (closest approach 0.25) hit the obstacle."""
    p = _problem("e2")
    env = p.env._replace(robot_radius=jnp.asarray(0.3, F64))
    res = jplan(p.start, p.params, env, ia.Options())
    assert int(res.status) == Status.COLLIDED
    assert float(res.min_clearance) <= 0.0 and float(res.min_clearance) > -0.011


def test_start_on_an_obstacle_is_finite_and_collided():
    p = _problem("e1")
    res = jplan(jnp.asarray([5.0, 5.0], F64), p.params, p.env, ia.Options())
    assert int(res.status) == Status.COLLIDED and int(res.steps) == 0
    assert all(np.all(np.isfinite(np.asarray(x))) for x in res[:6])


def test_start_at_goal_is_reached_in_zero_steps():
    p = _problem("e1")
    res = jplan(p.env.goal, p.params, p.env, ia.Options())
    assert int(res.status) == Status.REACHED and int(res.steps) == 0 and float(res.d_trav) == 0.0


def test_zero_force_heads_along_x_with_finite_gradient():
    np.testing.assert_array_equal(ia.planner.heading(jnp.asarray(0.0), jnp.asarray(0.0)), [1.0, 0.0])
    jac = jax.jacfwd(lambda f: ia.planner.heading(f[0], f[1]))(jnp.zeros(2))
    assert np.all(np.isfinite(jac))


def test_no_obstacles_walks_straight_to_the_goal():
    env = ia.make_env([3.003, 4.004], np.zeros((0, 2)), dtype=F64)  # 5.005 away
    res = jplan(jnp.zeros(2, F64), ia.Params(), env, ia.Options())
    assert int(res.status) == Status.REACHED and int(res.steps) == 500  # 0.005 left after 500 steps of 0.01
    np.testing.assert_allclose(res.final, [3.0, 4.0], atol=1e-12)
    assert np.isinf(float(res.min_clearance))


def test_trapped_is_detected_within_a_window_of_stalling():
    """The T-APF on E1 stalls at x ~ 3.84 (step ~385) and is flagged at the next check."""
    p = _problem("e1")
    opts = ia.Options(method="tapf", record=True)
    res = jplan(p.start, p.params, p.env, opts)
    x = np.asarray(res.trajectory)[: int(res.steps) + 1, 0]
    stall = int(np.argmax(x))
    assert int(res.status) == Status.TRAPPED
    assert stall < int(res.steps) <= stall + 2 * opts.trap_window
    assert int(res.steps) % opts.trap_window == 0


def test_forward_mode_derivative_is_finite():
    p = _problem("e1")
    d = jax.jacfwd(lambda xi: ia.plan(p.start, p.params._replace(xi=xi), p.env).final)(p.params.xi)
    assert np.all(np.isfinite(np.asarray(d)))


# -- properties on random environments ------------------------------------------------------------

N_OBS, MAX_STEPS, PROP_OPTS = 4, 400, ia.Options(max_steps=400, record=True, trap_window=50)
_coord = st.floats(0.0, 10.0, allow_nan=False)


@st.composite
def random_runs(draw):
    obstacles = [(draw(_coord), draw(_coord)) for _ in range(N_OBS)]
    radii = [draw(st.sampled_from([0.0, 0.0, 0.3, 1.0])) for _ in range(N_OBS)]
    start = (draw(_coord), draw(_coord))
    goal = (draw(_coord), draw(_coord))
    params = ia.Params(
        xi=draw(st.floats(0.01, 2.0)),
        eta=draw(st.floats(0.0, 5.0)),
        r=draw(st.floats(0.1, 6.0)),
        m=draw(st.sampled_from([0.1, 1.0, 6.0, 50.0])),
        n_aux=draw(st.floats(0.0, 5.0)),
        n_adapt=draw(st.floats(0.0, 3.0)),
        c=draw(st.sampled_from([0.01, 0.05])),
        tol=0.02,
    )
    method = draw(st.sampled_from(["iapf", "tapf"]))
    return obstacles, radii, start, goal, params, method


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(random_runs())
def test_properties_on_random_environments(run):
    obstacles, radii, start, goal, params, method = run
    env = ia.make_env(goal, obstacles, radii, robot_radius=0.05, dtype=F64)
    params = jax.tree.map(lambda x: jnp.asarray(x, F64), params)
    opts = PROP_OPTS if method == "iapf" else ia.Options(method="tapf", max_steps=400, record=True, trap_window=50)
    res = jplan(jnp.asarray(start, F64), params, env, opts)
    k, status = int(res.steps), int(res.status)
    for x in (res.e_rg, res.d_trav, res.min_clearance, res.final, res.trajectory, res.forces):
        assert np.all(np.isfinite(np.asarray(x)))
    assert 0 <= k <= MAX_STEPS and status in (1, 2, 3, 4)
    traj = np.asarray(res.trajectory)[: k + 1]
    moves = np.linalg.norm(np.diff(traj, axis=0), axis=1)
    np.testing.assert_allclose(float(res.d_trav), moves.sum(), rtol=1e-9, atol=1e-12)  # eq 23
    np.testing.assert_allclose(moves, float(params.c), rtol=1e-9)
    np.testing.assert_allclose(float(res.e_rg), np.linalg.norm(traj[-1] - np.asarray(goal)), rtol=1e-12)
    # the clearance of every visited point, recomputed
    d = np.linalg.norm(traj[:, None, :] - np.asarray(obstacles)[None], axis=2) - np.asarray(radii) - 0.05
    np.testing.assert_allclose(float(res.min_clearance), d.min(), rtol=1e-9, atol=1e-12)
    assert (status == Status.REACHED) == (float(res.e_rg) < 0.02)
    assert (status == Status.COLLIDED) == (float(res.min_clearance) <= 0 and status != Status.REACHED)
    if status == Status.MAX_STEPS:
        assert k == MAX_STEPS
    if status == Status.TRAPPED:
        assert k % 50 == 0 and np.linalg.norm(traj[-1] - traj[-51]) < 0.1 * 50 * float(params.c)
    # no earlier point was already within tol or inside an obstacle
    assert np.all(np.linalg.norm(traj[:-1] - np.asarray(goal), axis=1) >= 0.02)
    assert np.all(d[:-1] > 0)


def test_half_precision_runs_in_its_own_dtype():
    # float16 has no complex type: the carried repulsion falls back to a (2,) stack
    p = _problem("e1")
    start = jnp.asarray([0.0, 5.0], jnp.float16)
    with pytest.warns(ia.planner.PrecisionWarning, match="computes in float16"):  # it runs, and says so
        res = jax.jit(ia.plan, static_argnames="options")(start, p.params, p.env, ia.Options())
    assert res.final.dtype == jnp.float16 and res.e_rg.dtype == jnp.float16
    assert int(res.status) in (Status.REACHED, Status.TRAPPED) and int(res.steps) > 0
