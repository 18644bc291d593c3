"""Gradients of time to goal and separation on moving and team worlds, against finite differences."""

import jax.numpy as jnp
import numpy as np
import pytest

import iapf_jax as ia
from iapf_jax.metrics import metric_grad, path_metrics, team_metric_grad, team_metrics
from iapf_jax.motion_worlds import generate_motion_world
from iapf_jax.potentials import positions_at

F64 = jnp.float64
P = ia.Params(*(jnp.asarray(x, F64) for x in ia.Params(c=0.1, tol=0.05)))


def _fd(f, name, h=1e-6):
    up, dn = (P._replace(**{name: getattr(P, name) + s * h}) for s in (1.0, -1.0))
    return float((f(up) - f(dn)) / (2 * h))


@pytest.mark.parametrize("metric", ["time_to_goal", "mean_arrival_time", "soft_separation"])
def test_team_metric_gradients_match_finite_differences(metric):
    w = generate_motion_world("swap_circle", 3, 0, 4)
    team, env = w.make_team(F64), w.env(F64)
    opts = ia.Options(method="iapf_plus", max_steps=600, trap_window=25)
    value, grad = team_metric_grad(metric, team, P, env, opts)
    m = team_metrics(team, P, env, opts)
    assert int(m.status) == ia.Status.REACHED and float(value) == float(getattr(m, metric))
    res = ia.team.plan_team(team, P, env, opts)
    assert int(m.steps) == int(res.steps)  # the same run
    if metric == "time_to_goal":  # at most the team's steps (times dt = 1), after the straight-line time
        assert w.time_lower.max() <= float(value) <= int(m.steps)
    if metric == "soft_separation":
        assert float(value) <= float(m.min_separation) + 0.02  # soft: below the least gap at the steps
    for name in ("xi", "eta", "m"):
        fd = _fd(lambda p: getattr(team_metrics(team, p, env, opts), metric), name)
        assert float(getattr(grad, name)) == pytest.approx(fd, rel=1e-5, abs=1e-9)
        assert fd != 0.0


@pytest.mark.parametrize("metric", ["arrival_time", "soft_clearance"])
def test_moving_world_metric_gradients_match_finite_differences(metric):
    w = generate_motion_world("crossing", 2027, 1)
    env, x0 = w.env(F64), jnp.asarray(w.starts[0], F64)
    opts = ia.Options(method="iapf_dynamic", max_steps=1500, loop="checkpointed")
    value, grad, _ = metric_grad(metric, x0, P, env, opts)
    m = path_metrics(x0, P, env, opts)
    assert int(m.status) == ia.Status.REACHED
    res = ia.plan(x0, P, env, ia.Options(method="iapf_dynamic", max_steps=1500, record=True))
    assert int(m.steps) == int(res.steps)
    if metric == "soft_clearance":  # among the discs where they are at each point's time: below their least
        traj = np.asarray(res.trajectory)[: int(res.steps) + 1]
        at_points = min(
            float(np.min(np.hypot(*(np.asarray(positions_at(env, F64(k))) - q).T) - w.obstacles[:, 2] - w.radii[0]))
            for k, q in enumerate(traj)
        )
        assert at_points - 0.05 <= float(value) <= at_points
    else:
        assert int(res.steps) - 1 <= float(value) <= int(res.steps)  # dt = 1: within the last move
    for name in ("xi", "eta"):
        fd = _fd(lambda p: getattr(path_metrics(x0, p, env, opts), metric), name)
        assert float(getattr(grad, name)) == pytest.approx(fd, rel=1e-5, abs=1e-9)
        assert fd != 0.0
    assert np.isfinite(float(value))
