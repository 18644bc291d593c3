"""Figures: paths, force traces and potential surfaces (matplotlib, no screen needed).

Nothing here plans; callers pass problems and results in.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

from ._io import atomic_path

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

_STYLES = {"I-APF": dict(color="tab:blue", lw=1.8), "T-APF": dict(color="tab:red", lw=1.4, ls="--"),
           "I-APF (no v)": dict(color="tab:orange", lw=1.2, ls=":")}


def _grid(n: int):
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.9 * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, list(axes.flat[:n])


def draw_env(ax, problem) -> None:
    """Obstacles (with their radii, or as points), start and goal of ``problem``."""
    env = problem.env
    obs = np.asarray(env.obstacles)
    rad = np.asarray(env.obstacle_radius)
    for (x, y), rr in zip(obs, rad):
        if rr > 0:
            ax.add_patch(plt.Circle((x, y), rr, color="k", alpha=0.6))
    if len(obs):
        ax.plot(obs[:, 0], obs[:, 1], "ks", ms=6, label="obstacle")
    s, g = np.asarray(problem.start), np.asarray(env.goal)
    ax.plot(*s, "go", ms=8, label="start")
    ax.plot(*g, "r*", ms=13, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")


def _frame(ax, points) -> None:
    """Equal-aspect limits around ``points`` (K, 2), at least 0.6 times as tall as wide."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    span = max(hi[0] - lo[0], hi[1] - lo[1], 1e-9)
    pad = 0.06 * span
    cx, cy = (lo + hi) / 2
    half_w = (hi[0] - lo[0]) / 2 + pad
    half_h = max((hi[1] - lo[1]) / 2 + pad, 0.6 * half_w)
    ax.set_xlim(cx - half_w, cx + half_w)
    ax.set_ylim(cy - half_h, cy + half_h)


def paths_figure(problems, paths_per_problem, titles=None):
    """One panel per problem; ``paths_per_problem[i]`` maps a label to a (K, 2) path."""
    fig, axes = _grid(len(problems))
    for i, (ax, prob, paths) in enumerate(zip(axes, problems, paths_per_problem)):
        draw_env(ax, prob)
        pts = [np.asarray(prob.env.obstacles).reshape(-1, 2), np.asarray(prob.start)[None],
               np.asarray(prob.env.goal)[None]]
        for label, path in paths.items():
            path = np.asarray(path)
            pts.append(path)
            ax.plot(path[:, 0], path[:, 1], label=label, **_STYLES.get(label, {}))
        _frame(ax, np.concatenate(pts))
        ax.set_title(titles[i] if titles else prob.name.upper(), fontsize=10)
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    return fig


def forces_figure(problems, forces, steps, titles=None):
    """F_x, F_y and F_ynew against iteration (the paper's Figs 8-13 (b)/(c)).

    Args:
      forces: per problem, a (max_steps, 4) array (F_x, F_y, v, F_ynew).
      steps: per problem, the number of valid rows.
    """
    fig, axes = _grid(len(problems))
    for i, (ax, prob, f, k) in enumerate(zip(axes, problems, forces, steps)):
        f = np.asarray(f)[: int(k)]
        it = np.arange(1, len(f) + 1)
        ax.plot(it, f[:, 0], label="$F_x$", lw=1.2)
        ax.plot(it, f[:, 1], label="$F_y$", lw=1.2)
        ax.plot(it, f[:, 3], label="$F_{ynew}$", lw=1.2, ls="--")
        ax.set_title(titles[i] if titles else prob.name.upper())
        ax.set_xlabel("iteration")
        ax.set_ylabel("force")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    fig.tight_layout()
    return fig


def surfaces_figure(surfaces, titles, clip=None):
    """3-D potential surfaces; ``surfaces`` is a list of (X, Y, U) grids."""
    n = len(surfaces)
    cols = 2
    rows = math.ceil(n / cols)
    fig = plt.figure(figsize=(5.2 * cols, 4.2 * rows))
    for i, ((x, y, u), title) in enumerate(zip(surfaces, titles)):
        ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
        u = np.asarray(u)
        top = clip if clip is not None else np.nanpercentile(u, 97)
        ax.plot_surface(np.asarray(x), np.asarray(y), np.minimum(u, top), cmap="viridis", linewidth=0,
                        antialiased=True, rcount=80, ccount=80)
        ax.set_title(title)
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.set_zlabel("U")
    fig.tight_layout()
    return fig


def save(fig, path) -> Path:
    """Saves ``fig`` to ``path`` atomically (temporary file, then rename) and closes it."""
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=130)
    finally:
        plt.close(fig)
    return Path(path)
