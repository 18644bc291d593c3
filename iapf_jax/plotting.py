"""Figures: paths, force traces, potential surfaces, and sweep heatmaps, start maps and path overlays.

Built on ``matplotlib.figure.Figure`` (no pyplot, no backend switch, no screen
needed). Each ``plot_*`` function draws on an ``ax`` you pass (so it fits your
own figure); each ``*_figure`` function lays several out and returns a new
``Figure``. Nothing here plans or reads files: callers pass arrays in.
"""

from __future__ import annotations

import math
from pathlib import Path

import jax
import numpy as np
from matplotlib import animation
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from . import potentials
from .io.atomic import atomic_path
from .sweep.stats import aggregate as aggregate

__all__ = [
    "ANIMATION_SUFFIXES",
    "FIGURE_SUFFIXES",
    "METRIC_LABELS",
    "aggregate",
    "animation_writer",
    "disc_places",
    "draw_env",
    "forces_figure",
    "heatmap_figure",
    "motion_figure",
    "paths_figure",
    "plot_forces",
    "plot_paths",
    "ratio_histogram_figure",
    "runs_figure",
    "save",
    "save_animation",
    "starts_figure",
    "success_curve_figure",
    "surfaces_figure",
]

FIGURE_SUFFIXES = (".png", ".pdf", ".svg")
METRIC_LABELS = {
    "success": "success rate (reached / runs)",
    "d_trav": "mean D_trav of reached runs",
    "steps": "mean steps",
}
_STYLES = {
    "I-APF": dict(color="tab:blue", lw=1.8),
    "T-APF": dict(color="tab:red", lw=1.4, ls="--"),
    "I-APF (no v)": dict(color="tab:orange", lw=1.2, ls=":"),
}


def _fixed_layout(fig: Figure, bottom: float = 0.0) -> None:
    """Margins for a :func:`_grid` figure in inches (tight_layout draws the figure twice: a second of a
    fresh process's ``iapf reproduce``)."""
    w, h = fig.get_size_inches()
    fig.subplots_adjust(
        left=0.6 / w, right=1 - 0.15 / w, bottom=bottom + 0.5 / h, top=1 - 0.35 / h, wspace=0.3, hspace=0.38
    )


def _grid(n: int, width: float = 4.6, height: float = 3.9):
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(width * cols, height * rows))
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, list(axes.flat[:n])


def draw_env(ax, env, start=None) -> None:
    """Obstacles (discs with their radii, centres as squares), the goal(s) and the start(s) of ``env``.

    Args:
      env: an :class:`Env`; its goal may be (2,) or (K, 2).
      start: (2,) or (K, 2) start points, or None.
    """
    obs = np.asarray(env.obstacles, float).reshape(-1, 2)
    rad = np.asarray(env.obstacle_radius, float).reshape(-1)
    if getattr(env, "obstacle_mask", None) is not None:  # padding entries are not obstacles
        real = np.asarray(env.obstacle_mask, bool).reshape(-1)
        obs, rad = obs[real], rad[real]
    robot = float(np.max(np.asarray(getattr(env, "robot_radius", 0.0), float)))
    for (x, y), rr in zip(obs, rad):
        if rr > 0:
            ax.add_patch(Circle((x, y), rr, color="k", alpha=0.5))
        if robot > 0:  # where the robot's centre may not go
            ax.add_patch(Circle((x, y), rr + robot, fill=False, color="k", ls=":", lw=0.8))
    if len(obs):
        ax.plot(obs[:, 0], obs[:, 1], "ks", ms=5, label="obstacle")
    if start is not None:
        s = np.asarray(start, float).reshape(-1, 2)
        ax.plot(s[:, 0], s[:, 1], "go", ms=7, label="start")
    goal = np.asarray(env.goal, float).reshape(-1, 2)
    ax.plot(goal[:, 0], goal[:, 1], "r*", ms=12, label="goal")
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


def plot_paths(ax, problem, paths: dict, title: str | None = None) -> None:
    """One problem's world and its paths (label -> (K, 2) visited points) on ``ax``."""
    draw_env(ax, problem.env, problem.start)
    pts = [
        np.asarray(problem.env.obstacles).reshape(-1, 2),
        np.asarray(problem.start)[None],
        np.asarray(problem.env.goal)[None],
    ]
    for label, path in paths.items():
        path = np.asarray(path)
        pts.append(path)
        ax.plot(path[:, 0], path[:, 1], label=label, **_STYLES.get(label, {}))
    _frame(ax, np.concatenate(pts))
    ax.set_title(title if title else problem.name.upper(), fontsize=10)
    ax.grid(alpha=0.3)


