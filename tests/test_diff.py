"""Differentiable planning: loop kinds, smooth metrics, gradients vs finite differences.

One compile serves all six paper environments: each is padded to 12 obstacles
with obstacles a million units away, whose repulsion is exactly 0.0 in float64
(the sigmoid of eq 14 underflows) and whose distances never win a minimum, so a
padded environment is the same function as the paper's (the Table III test
below checks the step counts).
"""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from iapf_jax import Options, Status, load_config, plan, plan_batch
from iapf_jax.loops import checkpoint_block
from iapf_jax.metrics import Smoothing, metric_grad, path_metrics
from iapf_jax.types import GAINS, Env

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "paper"
ENVS = ("e1", "e2", "e3", "e4", "e5", "e6")
TABLE3_STEPS = {"e1": 1072, "e2": 1020, "e3": 1038, "e4": 1197, "e5": 1407, "e6": 1422}
N_OBS = 12
# explicit dtype: a weakly typed jnp.asarray(1.0) would recompile every jitted function
F64 = jnp.float64
# 1500 iterations cover the longest paper run (1422 moves) with a margin.
OPTS = Options(max_steps=1500, loop="checkpointed", obstacle_loop="vectorized")
METRICS = ("arrival_length", "soft_clearance", "final_distance", "reach_margin")


def _padded(env: Env, n: int = N_OBS) -> Env:
    k = n - env.obstacles.shape[0]
    far = jnp.stack([1e6 + jnp.arange(k, dtype=env.obstacles.dtype), jnp.full((k,), 1e6)], axis=1)
    return env._replace(
        obstacles=jnp.concatenate([env.obstacles, far]),
        obstacle_radius=jnp.concatenate([env.obstacle_radius, jnp.zeros((k,), env.obstacle_radius.dtype)]),
    )


@pytest.fixture(scope="module")
def problems():
    out = {}
    for name in ENVS:
        prob = load_config(CONFIGS / f"{name}.toml")
        out[name] = (prob.start, prob.params, _padded(prob.env))
    return out


@pytest.fixture(scope="module")
def metrics_fn():
    return jax.jit(path_metrics, static_argnames="options")


def _metric_vector(params, start, env, options):
    m = path_metrics(start, params, env, options)
    return jnp.stack([getattr(m, k) for k in METRICS])


@pytest.fixture(scope="module")
def jac_fn():
    """(len(METRICS),) metrics -> (d/d params, d/d start), reverse mode, checkpointed loop."""
    return jax.jit(jax.jacrev(_metric_vector, argnums=(0, 1)), static_argnums=3)


def test_options_loop_is_validated():
    with pytest.raises(ValueError, match="loop"):
        Options(loop="fori")


def test_reverse_mode_through_the_while_loop_names_the_option_to_change():
    prob = load_config(CONFIGS / "e1.toml")
    opts = Options(max_steps=300)

    def d_trav_of(xi, engine=None):
        params = prob.params._replace(xi=xi)
        if engine is None:
            return plan(prob.start, params, prob.env, opts).e_rg
        return plan_batch(prob.start[None], params, prob.env, opts, engine=engine).e_rg[0]

    xi = jnp.asarray(0.15)
    for engine in (None, "pool"):
        with pytest.raises(ValueError, match=r"Options\(loop='checkpointed'\)"):
            jax.grad(d_trav_of)(xi, engine)
        # forward mode through the same loop works and agrees with the checkpointed reverse mode
        fwd = jax.jacfwd(d_trav_of)(xi, engine)
        assert np.isfinite(fwd)
    rev = jax.grad(
        lambda x: (
            plan(prob.start, prob.params._replace(xi=x), prob.env, Options(max_steps=300, loop="checkpointed")).e_rg
        )
    )(xi)
    np.testing.assert_allclose(rev, jax.jacfwd(d_trav_of)(xi), rtol=1e-10)


def test_loop_kinds_give_the_same_run():
    prob = load_config(CONFIGS / "e6.toml")
    runs = {}
    for loop in ("while", "scan", "checkpointed"):
        opts = Options(max_steps=1500, loop=loop, obstacle_loop="vectorized")
        runs[loop] = jax.jit(plan, static_argnames="options")(prob.start, prob.params, prob.env, opts)
    ref = runs["while"]
    assert int(ref.status) == Status.REACHED and int(ref.steps) == 1422
    for loop in ("scan", "checkpointed"):
        assert int(runs[loop].status) == int(ref.status)
        assert int(runs[loop].steps) == int(ref.steps)
        np.testing.assert_allclose(runs[loop].e_rg, ref.e_rg, rtol=1e-12)
        np.testing.assert_allclose(runs[loop].min_clearance, ref.min_clearance, rtol=1e-12)


def test_metrics_on_padded_envs_reproduce_table3(problems, metrics_fn):
    tau = Smoothing().clearance
    for name, (start, params, env) in problems.items():
        m = metrics_fn(start, params, env, OPTS)
        assert int(m.status) == Status.REACHED, name
        assert int(m.steps) == TABLE3_STEPS[name], name
        # the arrival length lies within the last move; the soft clearance is a lower bound
        c = float(params.c)
        assert float(m.d_trav) - c <= float(m.arrival_length) <= float(m.d_trav), name
        n_terms = (int(m.steps) + 1) * N_OBS
        assert float(m.min_clearance) - tau * np.log(n_terms) <= float(m.soft_clearance) <= float(m.min_clearance)
        assert 0.0 < float(m.reached_soft) < 1.0 and float(m.reach_margin) > 0.0, name


