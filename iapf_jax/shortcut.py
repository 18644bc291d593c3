"""Shortcutting: a reached path made shorter by straight segments that stay clear of every obstacle.

What OMPL's ``simplifySolution`` does for sampling planners, for APF paths and
written for one path (``vmap`` it for many): the path is resampled to
``size`` points, then a greedy pass walks from the start and jumps each time to
the farthest later point that a collision-free segment reaches (exact
segment-disc test, robot radius included: :mod:`iapf_jax.collision`). Each
further pass resamples the new polyline (its corners kept) and jumps again,
which lets the corners slide towards the obstacles they wrap. The result never
collides: every segment it keeps was tested, with a ``margin`` of clearance.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .collision import polyline_length, segments_clear
from .potentials import norm2
from .programs import stored_jit
from .types import Array, Env

__all__ = [
    "DEFAULT_MARGIN",
    "DEFAULT_PASSES",
    "DEFAULT_SIZE",
    "Shortcut",
    "refine",
    "resample",
    "shortcut",
]

DEFAULT_SIZE = 128
DEFAULT_PASSES = 3
# Least clearance of a kept segment, in the units of the world (a segment that
# grazes an obstacle is refused, so rounding cannot turn it into a collision).
DEFAULT_MARGIN = 1e-3


class Shortcut(NamedTuple):
    """A shortcut polyline.

    Attributes:
      points: (size, 2); the first ``n_points`` are the polyline (start first),
        the rest repeat its last point.
      n_points: () int32 vertices.
      length: () its length.
      ok: () bool; False when, from a vertex the first pass kept, no later point
        of the resampled input was reachable by a segment clear by ``margin``
        (the pass then jumped to the end untested): ``points`` is then not a
        collision-free polyline; use the input path instead. True: every
        segment of ``points`` was tested clear.
    """

    points: Array
    n_points: Array
    length: Array
    ok: Array


def resample(points: Array, count: Array, size: int) -> Array:
    """``size`` points along the polyline ``points[:count]`` ((T, 2)), start and end exact.

    With ``count <= size`` every vertex is kept (exactly) and the other points
    are spread evenly by arc length; otherwise ``size`` vertices are picked at
    evenly spaced indices.
    """
    n = points.shape[0]
    if n == 1:
        return jnp.broadcast_to(points[0], (size, 2))
    seg = norm2(points[1:, 0] - points[:-1, 0], points[1:, 1] - points[:-1, 1])
    seg = jnp.where(jnp.arange(n - 1, dtype=jnp.int32) < count - 1, seg, 0.0)
    at = jnp.concatenate([jnp.zeros(1, points.dtype), jnp.cumsum(seg)])  # arc position of each vertex
    total = at[-1]
    i = jnp.arange(size, dtype=jnp.int32)
    at_pad = jnp.concatenate([at, jnp.full(max(size - n, 0), jnp.inf, at.dtype)])
    verts = jnp.where(i < count, at_pad[i], jnp.inf)
    n_fill = size - jnp.minimum(count, size)
    dt = points.dtype
    fill = jnp.where(i < n_fill, total * (i + 1).astype(dt) / (n_fill + 1).astype(dt), jnp.inf)
    # the `size` smallest of the two ascending sequences, merged: what a sort of both gives, without the
    # sort (XLA:CPU's sort was about half of the shortcut's time). Vertex i goes to place i + (fill points
    # below it); the places between take the fill points in order.
    rank = i + jnp.searchsorted(fill, verts, side="left").astype(jnp.int32)  # increasing
    before = jnp.searchsorted(rank, i, side="right").astype(jnp.int32)  # vertices at or before each place
    last = jnp.maximum(before - 1, 0)
    at_vertex = (before > 0) & (rank[last] == i)
    spread = jnp.where(at_vertex, verts[last], fill[jnp.clip(i - before, 0, size - 1)])
    pick = jnp.round(jnp.linspace(0.0, 1.0, size, dtype=dt) * (count - 1).astype(dt)).astype(jnp.int32)
    pos = jnp.where(count <= size, spread, at[pick])
    k = jnp.clip(jnp.searchsorted(at, pos, side="right") - 1, 0, jnp.maximum(count - 2, 0))
    a, b = points[k], points[k + 1]
    t = jnp.where(seg[k] > 0, (pos - at[k]) / jnp.where(seg[k] > 0, seg[k], 1.0), 0.0)
    out = a + jnp.clip(t, 0.0, 1.0)[:, None] * (b - a)
    return out.at[-1].set(points[jnp.maximum(count - 1, 0)])


def _greedy(p: Array, env: Env, margin) -> tuple[Array, Array, Array]:
    """The greedy pass on ``p`` (M, 2): (vertex indices (M,), count, ok).

    From each kept vertex i it jumps to the farthest later point whose segment
    from i is clear by ``margin`` (``ok`` False, and a jump to the end, when
    none is). Only the kept vertices' segments are tested: k vertices cost
    k * M * N segment tests, not the M * M * N of every pair. The vertex list
    is written by a select, not a scatter: XLA:CPU compiles a small loop into
    one kernel (``xla_cpu_small_while_loop_byte_threshold``) only when it
    holds no scatter.
    """
    m = p.shape[0]
    cols = jnp.arange(m, dtype=jnp.int32)

    def body(carry):
        i, k, out, ok = carry
        clear = segments_clear(jnp.broadcast_to(p[i], (m, 2)), p, env, margin)
        j = jnp.max(jnp.where((cols > i) & clear, cols, jnp.int32(-1)))
        ok = ok & (j > i)
        j = jnp.where(j > i, j, jnp.int32(m - 1))
        return j, k + 1, jnp.where(cols == k, j, out), ok

    out0 = jnp.zeros(m, jnp.int32)
    i, k, out, ok = jax.lax.while_loop(
        lambda c: (c[0] < m - 1) & (c[1] < m), body, (jnp.int32(0), jnp.int32(1), out0, jnp.bool_(True))
    )
    return out, k, ok


def _polyline(p: Array, idx: Array, k: Array) -> Array:
    """p[idx[:k]], the rest repeating its last point."""
    v = p[idx]
    return jnp.where(jnp.arange(p.shape[0], dtype=jnp.int32)[:, None] < k, v, v[k - 1])


def _more_passes(verts: Array, k: Array, env: Env, passes: int, margin) -> tuple[Array, Array]:
    """``passes`` more greedy passes on the polyline ``verts[:k]`` ((size, 2)): (vertices, count).

    Each resamples the polyline (its corners kept) and jumps again; a pass that
    finds no clear jump somewhere keeps the polyline it started from.
    """
    size = verts.shape[0]
    for _ in range(passes):
        p = resample(verts, k, size)
        idx, k_new, ok_new = _greedy(p, env, margin)
        verts = jnp.where(ok_new, _polyline(p, idx, k_new), verts)
        k = jnp.where(ok_new, k_new, k)
    return verts, k


@stored_jit(static_argnames=("size", "passes"))
def shortcut(
    points: Array,
    count: Array | int,
    env: Env,
    size: int = DEFAULT_SIZE,
    passes: int = DEFAULT_PASSES,
    margin: float = DEFAULT_MARGIN,
) -> Shortcut:
    """Shortcuts the polyline ``points[:count]`` ((T, 2), start first) in ``env``.

    Args:
      points, count: the path (e.g. ``Result.trajectory`` and ``steps + 1``).
      env: the world (its robot radius inflates every disc; masked entries ignored).
      size: points per pass (static); a pass that keeps k vertices costs ``k * size * N``
        segment tests (at most ``size**2 * N``).
      passes: greedy passes (static, >= 1).
      margin: least clearance of a kept segment.

    Returns:
      a :class:`Shortcut`; when ``ok`` is False, use the input path instead.
      ``shortcut(..., passes=a + b, margin=m)`` is
      ``refine(shortcut(..., passes=a, margin=m), env, b, m)``.
    """
    if passes < 1 or size < 2:  # static: raised while tracing
        raise ValueError(f"shortcut: passes must be >= 1 and size >= 2, got passes={passes}, size={size}")
    count = jnp.asarray(count, jnp.int32)
    p = resample(points, count, size)
    idx, k, ok = _greedy(p, env, margin)
    verts, k = _more_passes(_polyline(p, idx, k), k, env, passes - 1, margin)
    return Shortcut(points=verts, n_points=k, length=polyline_length(verts, k), ok=ok)


@stored_jit(static_argnames=("passes",))
def refine(sc: Shortcut, env: Env, passes: int = 1, margin: float = DEFAULT_MARGIN) -> Shortcut:
    """``passes`` more greedy passes on a :class:`Shortcut` (its ``ok`` kept: it is the first pass's).

    Never longer: each pass jumps between points of the polyline it starts from.
    """
    if passes < 0:  # static: raised while tracing
        raise ValueError(f"refine: passes must be >= 0, got {passes}")
    verts, k = _more_passes(sc.points, sc.n_points, env, passes, margin)
    return Shortcut(points=verts, n_points=k, length=polyline_length(verts, k), ok=sc.ok)