def paths_figure(problems, paths_per_problem, titles=None) -> Figure:
    """One panel per problem (:func:`plot_paths`); ``paths_per_problem[i]`` maps a label to a (K, 2) path."""
    fig, axes = _grid(len(problems))
    for i, (ax, prob, paths) in enumerate(zip(axes, problems, paths_per_problem)):
        plot_paths(ax, prob, paths, titles[i] if titles else None)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=9, frameon=False)
    _fixed_layout(fig, bottom=0.05)
    return fig


def plot_forces(ax, forces, steps: int, title: str = "") -> None:
    """F_x, F_y and F_ynew against iteration (the paper's Figs 8-13 (b)/(c)) on ``ax``.

    Args:
      forces: (max_steps, 4) force trace (F_x, F_y, v, F_ynew), as ``Result.forces``.
      steps: the number of valid rows.
    """
    f = np.asarray(forces)[: int(steps)]
    it = np.arange(1, len(f) + 1)
    ax.plot(it, f[:, 0], label="$F_x$", lw=1.2)
    ax.plot(it, f[:, 1], label="$F_y$", lw=1.2)
    ax.plot(it, f[:, 3], label="$F_{ynew}$", lw=1.2, ls="--")
    ax.set_title(title)
    ax.set_xlabel("iteration")
    ax.set_ylabel("force")
    ax.grid(alpha=0.3)


def forces_figure(problems, forces, steps, titles=None) -> Figure:
    """One :func:`plot_forces` panel per problem."""
    fig, axes = _grid(len(problems))
    for i, (ax, prob, f, k) in enumerate(zip(axes, problems, forces, steps)):
        plot_forces(ax, f, k, titles[i] if titles else prob.name.upper())
    axes[0].legend(loc="best", fontsize=8)
    _fixed_layout(fig)
    return fig


def surfaces_figure(surfaces, titles, clip=None) -> Figure:
    """3-D potential surfaces, two per row; ``surfaces`` is a list of (X, Y, U) grids."""
    n = len(surfaces)
    cols = 2
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(5.2 * cols, 4.2 * rows))
    for i, ((x, y, u), title) in enumerate(zip(surfaces, titles)):
        ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
        u = np.asarray(u)
        top = clip if clip is not None else np.nanpercentile(u, 97)
        ax.plot_surface(
            np.asarray(x), np.asarray(y), np.minimum(u, top), cmap="viridis", linewidth=0, rcount=80, ccount=80
        )
        ax.set_title(title)
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.set_zlabel("U")
    fig.subplots_adjust(left=0.0, right=0.97, bottom=0.03, top=0.95, wspace=0.05, hspace=0.12)
    return fig


# ---------------------------------------------------------------- sweeps
# (the heatmaps draw ``aggregate``: a metric pooled by two axes, a statistic of the sweep's
# table, kept with the others in iapf_jax.sweep.stats and importable from here as before)


def _edges(u: np.ndarray) -> np.ndarray:
    """Cell edges around sorted centres ``u`` (a single centre gets a unit cell)."""
    if len(u) == 1:
        return np.array([u[0] - 0.5, u[0] + 0.5])
    mid = (u[1:] + u[:-1]) / 2
    return np.concatenate([[u[0] - (mid[0] - u[0])], mid, [u[-1] + (u[-1] - mid[-1])]])


def _single(ax):
    if ax is not None:
        return ax.figure, ax
    fig = Figure(figsize=(6.4, 4.8), layout="constrained")
    return fig, fig.add_subplot()


def heatmap_figure(ux, uy, grid, xlabel: str, ylabel: str, metric: str, title: str = "", ax=None):
    """A heatmap of ``grid`` (Y, X) over the centres ``ux`` (X,), ``uy`` (Y,); on ``ax`` or a new figure."""
    fig, ax = _single(ax)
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


