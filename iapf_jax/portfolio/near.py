"""Each path's near obstacles: the discs that can touch a shortcut of it, the rest left out of its tests."""

from __future__ import annotations

import numpy as np

from ..layout import broadcast_per_run

__all__ = ["near_obstacles"]


def near_obstacles(paths: np.ndarray, env, margin: float):
    """(each path's world with its near obstacles first, their count (P,)): an :class:`~iapf_jax.types.Env` of NumPy
    fields with a leading P axis, whose mask keeps only the obstacles whose disc, inflated by the robot radius
    and ``margin``, reaches the bounding box of the path ``paths[p]`` ((P, T, 2)).

    Every point a shortcut of a path visits (its points, and points along the segments between them) lies
    in the bounding box of the path, so a disc farther than its inflated radius from the box passes every
    segment test of :func:`~iapf_jax.collision.segments_clear`: leaving it out changes no test. The radius
    is taken larger, by 1e-6 of itself, 1e-9, and 64 units in the last place of the run's dtype at the
    scale of the coordinates, so that rounding near the threshold keeps an obstacle rather than drops it
    (float64: the same result bit for bit, tested).
    """
    p = paths.shape[0]
    env = broadcast_per_run(env, p)
    obstacles = env.obstacles
    n = obstacles.shape[1]
    radius = np.broadcast_to(env.obstacle_radius, (p, n))
    robot = np.broadcast_to(env.robot_radius, (p,))
    mask = np.ones((p, n), bool) if env.obstacle_mask is None else np.broadcast_to(env.obstacle_mask, (p, n))
    # (P, 1, 2) the box; per coordinate, a reduction over the last axis (NumPy's over the middle one is 7x slower)
    xs, ys = paths[..., 0], paths[..., 1]
    lo, hi = (np.stack([f(xs, axis=1), f(ys, axis=1)], axis=1).astype(np.float64)[:, None] for f in (np.min, np.max))
    centre = obstacles.astype(np.float64)
    gap = np.maximum(0.0, np.maximum(lo - centre, centre - hi))  # (P, N, 2) from the box
    raw = radius.astype(np.float64) + robot[:, None] + margin
    # slack for rounding: relative to the radius, and 64 units in the last place of the run's dtype at the
    # scale of the coordinates (the segment test's own rounding is a few of them)
    scale = np.abs(centre).max(axis=2) + np.maximum(np.abs(lo), np.abs(hi)).max(axis=2)  # (P, N)
    reach = raw + 1e-6 * np.abs(raw) + 1e-9 + 64 * np.finfo(paths.dtype).eps * (scale + np.abs(raw))
    # a negative inflated radius (beyond the slack) is clear of every segment (segments_clear)
    near = mask & (reach >= 0) & ((gap * gap).sum(axis=2) <= reach * reach)
    order = np.argsort(~near, axis=1, kind="stable")  # near obstacles first, in their order
    take = np.take_along_axis
    out = env._replace(
        obstacles=take(obstacles, order[..., None], axis=1),
        obstacle_radius=take(radius, order, axis=1),
        robot_radius=np.asarray(robot),
        obstacle_mask=take(near, order, axis=1),
    )
    return out, near.sum(axis=1)
