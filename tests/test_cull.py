"""obstacle_loop="culled": one neighbour list per run, the same run in every engine, a clearance that never
overstates, and no change where the dropped obstacles' terms are exactly zero."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from iapf_jax import Options, Params, Status, make_env, plan, plan_batch, stack_envs
from iapf_jax.batch import blocks_needed, plan_batch_traced, trace_paths
from iapf_jax.potentials import culls, nearest, unrolls

PARAMS = Params(xi=0.4, eta=2.0, r=0.6, m=1.0, n_aux=3.0, c=0.1)
CULLED = Options(method="iapf_plus", max_steps=400, trap_window=25, obstacle_loop="culled", cull_k=6, cull_every=4)
plan_jit = jax.jit(plan, static_argnames="options")


def _world(seed: int, n: int = 24, dtype=jnp.float64):
    rng = np.random.default_rng(seed)
    centres = rng.uniform([1.5, 1.0], [8.5, 9.0], (n, 2))
    return make_env([10.0, 5.0], centres, rng.uniform(0.1, 0.4, n), dtype=dtype)


def _bits_equal(a, b):
    for f in ("status", "steps", "e_rg", "d_trav", "min_clearance", "final"):
        x, y = np.asarray(getattr(a, f)), np.asarray(getattr(b, f))
        assert x.dtype == y.dtype and x.shape == y.shape, f
        np.testing.assert_array_equal(x.reshape(-1).view(np.uint8), y.reshape(-1).view(np.uint8), err_msg=f)


def test_option_checks_and_when_it_culls():
    for bad in ({"cull_k": 0}, {"cull_every": 0}, {"cull_k": 2.5}, {"cull_every": True}):
        with pytest.raises(ValueError, match="cull"):
            Options(**bad)
    assert culls(24, "culled", 6) and not culls(6, "culled", 6) and not culls(24, "auto", 6)
    assert unrolls(100, "culled", 16) and not unrolls(100, "culled", 64) and unrolls(8, "culled", 64)


def test_nearest_lists_the_k_nearest_and_the_next_distance():
    env = _world(0)
    idx, s_next = nearest(jnp.float64(3.0), jnp.float64(4.0), env, 6)
    s = np.hypot(*(np.asarray(env.obstacles) - [3.0, 4.0]).T) - np.asarray(env.obstacle_radius)
    order = np.argsort(s)
    assert set(np.asarray(idx).tolist()) == set(order[:6].tolist())
    assert float(s_next) == pytest.approx(s[order[6]], abs=1e-12)
    padded = stack_envs([env, make_env([10.0, 5.0], np.asarray(env.obstacles)[:10], 0.2)])
    one = jax.tree.map(lambda x: x[1], padded)
    _, s_pad = nearest(jnp.float64(3.0), jnp.float64(4.0), one, 10)  # past the 10 real ones: padding
    assert np.isinf(float(s_pad))


def test_few_obstacles_culled_is_auto_bit_for_bit():
    env = _world(1, n=6)
    start = jnp.array([0.0, 5.0])
    _bits_equal(
        plan_jit(start, PARAMS, env, CULLED),
        plan_jit(start, PARAMS, env, dataclasses.replace(CULLED, obstacle_loop="auto")),
    )


@pytest.mark.parametrize("segment", [8, 6])  # 8: blocks of cull_every moves; 6: a list check per move
def test_pool_equals_plan_and_vmap(segment):
    b = 20
    env = stack_envs([_world(s) for s in range(b)])
    starts = jnp.stack([jnp.array([0.0, y]) for y in np.linspace(2.0, 8.0, b)])
    pool = plan_batch(starts, PARAMS, env, CULLED, lanes=8, segment=segment, devices=None)
    vm = plan_batch(starts, PARAMS, env, CULLED, engine="vmap")
    _bits_equal(pool, vm)
    for i in (0, 7, 13):
        one = jax.tree.map(lambda x, i=i: x[i], (pool, env))
        _bits_equal(one[0], plan_jit(starts[i], PARAMS, one[1], CULLED))
    assert {int(s) for s in np.asarray(pool.status)} - {int(Status.REACHED)}  # not only one outcome
    assert (np.asarray(pool.status) == Status.REACHED).any()


def test_traced_paths_are_the_recorded_trajectories():
    b = 12
    env = stack_envs([_world(10 + s) for s in range(b)])
    starts = jnp.stack([jnp.array([0.0, y]) for y in np.linspace(2.0, 8.0, b)])
    ref = plan_batch(starts, PARAMS, env, dataclasses.replace(CULLED, record=True))
    need = blocks_needed(np.asarray(ref.steps), 8)
    res, _, trace = plan_batch_traced(starts, PARAMS, env, CULLED, capacity=int(need.sum()), lanes=8, segment=8)
    _bits_equal(res, ref)
    steps = np.asarray(res.steps)
    paths, whole = trace_paths(trace, np.arange(b), np.asarray(starts), steps, int(need.max()))
    assert whole.all()
    traj = np.asarray(ref.trajectory)
    for r in range(b):
        np.testing.assert_array_equal(paths[r, : steps[r] + 1], traj[r, : steps[r] + 1])


def test_dropped_obstacles_with_zero_terms_change_nothing():
    """Far discs (1,000 away: exp(-m S) is exactly 0) dropped from the sum: the same run, to rounding."""
    near = _world(2, n=6)
    far = np.asarray(near.obstacles)[:1] + 1000.0 + np.arange(20)[:, None]
    env = make_env(
        [10.0, 5.0],
        np.concatenate([np.asarray(near.obstacles), far]),
        np.r_[np.asarray(near.obstacle_radius), [0.3] * 20],
    )
    start = jnp.array([0.0, 5.0])
    p = PARAMS._replace(m=6.0)
    full = plan_jit(start, p, env, dataclasses.replace(CULLED, obstacle_loop="auto"))
    cut = plan_jit(start, p, env, CULLED)
    assert int(full.status) == int(cut.status) == Status.REACHED and int(full.steps) == int(cut.steps)
    np.testing.assert_allclose(float(cut.d_trav), float(full.d_trav), rtol=1e-12)
    np.testing.assert_allclose(float(cut.min_clearance), float(full.min_clearance), rtol=1e-12)


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(1, 8), every=st.sampled_from([1, 4, 16]))
def test_clearance_never_overstates(seed, k, every):
    """The culled clearance is at most the exact one at every visited point, so a collision is never missed."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(k + 1, 40))
    env = make_env(
        [10.0, 5.0], rng.uniform([1.0, 1.0], [9.0, 9.0], (n, 2)), rng.uniform(0.05, 0.5, n), dtype=jnp.float64
    )
    opts = dataclasses.replace(CULLED, cull_k=k, cull_every=every, record=True, max_steps=300)
    res = plan_jit(jnp.array([0.0, float(rng.uniform(1, 9))]), PARAMS._replace(c=0.2), env, opts)
    steps = int(res.steps)
    pts = np.asarray(res.trajectory)[: steps + 1]
    exact = np.hypot(*(pts[:, None, :] - np.asarray(env.obstacles)[None]).transpose(2, 0, 1)) - np.asarray(
        env.obstacle_radius
    )
    assert float(res.min_clearance) <= exact.min() + 1e-12
    if exact.min() <= 0:
        assert int(res.status) == Status.COLLIDED