def starts_figure(sx, sy, success, env=None, title: str = "", ax=None):
    """Start points coloured by the fraction of their runs that reached the goal; on ``ax`` or a new figure.

    Args:
      sx, sy: (P,) distinct start points.
      success: (P,) fraction of the runs from each start that reached the goal.
      env: an :class:`Env` to draw (obstacles and goal), or None.
    """
    fig, ax = _single(ax)
    sc = ax.scatter(sx, sy, c=success, cmap="RdYlGn", vmin=0.0, vmax=1.0, s=18, marker="s", edgecolors="none")
    fig.colorbar(sc, ax=ax, label="fraction of runs reaching the goal")
    if env is not None:
        draw_env(ax, env)
        ax.legend(loc="best", fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlabel("start x")
    ax.set_ylabel("start y")
    if title:
        ax.set_title(title)
    return fig


def runs_figure(env, paths, labels, starts, title: str = "", ax=None):
    """Overlaid paths of selected runs over one world; on ``ax`` or a new figure.

    Args:
      env: the :class:`Env` (its goal may be (2,) or (K, 2)).
      paths: K arrays (n_k, 2) of visited points.
      labels: K legend labels.
      starts: (K, 2) start points.
    """
    if ax is None:
        fig = Figure(figsize=(7.0, 5.0), layout="constrained")
        ax = fig.add_subplot()
    fig = ax.figure
    draw_env(ax, env, starts)
    for path, label in zip(paths, labels):
        ax.plot(path[:, 0], path[:, 1], lw=1.4, label=label)
    ax.legend(loc="best", fontsize=7)
    if title:
        ax.set_title(title)
    return fig


def save(fig, path) -> Path:
    """Saves ``fig`` to ``path`` atomically (temporary file, then rename); the format follows the suffix."""
    if Path(path).suffix.lower() not in FIGURE_SUFFIXES:
        raise ValueError(f"{path}: a figure's name must end in {', '.join(FIGURE_SUFFIXES)}")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=130)
    return Path(path)


def success_curve_figure(x: np.ndarray, success: dict, xlabel: str, bins: int = 6, title: str = "", ax=None):
    """Success rate against ``x`` (W,) per planner (label -> (W,) bool), in ``bins`` quantile bins of ``x``.

    Returns the figure (a new one unless ``ax`` is given).
    """
    fig, ax = _single(ax)
    x = np.asarray(x, float)
    edges = np.unique(np.quantile(x, np.linspace(0, 1, bins + 1)))
    which = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
    centres = np.array([np.median(x[which == b]) if np.any(which == b) else np.nan for b in range(len(edges) - 1)])
    for label, ok in success.items():
        ok = np.asarray(ok, bool)
        rate = [np.mean(ok[which == b]) if np.any(which == b) else np.nan for b in range(len(edges) - 1)]
        ax.plot(centres, rate, "o-", label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("success rate")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    return fig


def ratio_histogram_figure(ratios: dict, xlabel: str = "length / shortest path", clip: float = 2.5, title: str = ""):
    """One histogram panel per planner (label -> (K,) ratios >= 1), values above ``clip`` in the last bin."""
    fig, axes = _grid(len(ratios), 4.2, 3.0)
    edges = np.linspace(1.0, clip, 31)
    for ax, (label, r) in zip(axes, ratios.items()):
        r = np.asarray(r, float)
        ax.hist(np.clip(r, 1.0, clip), bins=edges, color="tab:blue", alpha=0.8)
        med = f"median {np.median(r):.3f}, p90 {np.quantile(r, 0.9):.3f}" if len(r) else "no successes"
        ax.set_title(f"{label}: {med} ({len(r)})", fontsize=9)
        ax.set_xlabel(xlabel)
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


ANIMATION_SUFFIXES = (".gif", ".mp4")


def animation_writer(path):
    """The matplotlib writer for ``path``: Pillow for .gif, ffmpeg for .mp4; ValueError (one line) for
    another suffix or an .mp4 without ffmpeg on the PATH."""
    suffix = Path(path).suffix.lower()
    if suffix == ".gif":
        return animation.PillowWriter(fps=20)
    if suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise ValueError(f"{path}: an .mp4 needs ffmpeg on the PATH (not found); write a .gif instead")
        return animation.FFMpegWriter(fps=20)
    raise ValueError(f"{path}: an animation's name must end in {' or '.join(ANIMATION_SUFFIXES)}")


def disc_places(env, times: np.ndarray) -> np.ndarray:
    """(T, N, 2) disc centres of ``env`` at ``times`` (T,) (the static centres repeated in a static world)."""
    times = np.asarray(times, float)
    if not getattr(env, "moving", False):
        return np.broadcast_to(np.asarray(env.obstacles, float), (len(times), *np.shape(env.obstacles)))
    return np.asarray(jax.vmap(lambda t: potentials.positions_at(env, t))(np.asarray(times, env.obstacles.dtype)))


def motion_figure(env, paths, radii, starts, goals, dt: float = 1.0, title: str = "") -> Figure:
    """One world with moving discs and/or several robots: each robot's path ((K_r, 2) in ``paths``, radii
    (R,)), starts and goals (R, 2); the discs at t = 0 (solid) and at the end (dashed), their tracks
    dotted. Time per step ``dt``."""
    fig, ax = _single(None)
    n_steps = max(len(p) for p in paths)
    places = disc_places(env, np.arange(n_steps) * dt)
    _draw_discs(ax, env, places[0], alpha=0.45)
    if getattr(env, "moving", False):
        _draw_discs(ax, env, places[-1], alpha=0.0, edge=True)
        for k in range(places.shape[1]):
            ax.plot(places[:, k, 0], places[:, k, 1], ":", color="0.4", lw=0.8)
    for i, p in enumerate(paths):
        p = np.asarray(p, float)
        line = ax.plot(p[:, 0], p[:, 1], lw=1.4, label=f"robot {i}" if len(paths) > 1 else "path")[0]
        ax.add_patch(Circle(tuple(p[-1]), float(radii[i]), fill=False, color=line.get_color()))
    s, g = np.asarray(starts, float).reshape(-1, 2), np.asarray(goals, float).reshape(-1, 2)
    ax.plot(s[:, 0], s[:, 1], "go", ms=5, label="start")
    ax.plot(g[:, 0], g[:, 1], "r*", ms=9, label="goal")
    _frame(ax, np.concatenate([places.reshape(-1, 2), s, g, *[np.asarray(p, float) for p in paths]]))
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=10)
    if len(paths) <= 8:
        ax.legend(fontsize=8, loc="best")
    return fig


