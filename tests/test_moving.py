"""Moving obstacles: where the discs are at a time, the exact swept clearance, a run among them (one engine
as the others), and configs with [[env.moving]] checked key by key."""

import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from iapf_jax import Options, Params, Status, make_env, plan, plan_batch, stack_envs
from iapf_jax.io.config import ConfigError, load_config
from iapf_jax.potentials import positions_at, swept_clearance, velocities_at
from iapf_jax.types import Env


def ia_env(obstacles, times, waypoints):
    """An Env of waypoint discs built directly (to ask where they are at t = 0 before make_env checks it)."""
    return Env(
        goal=jnp.zeros(2, F64),
        obstacles=jnp.asarray(obstacles, F64),
        obstacle_radius=jnp.zeros(len(obstacles), F64),
        robot_radius=jnp.zeros((), F64),
        times=jnp.asarray(times, F64),
        waypoints=jnp.asarray(waypoints, F64),
    )


plan_jit = jax.jit(plan, static_argnames="options")
F64 = jnp.float64


def _crossing(vy=0.1, **kw):
    """A disc crossing the start-goal line at x = 5 at t = 50 (the time a robot at c = 0.1 gets there)."""
    return make_env([10.0, 5.0], [[5.0, 0.0]], [0.5], velocity=[[0.0, vy]], dtype=F64, **kw)


def test_positions_and_velocities_at_a_time():
    env = make_env(
        [10.0, 5.0],
        [[1.0, 1.0], [5.0, 8.0]],
        [0.2, 0.5],
        velocity=[[0.5, 0.0], [0.0, 0.0]],
        times=[[0.0, 1.0, 2.0], [0.0, 40.0, 80.0]],
        waypoints=[[[1.0, 1.0]] * 3, [[5.0, 8.0], [5.0, 2.0], [5.0, 8.0]]],
        dtype=F64,
    )
    for t, want in (
        (0.0, [[1.0, 1.0], [5.0, 8.0]]),
        (20.0, [[11.0, 1.0], [5.0, 5.0]]),
        (100.0, [[51.0, 1.0], [5.0, 8.0]]),
    ):
        np.testing.assert_allclose(np.asarray(positions_at(env, F64(t))), want, atol=1e-12)
    np.testing.assert_allclose(np.asarray(velocities_at(env, F64(20.0))), [[0.5, 0.0], [0.0, -0.15]], atol=1e-12)
    np.testing.assert_allclose(np.asarray(velocities_at(env, F64(60.0))), [[0.5, 0.0], [0.0, 0.15]], atol=1e-12)
    np.testing.assert_allclose(np.asarray(velocities_at(env, F64(90.0))), [[0.5, 0.0], [0.0, 0.0]], atol=1e-12)
    assert env.moving and not make_env([1.0, 1.0], [[0.0, 0.0]], dtype=F64).moving


@settings(max_examples=40, deadline=None)
@given(
    pts=st.lists(st.floats(-3, 3, allow_nan=False), min_size=8, max_size=8),
    r=st.floats(0.0, 1.0),
)
def test_swept_clearance_is_the_least_distance_over_the_step(pts, r):
    """Against 4,001 instants of the same relative motion: never above it, and within its sampling error."""
    x0, y0, x1, y1, ox, oy, vx, vy = pts
    env = make_env([9.0, 9.0], [[ox, oy]], [r], velocity=[[vx, vy]], dtype=F64)
    got = float(swept_clearance(F64(x0), F64(y0), F64(x1), F64(y1), env, F64(0.0), F64(1.0)))
    s = np.linspace(0.0, 1.0, 4001)
    rel = np.stack([x0 + s * (x1 - x0) - (ox + s * vx), y0 + s * (y1 - y0) - (oy + s * vy)])
    sampled = np.hypot(*rel).min() - r
    span = np.hypot(x1 - x0 - vx, y1 - y0 - vy)
    assert got <= sampled + 1e-12 and got >= sampled - span / 4000 - 1e-12


