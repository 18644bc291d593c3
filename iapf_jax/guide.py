"""A coarse guide where the field cannot find the way: a grid path among the inflated discs, pulled taut.

For one world (host NumPy; SciPy's ``csgraph``, which JAX itself depends on):
the square around the start, the goal and the discs is cut into ``cells`` x
``cells`` cells; a cell is blocked when its centre is within a disc's radius
plus the robot's radius plus ``margin`` plus half a cell's diagonal of the
disc's centre (so a cell counted free has its whole square clear). Dijkstra
on the 8-connected free cells finds the way from the start's cell to the
goal's; the cell path is then pulled taut (from each corner, the farthest
later cell a straight segment reaches clear of every disc by ``margin``, the
exact segment-disc test of :mod:`iapf_jax.collision`, in NumPy). The guide's
corners are the subgoals :func:`iapf_jax.portfolio.guided.plan_guided` gives
the field, one after another; the guide fixes the homotopy class, the field
the path between the corners. A guide is None where the grid has no way
(a passage narrower than the cells see).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.sparse import coo_matrix  # type: ignore[import-untyped]
from scipy.sparse.csgraph import dijkstra  # type: ignore[import-untyped]

__all__ = ["DEFAULT_CELLS", "Guide", "coarse_guide", "segments_clear_np"]

# Cells per side of the grid: 128 over a 10 x 10 field is 0.08 a cell (the narrowest passage of the
# suite, 0.3 wider than the robot, stays open at a margin of 0.1 less half a cell's diagonal).
DEFAULT_CELLS = 128
_PAD = 0.5  # the grid's square reaches this far past the start, the goal and the discs' outer edges


class Guide(NamedTuple):
    """A world's coarse guide.

    Attributes:
      corners: (K, 2) the taut path, start first and goal last: every segment tested clear by the margin
        but the first and the last, from the start to a neighbouring cell and from one to the goal (the
        answers made of it are shortcut with every kept segment tested).
      length: its length.
      grid_length: the length of the cell path before it was pulled taut.
    """

    corners: np.ndarray
    length: float
    grid_length: float


def segments_clear_np(a: np.ndarray, b: np.ndarray, discs: np.ndarray, robot: float, margin: float) -> np.ndarray:
    """(S,) bool: whether each segment a[s]-b[s] ((S, 2)) keeps more than ``margin`` off every disc ((N, 3)
    ``[x, y, r]`` rows inflated by ``robot``): the exact closest-point test, on the host."""
    if not len(discs):
        return np.ones(len(a), bool)
    d = (b - a)[:, None, :]
    w = discs[None, :, :2] - a[:, None, :]
    dd = np.sum(d * d, axis=-1)
    t = np.clip(np.sum(w * d, axis=-1) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    gap = np.hypot(*(w - t[..., None] * d).transpose(2, 0, 1)) - discs[None, :, 2] - robot
    return np.all(gap > margin, axis=1)


def _grid(start, goal, discs, cells: int):
    pts = np.concatenate([np.stack([start, goal]), discs[:, :2] - discs[:, 2:3], discs[:, :2] + discs[:, 2:3]])
    lo, hi = pts.min(axis=0) - _PAD, pts.max(axis=0) + _PAD
    side = float(np.max(hi - lo))
    return lo, side / cells


def coarse_guide(
    start, goal, discs, robot: float = 0.0, margin: float = 0.1, cells: int = DEFAULT_CELLS
) -> Guide | None:
    """The coarse guide of one world (see the module), or None where the grid finds no way.

    Args:
      start, goal: (2,) points.
      discs: (N, 3) ``[x, y, r]`` rows.
      robot: the robot's radius (inflates every disc).
      margin: the clearance the guide keeps (``--planner best``'s margin).
      cells: cells per side of the grid.
    """
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    discs = np.asarray(discs, float).reshape(-1, 3)
    if cells < 8:
        raise ValueError(f"cells must be >= 8, got {cells}")
    lo, h = _grid(start, goal, discs, cells)
    axis = (np.arange(cells) + 0.5) * h
    gx, gy = np.meshgrid(lo[0] + axis, lo[1] + axis, indexing="ij")
    free = np.ones((cells, cells), bool)
    reach = discs[:, 2] + robot + margin + h * np.sqrt(0.5)
    for (x, y), rr in zip(discs[:, :2], reach):  # one disc at a time: (cells, cells) memory
        free &= (gx - x) ** 2 + (gy - y) ** 2 > rr * rr
    cell_of = lambda p: tuple(np.clip(((p - lo) / h).astype(int), 0, cells - 1))  # noqa: E731
    s_cell, g_cell = cell_of(start), cell_of(goal)
    free[s_cell] = free[g_cell] = True  # the ends are clear of the discs by the suite's clearance
    idx = np.full((cells, cells), -1, np.int64)
    idx[free] = np.arange(int(free.sum()))
    fi, fj = np.nonzero(free)
    rows, cols, cost = [], [], []
    for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
        i2, j2 = fi + di, fj + dj
        ok = (i2 < cells) & (j2 >= 0) & (j2 < cells)
        ok[ok] = free[i2[ok], j2[ok]]
        a, b = idx[fi[ok], fj[ok]], idx[i2[ok], j2[ok]]
        rows += [a, b]
        cols += [b, a]
        cost.append(np.full(2 * len(a), h * np.hypot(di, dj)))
    n = int(free.sum())
    graph = coo_matrix((np.concatenate(cost), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
    src, dst = int(idx[s_cell]), int(idx[g_cell])
    dist, pred = dijkstra(graph, indices=src, return_predecessors=True)
    if not np.isfinite(dist[dst]):
        return None
    where = np.argwhere(free)  # node k is cell where[k]
    chain = [dst]
    while chain[-1] != src:
        chain.append(int(pred[chain[-1]]))
    cells_path = lo + (where[chain[::-1]] + 0.5) * h
    pts = np.concatenate([[start], cells_path[1:-1], [goal]])
    corners = [0]
    while corners[-1] < len(pts) - 1:  # from each corner, the farthest later point a clear segment reaches
        i = corners[-1]
        later = np.arange(i + 1, len(pts))
        ok = segments_clear_np(np.repeat(pts[i : i + 1], len(later), 0), pts[later], discs, robot, margin)
        ok[0] = True  # a neighbouring cell: through free squares (the ends: the suite's clearance)
        corners.append(int(later[np.nonzero(ok)[0][-1]]))
    taut = pts[corners]
    seg = np.hypot(*np.diff(taut, axis=0).T)
    return Guide(corners=taut, length=float(seg.sum()), grid_length=float(dist[dst]))
