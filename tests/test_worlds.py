"""Worlds batch too: padding a world changes nothing, and a batch of worlds is the per-world runs, bit for bit."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import iapf_jax as ia

FIELDS = ("status", "steps", "e_rg", "d_trav", "min_clearance", "final")
OPTS = ia.Options(max_steps=5000)

MOTION = ("velocity", "times", "waypoints", "dt")  # the Env fields of moving discs (None when static)


def _same(a, b):
    for k in FIELDS:
        np.testing.assert_array_equal(np.asarray(getattr(a, k)), np.asarray(getattr(b, k)), err_msg=k)


@pytest.fixture(scope="module")
def worlds(paper_runs64):
    problems, _ = paper_runs64
    single = [ia.plan(p.start, p.params, p.env, OPTS) for p in problems]
    return problems, single


@pytest.mark.parametrize("name", ["e1", "e6"])
@pytest.mark.parametrize("loop", ["auto", "vectorized"])
def test_a_padded_world_is_the_same_world(worlds, name, loop):
    problems, single = worlds
    i = [p.name for p in problems].index(name)
    p = problems[i]
    opts = ia.Options(max_steps=5000, obstacle_loop=loop)
    _same(ia.plan(p.start, p.params, ia.pad_env(p.env, 17), opts), ia.plan(p.start, p.params, p.env, opts))
    q = jnp.asarray([4.0, 4.5])
    padded = ia.pad_env(p.env, 17)
    for fn in (ia.potentials.iapf_potential, ia.potentials.tapf_potential):
        assert fn(q, p.params, padded) == fn(q, p.params, p.env)
        np.testing.assert_array_equal(jax.grad(fn)(q, p.params, padded), jax.grad(fn)(q, p.params, p.env))


def test_a_batch_of_worlds_is_the_per_world_runs(worlds):
    problems, single = worlds
    reps = 25  # 150 runs: the pool is sharded over both host devices
    envs = ia.stack_envs([p.env for p in problems] * reps)
    starts = jnp.stack([p.start for p in problems] * reps)
    params = jax.tree.map(lambda *x: jnp.stack(x), *([p.params for p in problems] * reps))
    assert envs.obstacles.shape == (150, 12, 2) and envs.obstacle_mask.shape == (150, 12)
    for engine in ("pool", "vmap"):
        res = ia.plan_batch(starts, params, envs, OPTS, engine=engine)
        for b in range(150):
            _same(jax.tree.map(lambda x, b=b: x[b], res), single[b % len(problems)])


def test_gradients_through_a_padded_world_are_the_same(worlds):
    problems, _ = worlds
    p = problems[0]
    opts = ia.Options(max_steps=1100, loop="checkpointed")
    v0, g0, s0 = ia.metric_grad("arrival_length", p.start, p.params, p.env, opts)
    v1, g1, s1 = ia.metric_grad("arrival_length", p.start, p.params, ia.pad_env(p.env, 4), opts)
    assert v0 == v1
    for a, b in zip(jax.tree.leaves((g0, s0)), jax.tree.leaves((g1, s1))):
        assert np.all(np.isfinite(b))
        np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-14)


def test_bad_world_shapes_are_refused(worlds):
    problems, _ = worlds
    p = problems[0]
    with pytest.raises(ValueError, match="obstacle_mask"):
        ia.plan(p.start, p.params, p.env._replace(obstacle_mask=jnp.ones(3, bool)))
    with pytest.raises(ValueError, match="more than n"):
        ia.pad_env(problems[5].env, 3)
    envs = ia.stack_envs([q.env for q in problems])
    with pytest.raises(ValueError, match="must have shape"):
        ia.plan_batch(jnp.zeros((4, 2)), p.params, envs)  # 6 worlds for 4 starts
    with pytest.raises(ValueError, match="obstacles must have shape"):
        ia.plan_batch(jnp.zeros((4, 2)), p.params, envs._replace(goal=p.env.goal))


def test_a_sweep_over_worlds_of_different_sizes_compiles_once_and_changes_no_run(worlds):
    from iapf_jax import sweep as sw

    problems, _ = worlds
    e1, e6 = problems[0], problems[5]
    spec = ia.SweepSpec(axes=(ia.Grid("xi", (0.15, 0.3)), ia.Grid("start_y", (4.0, 5.0))))
    opts = ia.Options(max_steps=1500)
    compiles = []

    def count(event, *args, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration":
            compiles.append(event)

    jax.monitoring.register_event_duration_secs_listener(count)
    try:
        both = sw.run_sweep([e1, e6], spec, options=opts, chunk=4, dtype=np.float64)
    finally:
        jax.monitoring.unregister_event_duration_listener(count)
    assert len(compiles) == 1  # E1 (1 obstacle) padded to E6's 12: one program
    alone = [sw.run_sweep(p, spec, options=opts, chunk=4, dtype=np.float64) for p in (e1, e6)]
    for k in sw.METRICS:
        np.testing.assert_array_equal(both[k], np.concatenate([a[k] for a in alone]), err_msg=k)


def test_host_padding_and_stacking_equal_the_traced_path():
    # concrete worlds are padded and stacked in NumPy; traced ones in JAX: the same arrays, dtypes, weak types
    envs = [
        ia.make_env([10.0, 5.0], np.full((n, 3), [5.0, 5.0, 0.1]), robot_radius=r, dtype=jnp.float64)
        for n, r in ((3, 0.1), (0, 0.0), (7, 0.2))
    ]
    envs.append(envs[0]._replace(robot_radius=0.05))  # a Python float field: weak-typed in JAX
    eager = ia.stack_envs(envs, 9)
    traced = jax.jit(lambda es: ia.stack_envs(es, 9))(envs)
    for f in ia.Env._fields:
        a, b = getattr(eager, f), getattr(traced, f)
        if f in MOTION:  # static worlds: no fields of moving discs, on either path
            assert a is None and b is None, f
            continue
        assert isinstance(a, jax.Array) and a.dtype == b.dtype and a.weak_type == b.weak_type, f
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=f)
    one = ia.pad_env(envs[0], 5)
    one_traced = jax.jit(lambda e: ia.pad_env(e, 5))(envs[0])
    for f in ia.Env._fields:
        a, b = getattr(one, f), getattr(one_traced, f)
        if f in MOTION:
            assert a is None and b is None, f
            continue
        assert isinstance(a, jax.Array) and a.dtype == b.dtype, f
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=f)