def test_a_robot_that_ignores_a_crossing_disc_collides_and_one_that_sees_it_does_not():
    start = jnp.array([0.0, 5.0])
    blind = plan_jit(start, Params(eta=0.0, c=0.1), _crossing(), Options(max_steps=400))
    assert int(blind.status) == Status.COLLIDED and float(blind.min_clearance) < 0
    for method in ("iapf_plus", "iapf_dynamic"):
        res = plan_jit(start, Params(c=0.1), _crossing(), Options(method=method, max_steps=400))
        assert int(res.status) == Status.REACHED and float(res.min_clearance) > 0, method


def test_a_collision_between_points_is_seen():
    """A fast disc passes between two visited points (never near one of them): the swept test catches it."""
    env = make_env([10.0, 5.0], [[5.05, -45.5]], [0.05], velocity=[[0.0, 1.0]], dtype=F64)
    res = plan_jit(jnp.array([0.0, 5.0]), Params(eta=0.0, c=0.1), env, Options(max_steps=400, record=True))
    pts = np.asarray(res.trajectory)[: int(res.steps) + 1]
    at = np.asarray(jax.vmap(lambda t: positions_at(env, t))(jnp.arange(len(pts), dtype=F64)))[:, 0]
    assert np.all(np.hypot(*(pts - at).T) - 0.05 > 0)  # every visited point is clear of the disc ...
    assert int(res.status) == Status.COLLIDED  # ... the move between two of them is not


def test_no_arrival_through_a_disc():
    """A disc crosses the last move into the goal: COLLIDED, not REACHED."""
    env = make_env([1.0, 0.0], [[0.95, -9.5]], [0.01], velocity=[[0.0, 1.0]], dtype=F64)
    res = plan_jit(jnp.array([0.0, 0.0]), Params(eta=0.0, c=0.1, tol=0.06), env, Options(max_steps=50))
    assert int(res.status) == Status.COLLIDED


def test_pool_vmap_and_plan_agree_bit_for_bit():
    b = 12
    envs = [_crossing(vy=0.05 + 0.01 * i) for i in range(b)]
    env = stack_envs(envs)
    starts = jnp.stack([jnp.array([0.0, y]) for y in np.linspace(3.0, 7.0, b)])
    opts = Options(method="iapf_plus", max_steps=300, trap_window=25)
    p = Params(c=0.1)
    pool = plan_batch(starts, p, env, opts, lanes=4, segment=16)
    vm = plan_batch(starts, p, env, opts, engine="vmap")
    for f in ("status", "steps", "d_trav", "min_clearance", "final"):
        np.testing.assert_array_equal(np.asarray(getattr(pool, f)), np.asarray(getattr(vm, f)), err_msg=f)
    one = plan_jit(starts[5], p, envs[5], opts)
    assert int(one.steps) == int(pool.steps[5]) and float(one.d_trav) == float(pool.d_trav[5])


def test_forward_mode_through_a_moving_world():
    env = _crossing()

    def f(xi):
        return plan(jnp.array([0.0, 5.0]), Params(xi=xi, c=0.1), env, Options(method="iapf_plus", max_steps=300)).e_rg

    val, tangent = jax.jvp(f, (F64(0.5),), (F64(1.0),))
    assert np.isfinite(float(val)) and np.isfinite(float(tangent))


def test_bad_motion_is_refused_in_make_env():
    with pytest.raises(ValueError, match="strictly increasing"):
        make_env([1.0, 1.0], [[0.0, 0.0]], times=[[0.0, 2.0, 1.0]], waypoints=[[[0, 0], [1, 0], [2, 0]]])
    with pytest.raises(ValueError, match="velocity must be finite"):
        make_env([1.0, 1.0], [[0.0, 0.0]], velocity=[[np.nan, 0.0]])
    with pytest.raises(ValueError, match="dt must be > 0"):
        make_env([1.0, 1.0], [[0.0, 0.0]], velocity=[[0.0, 0.0]], dt=0.0)
    with pytest.raises(ValueError, match="dt is the time step"):
        make_env([1.0, 1.0], [[0.0, 0.0]], dt=1.0)
    with pytest.raises(ValueError, match="waypoints put the discs"):
        make_env([1.0, 1.0], [[3.0, 0.0]], times=[[0.0, 1.0]], waypoints=[[[0, 0], [1, 0]]])


