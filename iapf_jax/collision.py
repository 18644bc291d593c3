"""Exact collision checks of polylines against discs: every segment, not only the visited points.

A planner that checks its visited points only can step across the edge of a
disc between two of them; these functions measure the whole segment. All are
written for one path; ``vmap`` them for many. Obstacles masked out by
``Env.obstacle_mask`` are ignored; the robot radius inflates every disc.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .potentials import norm2
from .types import Array, Env

__all__ = [
    "host_clearance",
    "host_near_share",
    "host_turning",
    "path_clearance",
    "path_is_clear",
    "polyline_length",
    "segment_clearances",
    "segments_clear",
]


def segment_clearances(a: Array, b: Array, env: Env) -> Array:
    """(N,) clearance of the segment a-b ((2,) each) to each obstacle: distance to its surface minus the robot radius.

    <= 0 means the segment touches or enters the (inflated) disc; inf for a
    masked obstacle.
    """
    return _clearances(a[None], b[None], env)[0]


def path_clearance(points: Array, count: Array | int, env: Env) -> Array:
    """Least clearance of the polyline ``points[:count]`` ((T, 2), the rest ignored) to every obstacle.

    A single point (``count == 1``) is measured as a point. <= 0: the path
    collides (the planner's rule: on or inside an obstacle is a collision).
    inf when there are no (unmasked) obstacles.
    """
    a, b, first = _segments(points, count)
    per = jnp.min(_clearances(a, b, env), axis=1, initial=jnp.inf)
    return jnp.min(jnp.where(first, per, jnp.inf), initial=jnp.inf)


def host_clearance(points, n_points, env, chunk: int = 256) -> np.ndarray:
    """(W,) float64 least clearance of each polyline ``points[w, :n_points[w]]`` ((W, P, 2)) to world ``w``
    of ``env`` (stacked, W worlds; or one world for all), in NumPy float64 on the host.

    Each segment's distance to each disc centre (the nearest point of the segment, clamped to its ends),
    minus the disc's radius and the robot radius; masked obstacles ignored. A single point is measured
    as a point; inf with no obstacles; nan where ``n_points`` is 0.
    """
    pts = np.asarray(points, np.float64)
    n = np.asarray(n_points).reshape(-1)
    w = pts.shape[0]
    obs = np.asarray(env.obstacles, np.float64)
    per_world = obs.ndim == 3
    out = np.full(w, np.nan)
    for lo in range(0, w, chunk):
        hi = min(lo + chunk, w)
        sel = slice(lo, hi) if per_world else slice(None)
        c = np.broadcast_to(obs[sel] if per_world else obs[None], (hi - lo,) + obs.shape[-2:])
        rad = np.asarray(env.obstacle_radius, np.float64)
        rad = np.broadcast_to(rad[sel] if per_world and rad.ndim == 2 else rad, c.shape[:2])
        robot = np.asarray(env.robot_radius, np.float64)
        robot = np.broadcast_to(robot[sel] if per_world and robot.ndim == 1 else robot, (hi - lo,))
        mask = np.ones(c.shape[:2], bool) if env.obstacle_mask is None else np.asarray(env.obstacle_mask, bool)
        mask = np.broadcast_to(mask[sel] if per_world and mask.ndim == 2 else mask, c.shape[:2])
        k = np.maximum(n[lo:hi], 1)
        p = pts[lo:hi, : max(int(k.max()), 2)]  # the slots past the longest path hold no segment
        a = p[:, :-1] if p.shape[1] > 1 else p
        b = p[:, 1:] if p.shape[1] > 1 else p
        seg = np.arange(a.shape[1])[None] < (k - 1)[:, None]  # the real segments
        b = np.where(seg[..., None], b, a)  # the rest collapsed to a point
        use = seg | (np.arange(a.shape[1])[None] == 0)  # at least the first (a single point)
        ab = b - a  # (w, S, 2)
        l2 = (ab * ab).sum(-1)
        ac = c[:, None] - a[:, :, None]  # (w, S, N, 2)
        t = np.where(l2[..., None] > 0, (ac * ab[:, :, None]).sum(-1) / np.where(l2 > 0, l2, 1)[..., None], 0.0)
        near = a[:, :, None] + np.clip(t, 0.0, 1.0)[..., None] * ab[:, :, None]
        d = np.hypot(*(c[:, None] - near).transpose(3, 0, 1, 2)) - rad[:, None] - robot[:, None, None]
        d = np.where(mask[:, None] & use[..., None], d, np.inf)
        got = d.min(axis=(1, 2), initial=np.inf)
        out[lo:hi] = np.where(n[lo:hi] > 0, got, np.nan)
    return out


def host_near_share(path, env: Env, distance: float = 0.1) -> float:
    """The share of the length of the polyline ``path`` ((K, 2)) that runs within ``distance`` of an obstacle
    of the one world ``env`` (its clearance, distance to the surface minus the robot radius, below ``distance``).

    Exact, in NumPy float64: on each segment the part inside each disc grown by ``distance`` is an interval
    of its parameter (a quadratic's roots), and the union of those intervals is measured. 0 for a path of
    no length or a world without obstacles; masked obstacles ignored.
    """
    if not (isinstance(distance, (int, float, np.floating)) and np.isfinite(distance) and distance >= 0):
        raise ValueError(f"host_near_share: distance must be a finite number >= 0, got {distance!r}")
    p = np.asarray(path, np.float64).reshape(-1, 2)
    obs = np.asarray(env.obstacles, np.float64).reshape(-1, 2)
    rad = np.broadcast_to(np.asarray(env.obstacle_radius, np.float64), obs.shape[:1])
    keep = np.ones(len(obs), bool) if env.obstacle_mask is None else np.asarray(env.obstacle_mask, bool)
    if len(p) < 2 or not keep.any():
        return 0.0
    obs, grown = obs[keep], rad[keep] + float(np.asarray(env.robot_radius)) + distance
    a, d = p[:-1], p[1:] - p[:-1]
    dd = (d * d).sum(-1)  # (S,)
    lengths = np.sqrt(dd)
    if lengths.sum() <= 0:
        return 0.0
    w = a[:, None] - obs[None]  # (S, N, 2)
    bq = (w * d[:, None]).sum(-1)
    cq = (w * w).sum(-1) - grown[None] ** 2
    disc = bq * bq - dd[:, None] * cq
    ok = (dd[:, None] > 0) & (disc > 0)
    root = np.sqrt(np.where(ok, disc, 0.0))
    den = np.where(dd > 0, dd, 1.0)[:, None]
    lo = np.where(ok, np.clip((-bq - root) / den, 0.0, 1.0), 0.0)
    hi = np.where(ok, np.clip((-bq + root) / den, 0.0, 1.0), 0.0)
    order = np.argsort(lo, axis=1)
    lo, hi = np.take_along_axis(lo, order, 1), np.take_along_axis(hi, order, 1)
    reach = np.maximum.accumulate(hi, axis=1)  # the union of intervals sorted by their start
    before = np.concatenate([np.zeros((len(lo), 1)), reach[:, :-1]], axis=1)
    covered = np.maximum(hi - np.maximum(lo, before), 0.0).sum(axis=1)  # (S,) in [0, 1]
    return float((covered * lengths).sum() / lengths.sum())


def host_turning(path) -> float:
    """Total turning of the polyline ``path`` ((K, 2)): the sum of the absolute heading changes between
    consecutive segments, in radians (segments of zero length skipped). 0 for a straight line."""
    p = np.asarray(path, np.float64).reshape(-1, 2)
    d = np.diff(p, axis=0)
    d = d[(d * d).sum(-1) > 0]
    if len(d) < 2:
        return 0.0
    heading = np.arctan2(d[:, 1], d[:, 0])
    turn = np.diff(heading)
    return float(np.abs((turn + np.pi) % (2 * np.pi) - np.pi).sum())


def _segments(points: Array, count) -> tuple[Array, Array, Array]:
    """(a, b, first) of the polyline ``points[:count]``: the T - 1 segments a-b, those past the end collapsed
    to their first point, and which of them count (at least one: a single point is measured as a point)."""
    count = jnp.asarray(count, jnp.int32)
    if points.shape[0] == 1:
        points = jnp.concatenate([points, points])
    a, b = points[:-1], points[1:]
    seg = jnp.arange(points.shape[0] - 1, dtype=jnp.int32) < count - 1
    b = jnp.where(seg[:, None], b, a)
    first = jnp.arange(points.shape[0] - 1, dtype=jnp.int32) < jnp.maximum(count - 1, 1)
    return a, b, first


def segments_clear(a: Array, b: Array, env: Env, margin) -> Array:
    """(S,) bool: whether each segment a[s]-b[s] ((S, 2) each) stays clear of every obstacle by more than ``margin``.

    The test ``clearance > margin`` of :func:`segment_clearances`, on squared
    distances: with R the disc's radius plus the robot radius plus ``margin``,
    the segment is clear of a disc centred w from a (direction d) when the
    nearer end is farther than R, or, where the foot of the perpendicular falls
    inside the segment, when |w x d|^2 > R^2 |d|^2. No square root and no
    division, several times cheaper than the clearances themselves; the two
    tests differ only by rounding at the threshold.
    """
    d0, d1, w0, w1, dd, wd = _offsets(a, b, env)
    rad = env.obstacle_radius + env.robot_radius + margin
    r2 = rad * rad
    v0, v1 = w0 - d0, w1 - d1
    cross = w0 * d1 - w1 * d0
    far = jnp.where(
        wd <= 0, w0 * w0 + w1 * w1 > r2, jnp.where(wd >= dd, v0 * v0 + v1 * v1 > r2, cross * cross > r2 * dd)
    )
    far = far | (rad < 0)  # a distance is never below a negative radius (squaring would lose the sign)
    if env.obstacle_mask is not None:
        far = far | ~env.obstacle_mask
    return jnp.all(far, axis=1)


def path_is_clear(points: Array, count: Array | int, env: Env, margin=0.0) -> Array:
    """() bool: whether the polyline ``points[:count]`` ((T, 2)) keeps a clearance above ``margin`` everywhere.

    ``path_clearance(points, count, env) > margin``, by :func:`segments_clear`'s
    test on squared distances (several times cheaper; the two differ only by
    rounding at the threshold).
    """
    a, b, first = _segments(points, count)
    return jnp.all(segments_clear(a, b, env, margin) | ~first)


def _offsets(a: Array, b: Array, env: Env) -> tuple[Array, ...]:
    """(d0, d1, w0, w1, |d|^2, w . d), each (S, N): the direction d = b - a of each segment and the offset
    w of each obstacle centre from its start a."""
    d = (b - a)[:, None, :]
    w = env.obstacles[None] - a[:, None, :]
    d0, d1, w0, w1 = d[..., 0], d[..., 1], w[..., 0], w[..., 1]
    return d0, d1, w0, w1, d0 * d0 + d1 * d1, w0 * d0 + w1 * d1


def _clearances(a: Array, b: Array, env: Env) -> Array:
    # (S, N) for S segments: the body of segment_clearances, broadcast
    d0, d1, w0, w1, dd, wd = _offsets(a, b, env)
    t = jnp.clip(wd / jnp.where(dd > 0, dd, 1.0), 0.0, 1.0)
    gap = norm2(w0 - t * d0, w1 - t * d1) - env.obstacle_radius - env.robot_radius
    if env.obstacle_mask is None:
        return gap
    return jnp.where(env.obstacle_mask, gap, jnp.inf)


def polyline_length(points: Array, count: Array | int) -> Array:
    """Length of the polyline ``points[:count]`` ((T, 2); the rest ignored)."""
    count = jnp.asarray(count, jnp.int32)
    step = norm2(points[1:, 0] - points[:-1, 0], points[1:, 1] - points[:-1, 1])
    return jnp.sum(jnp.where(jnp.arange(points.shape[0] - 1, dtype=jnp.int32) < count - 1, step, 0.0))