def _fd_inputs(start, params):
    """(label, params+, params-, start+, start-, 2h) for each gain and start coordinate."""
    out = []
    for k in GAINS:
        x = float(getattr(params, k))
        h = 1e-6 * max(abs(x), 1.0)
        out.append(
            (
                k,
                params._replace(**{k: jnp.asarray(x + h, F64)}),
                params._replace(**{k: jnp.asarray(x - h, F64)}),
                start,
                start,
                2 * h,
            )
        )
    for i in range(2):
        h = 1e-6 * max(abs(float(start[i])), 1.0)
        out.append((f"start[{i}]", params, params, start.at[i].add(h), start.at[i].add(-h), 2 * h))
    return out


@pytest.mark.parametrize("name", ENVS)
def test_grad_matches_central_differences(name, problems, metrics_fn, jac_fn):
    start, params, env = problems[name]
    j_params, j_start = jac_fn(params, start, env, OPTS)
    base = metrics_fn(start, params, env, OPTS)
    checked = 0
    for label, p_plus, p_minus, x_plus, x_minus, two_h in _fd_inputs(start, params):
        m_plus = metrics_fn(x_plus, p_plus, env, OPTS)
        m_minus = metrics_fn(x_minus, p_minus, env, OPTS)
        same = all(int(m.steps) == int(base.steps) and int(m.status) == int(base.status) for m in (m_plus, m_minus))
        if not same:  # the discrete run changed inside the difference step: no derivative to compare
            continue
        checked += 1
        grad = j_start[:, int(label[-2])] if label.startswith("start") else getattr(j_params, label)
        for i, metric in enumerate(METRICS):
            fd = (float(getattr(m_plus, metric)) - float(getattr(m_minus, metric))) / two_h
            g = float(grad[i])
            assert abs(g - fd) <= 1e-4 * abs(fd) + 1e-8, f"{name} d{metric}/d{label}: grad {g} fd {fd}"
    assert checked >= 7, f"{name}: only {checked} of 8 inputs kept the step count"


def test_reverse_mode_equals_forward_mode(problems, jac_fn):
    start, params, env = problems["e4"]
    fwd = jax.jit(metric_grad, static_argnames=("metric", "options"))
    opts_while = Options(max_steps=1500, loop="while", obstacle_loop="vectorized")
    v_fwd, gp_fwd, gx_fwd = fwd("arrival_length", start, params, env, opts_while)
    j_params, j_start = jac_fn(params, start, env, OPTS)
    i = METRICS.index("arrival_length")
    for k in GAINS:
        np.testing.assert_allclose(getattr(gp_fwd, k), getattr(j_params, k)[i], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(gx_fwd, j_start[i], rtol=1e-9, atol=1e-12)
    assert np.isfinite(float(v_fwd))


def test_grads_finite_for_every_outcome(problems, metrics_fn, jac_fn):
    start, params, env = problems["e1"]
    goal = env.goal
    cases = {
        Status.REACHED: (goal + jnp.asarray([0.003, 0.0], F64), params),  # inside tol: zero moves
        Status.COLLIDED: (env.obstacles[0], params),  # on the point obstacle: zero distance
        Status.TRAPPED: (start, params._replace(n_aux=jnp.asarray(1e3, F64))),  # v ~ 0: trapped (docs/reading.md)
        Status.MAX_STEPS: (start, params._replace(c=jnp.asarray(0.005, F64))),  # 1500 moves of 0.005 < 10
    }
    for want, (x0, p) in cases.items():
        m = metrics_fn(x0, p, env, OPTS)
        assert int(m.status) == want, (want, int(m.status))
        j_params, j_start = jac_fn(p, x0, env, OPTS)
        leaves = jax.tree.leaves((j_params, j_start))
        assert all(bool(jnp.all(jnp.isfinite(x))) for x in leaves), want
        assert all(np.isfinite(float(getattr(m, k))) for k in METRICS), want


def test_vmap_grad_equals_a_loop_of_grad(problems, jac_fn):
    _, params, env = problems["e4"]
    starts = jnp.asarray([[0.0, 5.0], [0.0, 4.8], [0.2, 5.3]], F64)
    jac = jax.jacrev(_metric_vector, argnums=(0, 1))
    batched = jax.jit(jax.vmap(jac, in_axes=(None, 0, None, None)), static_argnums=3)(params, starts, env, OPTS)
    for b in range(starts.shape[0]):
        g_p, g_x = jac_fn(params, starts[b], env, OPTS)
        np.testing.assert_allclose(batched[1][b], g_x, rtol=1e-10, atol=1e-13)
        for k in GAINS:
            np.testing.assert_allclose(getattr(batched[0], k)[b], getattr(g_p, k), rtol=1e-10, atol=1e-13)


def test_checkpointed_reverse_mode_memory_bound(problems):
    # the bound stated in docs/differentiable.md: the checkpointed loop keeps
    # about 2 ceil(sqrt(n)) iterations' residuals where the scan keeps n
    start, params, env = problems["e4"]
    temp = {}
    for loop in ("scan", "checkpointed"):
        opts = Options(max_steps=1500, loop=loop, obstacle_loop="vectorized")
        grad = jax.grad(lambda p, o=opts: path_metrics(start, p, env, o).arrival_length)
        temp[loop] = jax.jit(grad).lower(params).compile().memory_analysis().temp_size_in_bytes
    n = 1501
    per_iteration = temp["scan"] / n
    assert temp["checkpointed"] <= 2 * checkpoint_block(n) * per_iteration
    assert temp["checkpointed"] * 10 < temp["scan"]
