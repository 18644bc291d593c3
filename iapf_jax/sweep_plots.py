"""Figures of sweep results: metric heatmaps, start-point maps and path overlays.

Built on ``matplotlib.figure.Figure`` (the Agg canvas; no pyplot, no screen).
Nothing here plans or reads files: callers pass arrays in.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

METRIC_LABELS = {
    "success": "success rate (reached / runs)",
    "d_trav": "mean D_trav of reached runs",
    "steps": "mean steps",
}


def aggregate(x: np.ndarray, y: np.ndarray, status: np.ndarray, d_trav: np.ndarray, steps: np.ndarray, metric: str):
    """Aggregates a metric over every run with the same (x, y) (all other axes pooled).

    Args:
      x, y: (R,) axis values of R runs.
      status, d_trav, steps: (R,) metrics of the runs.
      metric: ``"success"`` (fraction with status 1, reached), ``"d_trav"``
        (mean over the reached runs; NaN where none reached) or ``"steps"``
        (mean over all runs).

    Returns:
      (ux (X,), uy (Y,), grid (Y, X) float64, count (Y, X) int64): NaN where no run.
    """
    ux, ix = np.unique(x, return_inverse=True)
    uy, iy = np.unique(y, return_inverse=True)
    flat = iy * len(ux) + ix
    size = len(ux) * len(uy)
    count = np.bincount(flat, minlength=size)
    reached = status == 1
    if metric == "success":
        num, den = np.bincount(flat, reached.astype(np.float64), size), count
    elif metric == "d_trav":
        num = np.bincount(flat, np.where(reached, d_trav, 0.0).astype(np.float64), size)
        den = np.bincount(flat, reached.astype(np.float64), size)
    elif metric == "steps":
        num, den = np.bincount(flat, steps.astype(np.float64), size), count
    else:
        raise ValueError(f"unknown metric {metric!r}")
    with np.errstate(invalid="ignore", divide="ignore"):
        grid = np.where(den > 0, num / np.where(den > 0, den, 1), np.nan)
    return ux, uy, grid.reshape(len(uy), len(ux)), count.reshape(len(uy), len(ux))


def _edges(u: np.ndarray) -> np.ndarray:
    """Cell edges around sorted centres ``u`` (a single centre gets a unit cell)."""
    if len(u) == 1:
        return np.array([u[0] - 0.5, u[0] + 0.5])
    mid = (u[1:] + u[:-1]) / 2
    return np.concatenate([[u[0] - (mid[0] - u[0])], mid, [u[-1] + (u[-1] - mid[-1])]])


def heatmap_figure(ux, uy, grid, xlabel: str, ylabel: str, metric: str, title: str = "") -> Figure:
    """A heatmap of ``grid`` (Y, X) over the centres ``ux`` (X,), ``uy`` (Y,)."""
    fig = Figure(figsize=(6.4, 4.8), layout="constrained")
    ax = fig.add_subplot()
    cmap = "viridis" if metric != "success" else "RdYlGn"
    kw = {"vmin": 0.0, "vmax": 1.0} if metric == "success" else {}
    mesh = ax.pcolormesh(
        _edges(np.asarray(ux, float)),
        _edges(np.asarray(uy, float)),
        np.ma.masked_invalid(grid),
        cmap=cmap,
        shading="flat",
        **kw,
    )
    fig.colorbar(mesh, ax=ax, label=METRIC_LABELS.get(metric, metric))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    return fig


def _draw_env(ax, env, start=None) -> None:
    obs = np.asarray(env.obstacles, float).reshape(-1, 2)
    rad = np.asarray(env.obstacle_radius, float).reshape(-1)
    for (x, y), rr in zip(obs, rad):
        if rr > 0:
            ax.add_patch(_circle((x, y), rr))
    if len(obs):
        ax.plot(obs[:, 0], obs[:, 1], "ks", ms=5, label="obstacle")
    goal = np.asarray(env.goal, float).reshape(-1, 2)
    ax.plot(goal[:, 0], goal[:, 1], "r*", ms=12, label="goal")
    if start is not None:
        s = np.asarray(start, float).reshape(-1, 2)
        ax.plot(s[:, 0], s[:, 1], "go", ms=6, label="start")


def _circle(xy, radius):
    from matplotlib.patches import Circle

    return Circle(xy, radius, color="k", alpha=0.5)


def starts_figure(sx, sy, success, env=None, title: str = "") -> Figure:
    """Start points coloured by the fraction of their runs that reached the goal.

    Args:
      sx, sy: (P,) distinct start points.
      success: (P,) fraction of the runs from each start that reached the goal.
      env: an :class:`Env` to draw (obstacles and goal), or None.
    """
    fig = Figure(figsize=(6.4, 4.8), layout="constrained")
    ax = fig.add_subplot()
    sc = ax.scatter(sx, sy, c=success, cmap="RdYlGn", vmin=0.0, vmax=1.0, s=18, marker="s", edgecolors="none")
    fig.colorbar(sc, ax=ax, label="fraction of runs reaching the goal")
    if env is not None:
        _draw_env(ax, env)
        ax.legend(loc="best", fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlabel("start x")
    ax.set_ylabel("start y")
    if title:
        ax.set_title(title)
    return fig


def paths_figure(env, paths, labels, starts, title: str = "") -> Figure:
    """Overlaid paths of selected runs over one environment.

    Args:
      env: the :class:`Env` (its goal may be (2,) or (K, 2)).
      paths: K arrays (n_k, 2) of visited points.
      labels: K legend labels.
      starts: (K, 2) start points.
    """
    fig = Figure(figsize=(7.0, 5.0), layout="constrained")
    ax = fig.add_subplot()
    _draw_env(ax, env, starts)
    for path, label in zip(paths, labels):
        ax.plot(path[:, 0], path[:, 1], lw=1.4, label=label)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.legend(loc="best", fontsize=7)
    if title:
        ax.set_title(title)
    return fig