CONFIG = """
[env]
start = [0.0, 5.0]
goal = [10.0, 5.0]
obstacles = [[3.0, 7.0, 0.4]]
{moving}
[params]
xi = 0.5
eta = 0.5
r = 4.0
m = 6.0
n_aux = 3.0
c = 0.1
tol = 0.1
max_steps = 500
{params}
"""
GOOD = """
[[env.moving]]
position = [5.0, 0.0]
radius = 0.5
velocity = [0.0, 0.1]

[[env.moving]]
position = [7.0, 8.0]
radius = 0.4
times = [10.0, 50.0]
waypoints = [[7.0, 2.0], [7.0, 8.0]]
"""


def _write(tmp_path, moving=GOOD, params="dt = 2.0"):
    path = tmp_path / "w.toml"
    path.write_text(textwrap.dedent(CONFIG.format(moving=moving, params=params)))
    return path


def test_config_with_moving_discs(tmp_path):
    prob = load_config(_write(tmp_path), dtype=F64)
    env = prob.env
    assert env.moving and float(env.dt) == 2.0 and env.obstacles.shape == (3, 2)
    np.testing.assert_allclose(np.asarray(positions_at(env, F64(10.0))), [[3.0, 7.0], [5.0, 1.0], [7.0, 2.0]])
    np.testing.assert_allclose(np.asarray(positions_at(env, F64(99.0))), [[3.0, 7.0], [5.0, 9.9], [7.0, 8.0]])
    res = plan_jit(prob.start, prob.params, env, Options(method="iapf_plus", max_steps=prob.max_steps))
    assert int(res.status) == Status.REACHED and float(res.min_clearance) > 0
    static = load_config(_write(tmp_path, moving="", params=""), dtype=F64).env
    assert not static.moving and static.velocity is None and static.dt is None


