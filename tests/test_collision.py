"""Exact segment-disc checks: against dense sampling, the case point checks miss, masks, jit and vmap."""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from iapf_jax.collision import path_clearance, path_is_clear, polyline_length, segment_clearances, segments_clear
from iapf_jax.layout import make_env, pad_env


def _dense(points, env, n=2001):
    """Least clearance over n samples per segment (an upper bound of the exact one)."""
    t = np.linspace(0, 1, n)[:, None]
    c = np.asarray(env.obstacles)
    r = np.asarray(env.obstacle_radius) + float(env.robot_radius)
    best = np.inf
    for a, b in zip(points[:-1], points[1:]):
        q = a + t * (b - a)
        best = min(best, np.min(np.hypot(q[:, None, 0] - c[:, 0], q[:, None, 1] - c[:, 1]) - r))
    return best


def test_a_step_across_a_disc_edge_collides_though_both_points_are_clear():
    env = make_env([10.0, 0.0], [[5.0, 0.0, 0.2]], dtype=jnp.float64)
    a, b = jnp.array([4.7, 0.15]), jnp.array([5.3, 0.15])  # both 0.3 from the centre, the chord 0.15
    points_clear = min(float(jnp.hypot(*(p - env.obstacles[0])) - 0.2) for p in (a, b))
    assert points_clear > 0
    assert float(segment_clearances(a, b, env)[0]) == np.float64(0.15 - 0.2)
    assert float(path_clearance(jnp.stack([a, b]), 2, env)) < 0


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_exact_clearance_matches_dense_sampling(seed):
    rng = np.random.default_rng(seed)
    env = make_env([10.0, 5.0], rng.uniform(0, 10, (5, 2)), rng.uniform(0, 1, 5), rng.uniform(0, 0.3), jnp.float64)
    pts = rng.uniform(0, 10, (6, 2))
    exact = float(path_clearance(jnp.asarray(pts), 6, env))
    dense = _dense(pts, env)
    seg = max(np.hypot(*np.diff(pts, axis=0).T))
    assert exact <= dense + 1e-12
    assert dense - exact <= seg / 2000 + 1e-12  # sampling misses at most half a sample spacing


def test_count_masks_and_padding():
    env = make_env([10.0, 5.0], [[5.0, 5.0, 1.0]], dtype=jnp.float64)
    pts = jnp.array([[0.0, 7.0], [10.0, 7.0], [5.0, 5.0], [0.0, 0.0]])  # the third point is on the disc
    assert float(path_clearance(pts, 2, env)) == 1.0
    assert float(path_clearance(pts, 3, env)) == -1.0
    assert float(path_clearance(pts, 1, env)) == float(np.hypot(5, 2) - 1)  # one point: measured as a point
    assert float(path_clearance(pts[:1], 1, env)) == float(np.hypot(5, 2) - 1)
    padded = pad_env(env, 4)
    assert float(path_clearance(pts, 3, padded)) == -1.0
    none = pad_env(make_env([10.0, 5.0], dtype=jnp.float64), 2)
    assert float(path_clearance(pts, 4, none)) == np.inf
    assert float(polyline_length(pts, 3)) == 10.0 + float(np.hypot(5, 2))
    assert float(polyline_length(pts, 1)) == 0.0


def test_jit_equals_eager_and_vmap_equals_the_loop():
    rng = np.random.default_rng(3)
    env = pad_env(make_env([10.0, 5.0], rng.uniform(0, 10, (4, 2)), rng.uniform(0, 1, 4), dtype=jnp.float64), 6)
    paths = jnp.asarray(rng.uniform(0, 10, (5, 7, 2)))
    counts = jnp.array([1, 2, 4, 7, 7])
    loop = [float(path_clearance(p, c, env)) for p, c in zip(paths, counts)]
    jitted = [float(jax.jit(path_clearance)(p, c, env)) for p, c in zip(paths, counts)]
    mapped = jax.vmap(path_clearance, in_axes=(0, 0, None))(paths, counts, env)
    assert loop == jitted == np.asarray(mapped).tolist()


