"""The true shortest collision-free path of a disc world, bounded from both sides.

Discs (inflated by the robot radius) are replaced by regular polygons: ones
that *contain* each disc give a world with more obstacle, so its shortest path
is collision-free in the disc world and its length an **upper** bound; ones
*inside* each disc give a **lower** bound. With ``sides`` vertices the two
differ by a factor of at most ``1 / cos(pi / sides)`` on the arcs (0.12% at
64 sides). The shortest path among polygons is found on their visibility
graph: shapely decides which segments cross an obstacle (STRtree queries) and
networkx runs Dijkstra. Pruning keeps only segments tangent to the polygons at
their ends (the only ones a shortest path can use).

shapely and networkx are an optional extra: ``pip install 'iapf-jax[geometry]'``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = [
    "DEFAULT_SIDES",
    "GEOMETRY_HINT",
    "GeometryUnavailable",
    "MAX_SIDES",
    "ShortestPath",
    "disc_polygons",
    "polygon_shortest_path",
    "require_geometry",
    "segment_disc_distances",
    "shortest_path",
]

try:
    import networkx as nx
    import shapely
except ImportError:  # the optional geometry extra is not installed
    nx = shapely = None

GEOMETRY_HINT = "pip install 'iapf-jax[geometry]'  (shapely and networkx)"
DEFAULT_SIDES = 32
# Most polygon sides: the visibility graph grows like (N sides)^2; 1024 sides bound the arcs to 5e-6.
MAX_SIDES = 1024
# Relative slack of the tangent test: a neighbour this close to the line counts as on it.
_TANGENT_EPS = 1e-12


class GeometryUnavailable(ImportError):
    """The optional geometry libraries are missing; the message says how to install them."""


class ShortestPath(NamedTuple):
    """Bounds on the shortest collision-free path of one world.

    Attributes:
      lower: length among the inscribed polygons (<= the true length); inf: no path at all.
      upper: length among the containing polygons (>= the true length); inf: none found.
      path: (K, 2) the upper-bound path, start first (collision-free in the disc world);
        (0, 2) when ``upper`` is inf.
      feasible: ``"feasible"`` (a path exists: ``upper`` is finite), ``"infeasible"``
        (none can: ``lower`` is inf) or ``"unknown"`` (only the polygon gap decides).
    """

    lower: float
    upper: float
    path: np.ndarray
    feasible: str


def require_geometry() -> None:
    """Raises :class:`GeometryUnavailable` (with the install line) unless shapely and networkx import."""
    if shapely is None or nx is None:
        raise GeometryUnavailable(f"the shortest path needs the geometry extra: {GEOMETRY_HINT}")


def disc_polygons(centres: np.ndarray, radii: np.ndarray, sides: int, outer: bool) -> np.ndarray:
    """(N, sides, 2) regular polygons, counter-clockwise: containing each disc (``outer``) or inscribed in it."""
    angle = 2 * np.pi * (np.arange(sides) + 0.5) / sides
    ring = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    scale = radii / np.cos(np.pi / sides) if outer else radii
    return centres[:, None, :] + scale[:, None, None] * ring[None]


def _cross(o, a, b):
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


def segment_disc_distances(a: np.ndarray, b: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """(E, N) distances from the segments a[e]-b[e] ((E, 2) each) to the points ``centres`` (N, 2)."""
    d = (b - a)[:, None, :]
    w = centres[None, :, :] - a[:, None, :]
    dd = np.sum(d * d, axis=-1)
    t = np.clip(np.sum(w * d, axis=-1) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    return np.hypot(*(w - t[..., None] * d).transpose(2, 0, 1))


def polygon_shortest_path(start, goal, polygons: np.ndarray, discs=None) -> tuple[float, np.ndarray]:
    """Length and vertices of the shortest path from ``start`` to ``goal`` around convex ``polygons`` (N, k, 2).

    Returns (inf, (0, 2)) when the polygons cut the goal off. Segments may touch
    a polygon (run along an edge, pass a vertex), never enter one; shapely
    decides. ``discs`` = (centres (N, 2), inradius (N,), circumradius (N,)) of
    regular polygons lets a segment that clears every circumcircle pass, and
    one that enters an incircle be blocked, without asking shapely (the same
    answer, found faster); a segment tangent at a vertex never enters that
    vertex's own convex polygon, so shapely is asked about the others only.
    """
    require_geometry()
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    n_poly, k = polygons.shape[:2]
    polys = shapely.polygons(polygons) if n_poly else np.empty(0, object)
    tree = shapely.STRtree(polys)
    verts = polygons.reshape(-1, 2)
    owner = np.repeat(np.arange(n_poly), k)
    local = np.tile(np.arange(k), n_poly)
    prev = (owner * k + (local - 1) % k).astype(np.int64)
    nxt = (owner * k + (local + 1) % k).astype(np.int64)
    # a vertex inside another polygon is never on a shortest path
    inside = np.zeros(len(verts), bool)
    if len(verts):
        pt, poly = tree.query(shapely.points(verts), predicate="within")
        inside[pt[owner[pt] != poly]] = True
    ends = shapely.points(np.stack([start, goal]))
    if n_poly and len(tree.query(ends, predicate="intersects")[0]):
        return np.inf, np.empty((0, 2))  # the start or the goal is on an obstacle
    keep = np.flatnonzero(~inside)
    nodes = np.concatenate([verts[keep], start[None], goal[None]])
    is_vertex = np.concatenate([np.ones(len(keep), bool), [False, False]])
    node_prev = np.concatenate([verts[prev[keep]], np.zeros((2, 2))])
    node_next = np.concatenate([verts[nxt[keep]], np.zeros((2, 2))])
    node_owner = np.concatenate([owner[keep], [-1, -2]])
    i, j = np.triu_indices(len(nodes), 1)
    a, b = nodes[i], nodes[j]
    scale = np.maximum(np.abs(nodes).max(), 1.0) ** 2 * _TANGENT_EPS

    def tangent(at, other, pv, nv, is_v):
        # at a polygon vertex the segment must leave both neighbours on one side
        s1, s2 = _cross(at, other, pv), _cross(at, other, nv)
        return ~is_v | ~(((s1 > scale) & (s2 < -scale)) | ((s1 < -scale) & (s2 > scale)))

    ok = tangent(a, b, node_prev[i], node_next[i], is_vertex[i])
    ok &= tangent(b, a, node_prev[j], node_next[j], is_vertex[j])
    # two vertices of one convex polygon: only its edges stay out of it
    same = (node_owner[i] == node_owner[j]) & is_vertex[i]
    adjacent = np.all(node_prev[i] == b, axis=1) | np.all(node_next[i] == b, axis=1)
    ok &= ~same | adjacent
    i, j = i[ok], j[ok]
    blocked = np.zeros(len(i), bool)
    if n_poly:
        ask = np.ones(len(i), bool)
        if discs is not None:
            centres, inradius, circumradius = discs
            dist = segment_disc_distances(nodes[i], nodes[j], centres)
            # a segment tangent at its end vertices stays out of their own polygons (convex): never ask about them
            rows = np.arange(len(i))
            for end in (i, j):
                own = node_owner[end] >= 0
                dist[rows[own], node_owner[end][own]] = np.inf
            blocked = np.any(dist < inradius * (1 - 1e-9), axis=1)
            ask = ~blocked & np.any(dist < circumradius * (1 + 1e-9), axis=1)
        segs = shapely.linestrings(np.stack([nodes[i[ask]], nodes[j[ask]]], axis=1))
        hit = np.zeros(len(segs), bool)
        for predicate in ("crosses", "within"):
            hit[tree.query(segs, predicate=predicate)[0]] = True
        blocked[np.flatnonzero(ask)[hit]] = True
    i, j = i[~blocked], j[~blocked]
    graph = nx.Graph()
    graph.add_weighted_edges_from(zip(i.tolist(), j.tolist(), np.hypot(*(nodes[i] - nodes[j]).T).tolist()))
    s, g = len(nodes) - 2, len(nodes) - 1
    if s not in graph or g not in graph:
        return np.inf, np.empty((0, 2))
    try:
        length, route = nx.bidirectional_dijkstra(graph, s, g)
    except nx.NetworkXNoPath:
        return np.inf, np.empty((0, 2))
    return float(length), nodes[route]


def shortest_path(start, goal, obstacles, robot_radius: float = 0.0, sides: int = DEFAULT_SIDES) -> ShortestPath:
    """Bounds on the shortest collision-free path among discs (see the module docstring).

    Args:
      start, goal: (2,) points.
      obstacles: (N, 3) ``[x, y, r]`` rows (``r = 0``: a point obstacle).
      robot_radius: inflates every disc; a disc of inflated radius 0 blocks nothing.
      sides: vertices per polygon (8..MAX_SIDES).

    Raises:
      GeometryUnavailable: shapely or networkx is not installed.
    """
    require_geometry()
    if not 8 <= sides <= MAX_SIDES:
        raise ValueError(f"sides must be in 8..{MAX_SIDES}, got {sides}")
    obstacles = np.asarray(obstacles, float).reshape(-1, 3)
    rho = obstacles[:, 2] + float(robot_radius)
    real = rho > 0
    centres, rho = obstacles[real, :2], rho[real]
    cos = np.cos(np.pi / sides)
    outer = disc_polygons(centres, rho, sides, outer=True)
    upper, path = polygon_shortest_path(start, goal, outer, (centres, rho, rho / cos))
    inner = disc_polygons(centres, rho, sides, outer=False)
    lower, _ = polygon_shortest_path(start, goal, inner, (centres, rho * cos, rho))
    feasible = "feasible" if np.isfinite(upper) else ("infeasible" if not np.isfinite(lower) else "unknown")
    return ShortestPath(lower=lower, upper=upper, path=path, feasible=feasible)
