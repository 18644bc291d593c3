"""Teams: robots that avoid each other, one status per robot and one per team, contacts never missed."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from iapf_jax import Options, Params, Status, make_env
from iapf_jax.team import Team, make_team, plan_team

F64 = jnp.float64
OPTS = Options(method="iapf_plus", max_steps=600, trap_window=25, record=True)
P = Params(c=0.1, tol=0.05)


def _swap(n=4, radius=4.0, r=0.2):
    ang = np.linspace(0.0, 2 * np.pi, n, endpoint=False) + 0.1
    starts = np.stack([5 + radius * np.cos(ang), 5 + radius * np.sin(ang)], axis=1)
    return make_team(starts, 10.0 - starts, r, dtype=F64)


def _exact_gaps(traj, radii):
    """Least gap of every two robots over every step, sampled densely (1,001 instants per step)."""
    s = np.linspace(0, 1, 1001)[:, None, None]
    least = np.inf
    for k in range(len(traj) - 1):
        pts = traj[k][None] + s * (traj[k + 1] - traj[k])[None]  # (S, R, 2)
        d = np.linalg.norm(pts[:, :, None] - pts[:, None], axis=-1) - radii[:, None] - radii[None]
        d[:, np.arange(len(radii)), np.arange(len(radii))] = np.inf
        least = min(least, d.min())
    return least


def test_a_swap_on_a_circle_reaches_without_contact():
    team = _swap()
    env = make_env([0.0, 0.0], np.zeros((0, 2)), dtype=F64)
    res = plan_team(team, P, env, OPTS)
    assert int(res.status) == Status.REACHED
    assert np.all(np.asarray(res.robots.status) == Status.REACHED)
    traj = np.asarray(res.trajectory)[: int(res.steps) + 1]
    np.testing.assert_allclose(traj[-1], np.asarray(team.goals), atol=0.05)
    gap = _exact_gaps(traj, np.asarray(team.radii))
    assert float(res.min_separation) > 0 and gap > 0
    assert float(res.min_separation) <= gap + 1e-12  # the swept separation is the least, not above


def test_robots_that_ignore_each_other_wait_instead_of_touching():
    """No repulsion (eta 0), head on: each would step into the other, so both wait; a deadlock, no contact."""
    team = make_team([[0.0, 5.0], [10.0, 5.0]], [[10.0, 5.0], [0.0, 5.0]], 0.2, dtype=F64)
    env = make_env([0.0, 0.0], np.zeros((0, 2)), dtype=F64)
    res = plan_team(team, P._replace(eta=0.0), env, OPTS)
    assert int(res.status) == Status.TRAPPED and float(res.min_separation) > 0
    traj = np.asarray(res.trajectory)[: int(res.steps) + 1]
    assert _exact_gaps(traj, np.asarray(team.radii)) > 0


def test_a_robot_that_ignores_a_moving_disc_collides_and_the_team_says_so():
    # a disc coming head-on along the robot's line: waiting does not help, the contact is counted
    env = make_env([0.0, 0.0], [[30.0, 5.0]], [0.05], velocity=[[-1.0, 0.0]], dtype=F64)
    team = make_team([[0.0, 5.0], [0.0, 8.0]], [[10.0, 5.0], [10.0, 8.0]], 0.0, env=env, dtype=F64)
    res = plan_team(team, P._replace(eta=0.0), env, OPTS)
    assert int(res.status) == Status.COLLIDED
    assert int(res.robots.status[0]) == Status.COLLIDED and float(res.robots.min_clearance[0]) <= 0
    # a disc crossing the robot's line: the robot whose move would touch it waits, and it passes
    env = make_env([0.0, 0.0], [[5.05, -45.5]], [0.05], velocity=[[0.0, 1.0]], dtype=F64)
    res = plan_team(team, P._replace(eta=0.0), env, OPTS)
    assert int(res.robots.status[0]) == Status.REACHED and float(res.robots.min_clearance[0]) > 0


def test_one_robot_team_is_the_single_robot_run_in_the_same_world():
    """One robot, static discs: the team's path is plan's (the team adds its swept disc check only)."""
    from iapf_jax import plan

    env = make_env([10.0, 5.0], [[5.0, 5.3, 0.5], [7.0, 4.0, 0.3]], dtype=F64)
    team = make_team([[0.0, 5.0]], [[10.0, 5.0]], 0.0, env=env, dtype=F64)
    res = plan_team(team, P, env, OPTS)
    one = plan(jnp.array([0.0, 5.0]), P, env, OPTS)
    assert int(res.status) == int(one.status) == Status.REACHED
    assert int(res.robots.steps[0]) == int(one.steps)
    np.testing.assert_allclose(
        np.asarray(res.trajectory)[: int(one.steps) + 1, 0],
        np.asarray(one.trajectory)[: int(one.steps) + 1],
        atol=1e-12,
    )


def test_teams_vmap_over_gains():
    team = _swap(n=3)
    env = make_env([0.0, 0.0], [[5.0, 5.0, 0.3]], dtype=F64)
    xis = jnp.array([0.3, 0.5, 0.8])
    opts = Options(method="iapf_plus", max_steps=600, trap_window=25)
    batched = jax.vmap(lambda xi: plan_team(team, P._replace(xi=xi), env, opts))(xis)
    for i in range(3):
        one = plan_team(team, P._replace(xi=xis[i]), env, opts)
        assert int(batched.status[i]) == int(one.status) and int(batched.steps[i]) == int(one.steps)


def test_moving_discs_and_a_team():
    env = make_env([0.0, 0.0], [[5.0, -2.0]], [0.5], velocity=[[0.0, 0.1]], dtype=F64)
    team = make_team([[0.0, 4.0], [0.0, 6.0]], [[10.0, 4.0], [10.0, 6.0]], 0.2, env=env, dtype=F64)
    res = plan_team(team, P, env, OPTS)
    assert int(res.status) == Status.REACHED and np.all(np.asarray(res.robots.min_clearance) > 0)


def test_bad_teams_are_refused():
    with pytest.raises(ValueError, match="overlap"):
        make_team([[0.0, 0.0], [0.1, 0.0]], [[5.0, 5.0], [6.0, 6.0]], 0.1)
    with pytest.raises(ValueError, match="R >= 1"):
        make_team(np.zeros((0, 2)), np.zeros((0, 2)))
    with pytest.raises(ValueError, match="finite"):
        make_team([[np.nan, 0.0]], [[1.0, 1.0]])
    with pytest.raises(ValueError, match="inside obstacle 0"):
        make_team([[5.0, 5.0]], [[1.0, 1.0]], 0.1, env=make_env([1.0, 1.0], [[5.2, 5.0, 0.2]]))
    with pytest.raises(ValueError, match="must be a Team"):
        plan_team((np.zeros((1, 2)),), P, make_env([1.0, 1.0]), OPTS)
    assert isinstance(make_team([[0.0, 0.0]], [[1.0, 1.0]]), Team)
