"""The shortest-path bounds (geometry extra): exact cases, infeasible worlds, and properties on random worlds."""

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("shapely")
pytest.importorskip("networkx")

from iapf_jax.collision import path_clearance, polyline_length  # noqa: E402
from iapf_jax.io.suite import read_suite, write_suite  # noqa: E402
from iapf_jax.layout import make_env  # noqa: E402
from iapf_jax.shortest import shortest_path  # noqa: E402
from iapf_jax.worlds import World, generate  # noqa: E402


def _around_one_disc(d: float, r: float) -> float:
    """Exact shortest path from (0, 0) to (2d, 0) around a disc of radius r at (d, 0): two tangents and an arc."""
    return 2 * np.sqrt(d * d - r * r) + r * (np.pi - 2 * np.arccos(r / d))


@pytest.mark.parametrize("sides", [16, 32, 64])
@pytest.mark.parametrize("r", [0.3, 1.0, 2.5])
def test_one_disc_is_bracketed_within_the_polygon_gap(sides, r):
    sp = shortest_path([0.0, 0.0], [10.0, 0.0], [[5.0, 0.0, r]], sides=sides)
    exact = _around_one_disc(5.0, r)
    assert sp.lower <= exact <= sp.upper
    assert sp.upper / sp.lower - 1 <= 1 / np.cos(np.pi / sides) - 1
    assert sp.feasible == "feasible"
    assert sp.path[0].tolist() == [0.0, 0.0] and sp.path[-1].tolist() == [10.0, 0.0]
    assert float(polyline_length(jnp.asarray(sp.path), len(sp.path))) == pytest.approx(sp.upper, rel=1e-12)


def test_the_robot_radius_inflates_and_a_point_obstacle_blocks_only_a_robot():
    free = shortest_path([0.0, 0.0], [10.0, 0.0], [[5.0, 0.0, 0.0]])
    assert free.lower == free.upper == 10.0
    robot = shortest_path([0.0, 0.0], [10.0, 0.0], [[5.0, 0.0, 0.0]], robot_radius=1.0)
    assert robot.lower <= _around_one_disc(5.0, 1.0) <= robot.upper


def test_no_obstacles_and_a_clear_line_give_the_straight_distance():
    assert shortest_path([0.0, 1.0], [3.0, 5.0], np.empty((0, 3))).upper == 5.0
    sp = shortest_path([0.0, 0.0], [10.0, 0.0], [[5.0, 3.0, 1.0]])
    assert sp.lower == sp.upper == 10.0


def test_a_goal_walled_in_is_infeasible_and_the_suite_keeps_it(tmp_path):
    ring = [[10.0 + 1.5 * np.cos(a), 5.0 + 1.5 * np.sin(a), 0.4] for a in np.linspace(0, 2 * np.pi, 16, endpoint=False)]
    sp = shortest_path([0.0, 5.0], [10.0, 5.0], ring)
    assert sp.feasible == "infeasible" and sp.lower == sp.upper == np.inf and len(sp.path) == 0
    w = World("ring", "custom", 0, 0, np.array([0.0, 5.0]), np.array([10.0, 5.0]), np.array(ring), 0.0)
    write_suite([w, *generate("clutter_low", 1, 0)], tmp_path / "s")
    worlds, cols = read_suite(tmp_path / "s")
    assert len(worlds) == 2 and cols["feasible"].tolist() == ["infeasible", "feasible"]
    assert np.isinf(cols["shortest_lower"][0])


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_random_worlds_bounds_are_ordered_and_the_path_is_collision_free(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 12))
    obs = np.concatenate([rng.uniform([1, 0], [9, 10], (n, 2)), rng.uniform(0.1, 0.8, (n, 1))], axis=1)
    start, goal = np.array([0.0, rng.uniform(2, 8)]), np.array([10.0, rng.uniform(2, 8)])
    clear = [np.min(np.hypot(*(obs[:, :2] - p).T) - obs[:, 2]) > 0.05 for p in (start, goal)]
    if not all(clear):
        return
    sp = shortest_path(start, goal, obs, sides=16)
    straight = float(np.hypot(*(goal - start)))
    assert straight - 1e-9 <= sp.lower <= sp.upper
    if sp.feasible == "feasible":
        env = make_env(goal, obs, dtype=jnp.float64)
        # the upper path touches the discs at most (clearance 0 up to rounding), never enters one
        assert float(path_clearance(jnp.asarray(sp.path), len(sp.path), env)) >= -1e-9
        assert sp.upper / sp.lower - 1 <= 1 / np.cos(np.pi / 16) - 1 + 1e-12
