"""Every public entry point computes in the dtype of its inputs (the optax float64-test habit).

Runs each one on float32 and on float64 inputs, as called (they compile
themselves) and inside a user's ``jax.jit``, and checks the dtype of every
floating output. x64 is on (conftest), so a float32 result proves the
function did not promote.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import iapf_jax as ia
from iapf_jax import sweep as sw

DTYPES = [jnp.float32, jnp.float64]
OPTS = ia.Options(max_steps=60, trap_window=30)


def _world(dtype):
    # a near goal past two obstacles: reached in 40 steps (tested below)
    env = ia.make_env([0.4, 0.05], [[0.2, 0.3], [0.25, -0.3]], [0.05, 0.0], dtype=dtype)
    params = jax.tree.map(lambda x: jnp.asarray(x, dtype), ia.Params(eta=0.001, r=0.5, m=2.0))
    return jnp.asarray([0.0, 0.0], dtype), params, env


def _float_leaves(tree):
    return [x for x in jax.tree.leaves(tree) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating)]


def _check(tree, dtype):
    leaves = _float_leaves(tree)
    assert leaves, "no float output"
    assert all(jnp.asarray(x).dtype == dtype for x in leaves), [jnp.asarray(x).dtype for x in leaves]


def _calls(start, params, env):
    q = jnp.asarray([0.1, 0.1], start.dtype)
    starts = jnp.stack([start, start + 0.01])
    cp = ia.Options(max_steps=60, trap_window=30, loop="checkpointed")
    return {
        "plan": lambda: ia.plan(start, params, env, OPTS),
        "plan_record": lambda: ia.plan(start, params, env, ia.Options(max_steps=60, record=True)),
        "plan_batch": lambda: ia.plan_batch(starts, params, env, OPTS),
        "plan_batch_vmap": lambda: ia.plan_batch(starts, params, env, OPTS, engine="vmap"),
        "path_metrics": lambda: ia.path_metrics(start, params, env, cp),
        "metric_grad": lambda: ia.metric_grad("arrival_length", start, params, env, cp),
        "force_terms": lambda: ia.planner.force_terms(q, params, env),
        "iapf_potential": lambda: ia.potentials.iapf_potential(q, params, env),
        "tapf_potential": lambda: ia.potentials.tapf_potential(q, params, env),
        "grad_potential": lambda: jax.grad(ia.potentials.iapf_potential)(q, params, env),
        "eq22": lambda: ia.potentials.iapf_repulsive_force_eq22(q, params, env),
        "adaptive_gains": lambda: ia.potentials.adaptive_gains(params, env),
        "heading": lambda: ia.planner.heading(q[0], q[1]),
    }


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("name", list(_calls(*_world(jnp.float64))))
def test_public_functions_keep_the_input_dtype(name, dtype):
    start, params, env = _world(dtype)
    call = _calls(start, params, env)[name]
    out = call()
    _check(out, dtype)
    _check(jax.jit(call)(), dtype)  # nested in a user's jit: the same


@pytest.mark.parametrize("dtype", DTYPES)
def test_plan_reaches_in_both_dtypes_with_the_same_steps(dtype):
    res = ia.plan(*_world(dtype), OPTS)
    ref = ia.plan(*_world(jnp.float64), OPTS)
    assert int(res.status) == int(ref.status) == ia.Status.REACHED
    assert int(res.steps) == int(ref.steps)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_sweep_columns_keep_the_run_dtype(dtype):
    start, params, env = _world(dtype)
    prob = ia.Problem(start=start, params=params, env=env, name="w", max_steps=60)
    cols = ia.run_sweep(prob, ia.SweepSpec(axes=(ia.Grid("xi", (0.1, 0.2)),)), options=OPTS, dtype=dtype)
    for k in ("e_rg", "d_trav", "min_clearance", "final_x", "final_y"):
        assert cols[k].dtype == dtype, k
    assert cols["xi"].dtype == np.float64  # axis values are stored as given
    assert cols["status"].dtype.kind == "U" and set(cols["status"]) <= set(ia.Status.labels())
    assert sw.summarize(cols["status"], cols["d_trav"])["runs"] == 2
