"""The coarse guide: a grid path among the inflated discs, pulled taut and clear by the margin; the field
led along it; `--planner best`'s guide pass where the plain portfolio fails."""

import jax.numpy as jnp
import numpy as np
import pytest

import iapf_jax as ia
from iapf_jax.collision import host_clearance
from iapf_jax.guide import coarse_guide, segments_clear_np
from iapf_jax.portfolio import PortfolioOptions
from iapf_jax.portfolio.guided import GUIDE, LED, plan_guided
from iapf_jax.worlds import generate_world

F64 = jnp.float64


def _exact_clearance(points, discs, robot):
    a, b = points[:-1], points[1:]
    d = (b - a)[:, None]
    w = discs[None, :, :2] - a[:, None]
    t = np.clip(np.sum(w * d, -1) / np.maximum(np.sum(d * d, -1), 1e-300), 0, 1)
    return float((np.linalg.norm(w - t[..., None] * d, axis=-1) - discs[None, :, 2] - robot).min())


@pytest.mark.parametrize("family", ["maze", "rooms", "detour"])
def test_a_guide_runs_from_start_to_goal_clear_by_the_margin_and_not_below_the_shortest(family):
    w = generate_world(family, 2026, 1)
    g = coarse_guide(w.start, w.goal, w.obstacles, w.robot_radius, margin=0.1)
    assert g is not None
    np.testing.assert_array_equal(g.corners[0], w.start)
    np.testing.assert_array_equal(g.corners[-1], w.goal)
    assert _exact_clearance(g.corners, w.obstacles, w.robot_radius) > 0.1
    assert g.length == pytest.approx(float(np.sum(np.linalg.norm(np.diff(g.corners, axis=0), axis=1))))
    assert g.length <= g.grid_length + 1e-9  # pulled taut: never longer than the cells' way
    pytest.importorskip("shapely")
    from iapf_jax.shortest import shortest_path

    assert g.length >= shortest_path(w.start, w.goal, w.obstacles, w.robot_radius, sides=16).lower


def test_no_guide_where_the_goal_is_walled_in():
    ang = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    ring = np.stack([5 + 1.5 * np.cos(ang), 5 + 1.5 * np.sin(ang), np.full(40, 0.2)], 1)
    assert coarse_guide([1.0, 1.0], [5.0, 5.0], ring) is None
    assert coarse_guide([1.0, 1.0], [5.0, 5.0], ring[5:]) is not None  # a door: a way
    with pytest.raises(ValueError, match="cells"):
        coarse_guide([1.0, 1.0], [5.0, 5.0], ring, cells=4)


def test_the_host_segment_test_is_the_exact_clearance():
    rng = np.random.default_rng(0)
    discs = np.concatenate([rng.uniform(0, 10, (30, 2)), rng.uniform(0.1, 0.5, (30, 1))], 1)
    a, b = rng.uniform(0, 10, (200, 2)), rng.uniform(0, 10, (200, 2))
    clear = np.array([_exact_clearance(np.stack([p, q]), discs, 0.05) > 0.1 for p, q in zip(a, b)])
    np.testing.assert_array_equal(segments_clear_np(a, b, discs, 0.05, 0.1), clear)


def test_the_field_led_along_its_guide_reaches_what_the_portfolio_does_not():
    """detour-s2026-00002: the start in a cup opening away from the goal; the portfolio's runs are trapped,
    the guided pass finds a path, every segment more than the margin from every disc."""
    ws = [generate_world("detour", 2026, 2), generate_world("maze", 2026, 1)]
    env = ia.stack_envs([w.env(F64) for w in ws])
    starts = jnp.asarray(np.stack([w.start for w in ws]), F64)
    plain = ia.plan_portfolio(starts, env)
    guided = ia.plan_portfolio(starts, env, settings=PortfolioOptions(guide=True))
    assert not np.any(plain.status == ia.Status.REACHED)
    assert np.all(guided.status == ia.Status.REACHED) and np.all(np.isin(guided.winner, [LED, GUIDE]))
    for i, w in enumerate(ws):
        path = guided.points[i, : guided.n_points[i]]
        np.testing.assert_allclose(path[0], w.start)
        assert np.linalg.norm(path[-1] - w.goal) <= 0.01 + 1e-9
        assert _exact_clearance(path, w.obstacles, w.robot_radius) > PortfolioOptions().margin
    np.testing.assert_allclose(guided.clearance, host_clearance(guided.points, guided.n_points, env))
    # the field alone along the guides: the detour reached (in the maze, here, its run touched a wall and the
    # guide's own path answered above); a reached path is clear by the margin, an unreached one has no path
    gs = [coarse_guide(w.start, w.goal, w.obstacles, w.robot_radius, 0.1) for w in ws]
    led = plan_guided(np.asarray(starts), env, gs, 0.01, 0.1)
    assert led.status[0] == ia.Status.REACHED and led.steps[0] > 0
    for i, w in enumerate(ws):
        if led.status[i] == ia.Status.REACHED:
            path = led.points[i, : led.n_points[i]]
            assert _exact_clearance(path, w.obstacles, 0.0) > 0.1 and led.length[i] >= 0.99 * gs[i].length
        else:
            assert not np.isfinite(led.length[i]) and led.n_points[i] == 0
    with pytest.raises(ValueError, match="2 guides for 1 worlds"):
        plan_guided(np.asarray(starts)[:1], env, gs, 0.01, 0.1)


def test_guide_settings_are_checked():
    with pytest.raises(ValueError, match="guide must be True or False"):
        PortfolioOptions(guide=1)
    with pytest.raises(ValueError, match="guide_long"):
        PortfolioOptions(guide_long=0.5)


def test_iapf_run_best_uses_the_guide_and_no_guide_switches_it_off(tmp_path, capsys):
    import json

    from iapf_jax import cli
    from iapf_jax.io.suite import default_problem_settings, world_toml

    w = generate_world("detour", 2026, 2)
    params, max_steps = default_problem_settings()
    path = tmp_path / "detour.toml"
    path.write_text(world_toml(w, params._replace(tol=0.01), max_steps, None, 32))
    args = ["run", str(path), "--planner", "best", "--precision", "float64", "--json"]
    assert cli.main(args) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["status"] == "reached" and row["guide"] in ("field", "polyline") and row["min_clearance"] > 0.1
    assert cli.main(args + ["--no-guide"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["status"] != "reached" and row["guide"] is None
    assert cli.main(["run", str(path), "--no-guide"]) == 2
    assert "--no-guide: goes with --planner best" in capsys.readouterr().err