_clear_jit = jax.jit(segments_clear)
_clearances_jit = jax.jit(jax.vmap(lambda a, b, env: jnp.min(segment_clearances(a, b, env)), in_axes=(0, 0, None)))
_path_is_clear_jit = jax.jit(path_is_clear)
_path_clearance_jit = jax.jit(path_clearance)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10**6), st.sampled_from([0.0, 1e-3, 0.05, -1e-3, -0.5]))
def test_the_squared_test_agrees_with_the_clearances(seed, margin):
    """segments_clear / path_is_clear (squared distances) against segment_clearances / path_clearance > margin.

    The two differ only by rounding at the threshold; a test segment is never that close to it by chance.
    Every world is padded to 16 obstacles (one compiled shape).
    """
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 12))
    obs = np.c_[rng.uniform(0, 10, (n, 2)), rng.uniform(0, 1.5, n) * (rng.uniform(size=n) > 0.3)]  # some points
    robot = float(rng.uniform(0, 0.3)) * (seed % 2)  # a point robot in half the cases
    env = pad_env(make_env([10.0, 10.0], obs, robot_radius=robot, dtype=jnp.float64), 16)
    a, b = rng.uniform(-1, 11, (64, 2)), rng.uniform(-1, 11, (64, 2))
    b[:8] = a[:8]  # points, as a stopped path's last segments are
    m = jnp.float64(margin)
    clear = np.asarray(_clear_jit(jnp.asarray(a), jnp.asarray(b), env, m))
    np.testing.assert_array_equal(clear, np.asarray(_clearances_jit(jnp.asarray(a), jnp.asarray(b), env)) > margin)
    pts = jnp.asarray(np.cumsum(rng.normal(0, 0.7, (20, 2)), axis=0) + 5.0)
    for count in (1, 2, 7, 20):
        c = jnp.int32(count)
        assert bool(_path_is_clear_jit(pts, c, env, m)) == bool(_path_clearance_jit(pts, c, env) > margin)


def test_near_share_is_the_exact_length_within_the_distance():
    from iapf_jax.collision import host_near_share

    env = make_env([10.0, 0.0], [[5.0, 0.5, 0.2]], robot_radius=0.1)  # grown by 0.1: radius 0.4 at (5, 0.5)
    path = np.array([[0.0, 0.0], [10.0, 0.0]])
    # the line y = 0 meets the circle of radius 0.4 round (5, 0.5)? 0.5 > 0.4: never
    assert host_near_share(path, env, 0.1) == 0.0
    # within 0.3: radius 0.6, a chord of 2 sqrt(0.36 - 0.25) on a line of length 10
    np.testing.assert_allclose(host_near_share(path, env, 0.3), 2 * np.sqrt(0.11) / 10, rtol=1e-12)
    # cut in two segments at the disc's x, and overlapping discs counted once
    two = make_env([10.0, 0.0], [[5.0, 0.5, 0.2], [5.0, 0.5, 0.2]], robot_radius=0.1)
    split = np.array([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0]])
    np.testing.assert_allclose(host_near_share(split, two, 0.3), 2 * np.sqrt(0.11) / 10, rtol=1e-12)
    assert host_near_share(path[:1], env) == 0.0


def test_turning_sums_the_heading_changes():
    from iapf_jax.collision import host_turning

    assert host_turning([[0, 0], [1, 0], [2, 0]]) == 0.0
    np.testing.assert_allclose(host_turning([[0, 0], [1, 0], [1, 1], [0, 1]]), np.pi)  # two left turns
    np.testing.assert_allclose(host_turning([[0, 0], [1, 0], [1, 1], [2, 1]]), np.pi)  # left, then right
    np.testing.assert_allclose(host_turning([[0, 0], [1, 0], [1, 0], [1, 1]]), np.pi / 2)  # a repeated point
    np.testing.assert_allclose(host_turning([[0, 0], [1, 0], [0, 0.0001]]), np.pi, rtol=1e-3)  # back: ~pi