@pytest.mark.parametrize(
    "moving, params, key",
    [
        ("[[env.moving]]\nposition = [5.0, 0.0]\nvelocity = [0.0, nan]\n", "", "env.moving[0].velocity[1]"),
        ("[[env.moving]]\nposition = [5.0, 0.0]\n", "", "env.moving[0]: give either"),
        (
            "[[env.moving]]\nposition = [5.0, 0.0]\nvelocity = [0.0, 1.0]\ntimes = [1.0]\nwaypoints = [[1.0, 1.0]]\n",
            "",
            "env.moving[0]: give either",
        ),
        ("[[env.moving]]\nposition = [5.0, 0.0]\ntimes = [2.0, 1.0]\nwaypoints = [[1, 1], [2, 2]]\n", "", "times[1]"),
        ("[[env.moving]]\nposition = [5.0, 0.0]\ntimes = [1.0, 2.0]\nwaypoints = [[1, 1]]\n", "", "waypoints"),
        ("[[env.moving]]\nposition = [5.0, 0.0]\nvelocity = [0.0, 1.0]\nspeed = 2\n", "", "speed: unknown key"),
        ("[[env.moving]]\nposition = [0.2, 5.0]\nradius = 0.5\nvelocity = [0.0, 1.0]\n", "", "env.start"),
        ("[[env.moving]]\nposition = [5.0, 0.0]\nvelocity = [0.0, 1.0]\n", "dt = -1.0", "params.dt"),
        ("", "dt = 1.0", "params.dt"),
    ],
)
def test_config_errors_name_the_key(tmp_path, moving, params, key):
    with pytest.raises(ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
        load_config(_write(tmp_path, moving, params), dtype=F64)


def test_iapf_run_plans_a_moving_world_and_best_refuses_it(tmp_path, capsys):
    from iapf_jax import cli

    path = _write(tmp_path)
    assert cli.main(["run", str(path), "--method", "iapf_dynamic", "--json"]) == 0
    out = capsys.readouterr().out
    assert '"status": "reached"' in out and '"method": "iapf_dynamic"' in out
    assert cli.main(["run", str(path), "--planner", "best"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "moving discs" in err[0] and str(path) in err[0]


def test_a_moving_config_round_trips_through_dump_config(tmp_path):
    from iapf_jax.io.config import dump_config

    prob = load_config(_write(tmp_path), dtype=F64)
    again_path = tmp_path / "again.toml"
    again_path.write_text(dump_config(prob))
    again = load_config(again_path, dtype=F64)
    for t in (0.0, 10.0, 33.3, 70.0):
        a = np.asarray(positions_at(prob.env, F64(t)))
        b = np.asarray(positions_at(again.env, F64(t)))
        np.testing.assert_allclose(b[np.lexsort(b.T)], a[np.lexsort(a.T)], atol=1e-12)
    assert float(again.env.dt) == float(prob.env.dt)


def test_a_disc_that_turns_inside_a_step_is_checked_along_its_bent_path():
    """Out and back within one step (waypoint times inside it): the chord would stand still, the disc does not."""
    env = make_env(
        [9.0, 9.0],
        [[0.5, 2.0]],
        [0.1],
        times=[[0.0, 0.5, 1.0]],
        waypoints=[[[0.5, 2.0], [0.5, 0.0], [0.5, 2.0]]],
        dtype=F64,
    )
    got = float(swept_clearance(F64(0.0), F64(0.0), F64(1.0), F64(0.0), env, F64(0.0), F64(1.0)))
    assert got == pytest.approx(-0.1, abs=1e-12)


@settings(max_examples=30, deadline=None)
@given(
    pts=st.lists(st.floats(-3, 3, allow_nan=False), min_size=10, max_size=10),
    cuts=st.lists(st.floats(-0.5, 1.5, allow_nan=False), min_size=3, max_size=3, unique=True),
)
def test_swept_clearance_with_waypoints_against_sampling(pts, cuts):
    x0, y0, x1, y1, *w = pts
    times = sorted(cuts)
    if min(np.diff(times)) < 1e-3:
        return
    wp = np.reshape(w[:6], (1, 3, 2))
    probe = ia_env(jnp.asarray(wp[:, 0]), [times], wp)
    first = np.asarray(positions_at(probe, F64(0.0)))
    env = make_env([9.0, 9.0], first, [0.2], times=[times], waypoints=wp, dtype=F64)
    got = float(swept_clearance(F64(x0), F64(y0), F64(x1), F64(y1), env, F64(0.0), F64(1.0)))
    s = np.linspace(0.0, 1.0, 4001)
    disc = np.asarray(jax.vmap(lambda t: positions_at(env, t))(jnp.asarray(s)))[:, 0]
    robot = np.stack([x0 + s * (x1 - x0), y0 + s * (y1 - y0)], 1)
    sampled = np.hypot(*(robot - disc).T).min() - 0.2
    assert got <= sampled + 1e-9
    speed = np.abs(np.diff(disc, axis=0)).sum(1).max() * 4000 + np.hypot(x1 - x0, y1 - y0)
    assert got >= sampled - speed / 4000 - 1e-9


def test_layout_refuses_what_it_cannot_stack_or_evaluate(tmp_path):
    from iapf_jax.io.config import dump_config
    from iapf_jax.planner import force_terms

    moving, static = _crossing(), make_env([10.0, 5.0], [[5.0, 0.0]], [0.5], dtype=F64)
    with pytest.raises(ValueError, match="all be static or all move"):
        stack_envs([moving, static])
    with pytest.raises(ValueError, match="a static world"):
        force_terms(jnp.array([1.0, 5.0]), Params(), moving)
    still = "[[env.moving]]\nposition = [5.0, 0.0]\nradius = 0.5\nvelocity = [0.0, 0.0]\n"
    prob = load_config(_write(tmp_path, still, "dt = 1.0"), dtype=F64)
    again = tmp_path / "again.toml"
    again.write_text(dump_config(prob))  # a disc that does not move: a static world, no dt
    assert not load_config(again, dtype=F64).env.moving