def _draw_discs(ax, env, places, alpha: float, edge: bool = False) -> list:
    rad = np.asarray(env.obstacle_radius, float).reshape(-1)
    real = _real(env)
    out = []
    for (x, y), r, ok in zip(places, rad, real):
        if ok:
            if edge:  # an outline (alpha would fade the edge too)
                c = Circle((x, y), max(r, 0.04), fill=False, edgecolor="0.3", ls="--", lw=0.8)
            else:
                c = Circle((x, y), max(r, 0.04), color="k", alpha=alpha)
            ax.add_patch(c)
            out.append(c)
    return out


def save_animation(env, paths, radii, starts, goals, path, dt: float = 1.0, title: str = "", frames: int = 200):
    """Animates robots (``paths``: one (K_r, 2) per robot, held at its last point) among ``env``'s discs
    (where they are at each step's time, ``dt`` per step) to ``path`` (.gif or .mp4, :func:`animation_writer`),
    atomically; at most ``frames`` frames (every k-th step)."""
    writer = animation_writer(path)
    paths = [np.asarray(p, float) for p in paths]
    n_steps = max(len(p) for p in paths)
    stride = max(1, math.ceil(n_steps / frames))
    shown = list(range(0, n_steps, stride)) + ([n_steps - 1] if (n_steps - 1) % stride else [])
    places = disc_places(env, np.arange(n_steps) * dt)
    fig = motion_figure(env, paths, radii, starts, goals, dt, title)
    FigureCanvasAgg(fig)
    ax = fig.axes[0]
    for patch in list(ax.patches):  # the still's discs and end marks: the animation draws its own
        patch.remove()
    discs = _draw_discs(ax, env, places[0], alpha=0.5)
    bots = [
        ax.add_patch(Circle(tuple(p[0]), max(float(r), 0.04), color=f"C{i % 10}"))
        for i, (p, r) in enumerate(zip(paths, radii))
    ]
    clock = ax.text(0.02, 0.96, "", transform=ax.transAxes, fontsize=9, va="top")

    def draw(k):
        for c, xy in zip(discs, places[k][_real(env)]):
            c.center = tuple(xy)
        for b, p in zip(bots, paths):
            b.center = tuple(p[min(k, len(p) - 1)])
        clock.set_text(f"t = {k * dt:.2f} (step {k})")
        return [*discs, *bots, clock]

    anim = animation.FuncAnimation(fig, draw, frames=shown, blit=False)
    with atomic_path(path) as tmp:
        anim.save(str(tmp), writer=writer)
    return Path(path)


def _real(env) -> np.ndarray:
    n = np.shape(env.obstacles)[0]
    return np.ones(n, bool) if env.obstacle_mask is None else np.asarray(env.obstacle_mask, bool)
