"""A gain portfolio: K gain sets per world in one batch; the shortest collision-free reached path wins.

The batch engine makes trying many gains per map cheap: ``plan_portfolio``
runs every world with every gain set of the portfolio in one ``plan_batch``
call, records the ``top`` shortest reached runs of each world again (the same
runs, with their trajectory), shortcuts them (:mod:`iapf_jax.shortcut`),
checks every kept path segment by segment (:mod:`iapf_jax.collision`) and keeps
the shortest per world. :data:`DEFAULT_PORTFOLIO` was chosen by measurement on
a training suite (``benchmarks/portfolio_train.py``; docs/any-map.md).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .batch import plan_batch
from .batch.pool import batch_axes
from .collision import path_clearance
from .planner import plan
from .shortcut import DEFAULT_MARGIN, DEFAULT_PASSES, DEFAULT_SIZE, shortcut
from .types import Array, Env, Options, Params, Status

# The default portfolio for arbitrary maps (I-APF+): rows of (xi, eta, r, m, n_aux, n_adapt, c, tol).
# Chosen by benchmarks/portfolio_train.py on a training suite (seed 7), never the evaluation suite.
DEFAULT_PORTFOLIO = np.array(
    [
        [0.21, 2.0, 4.0, 6.0, 3.0, 1.0, 0.01, 0.01],
    ]
)


def default_gains(dtype=None) -> Params:
    """:data:`DEFAULT_PORTFOLIO` as a :class:`Params` of (K,) arrays."""
    dtype = dtype or jnp.zeros(()).dtype
    return Params(*(jnp.asarray(col, dtype) for col in DEFAULT_PORTFOLIO.T))


class PortfolioResult(NamedTuple):
    """The winner of each of W worlds (NumPy arrays).

    Attributes:
      status: (W,) int32: REACHED when a collision-free reached path was found;
        COLLIDED when runs reached the goal but none of their paths (segment
        by segment) was collision-free; else the status of gain set 0's run.
      points: (W, size, 2) the winning polyline (shortcut, or the run's own
        path resampled when shortcutting could not improve it), start first,
        its last point within tol of the goal; the rest repeats the last point.
      n_points: (W,) int32 vertices of the polyline.
      length: (W,) polyline length (inf when no path was found).
      d_trav: (W,) the winning run's own path length (D_trav).
      winner: (W,) int32 index of the winning gain set (-1: none reached).
      reached: (W, K) bool: which gain sets reached the goal.
      steps: (W, K) int32 steps of every run.
    """

    status: np.ndarray
    points: np.ndarray
    n_points: np.ndarray
    length: np.ndarray
    d_trav: np.ndarray
    winner: np.ndarray
    reached: np.ndarray
    steps: np.ndarray


@dataclasses.dataclass(frozen=True)
class PortfolioOptions:
    """Settings of :func:`plan_portfolio` (static).

    Attributes:
      top: reached runs per world recorded and shortcut (the shortest by D_trav).
      size, passes, margin: the shortcut's (:func:`iapf_jax.shortcut.shortcut`).
      shortcut: False keeps the runs' own paths (resampled to ``size`` points).
    """

    top: int = 3
    size: int = DEFAULT_SIZE
    passes: int = DEFAULT_PASSES
    margin: float = DEFAULT_MARGIN
    shortcut: bool = True


def _per_world(env: Env, w: int) -> bool:
    return jnp.ndim(env.obstacles) == 3 and jnp.shape(env.obstacles)[0] == w


def _repeat_env(env: Env, w: int, k: int) -> Env:
    """Each world's env repeated ``k`` times (world-major), or the shared env as it is."""
    if not _per_world(env, w):
        if jnp.ndim(env.goal) == 2:
            return env._replace(goal=jnp.repeat(env.goal, k, axis=0))
        return env
    return jax.tree.map(lambda x: jnp.repeat(x, k, axis=0), env)


def _take_env(env: Env, w: int, rows) -> Env:
    if _per_world(env, w):
        return jax.tree.map(lambda x: x[rows], env)
    if jnp.ndim(env.goal) == 2:
        return env._replace(goal=env.goal[rows])
    return env


def _run_all(starts, env, gains: Params, options: Options, tol):
    """plan_batch of every world (W) with every gain set (K), world-major; (result, starts, params) of the W K runs."""
    w, dtype = starts.shape[0], starts.dtype
    k = max((jnp.shape(x)[0] for x in gains if jnp.ndim(x) == 1), default=1)
    gains = Params(*(jnp.broadcast_to(jnp.asarray(x, dtype), (k,)) for x in gains))
    runs_start = jnp.repeat(starts, k, axis=0)
    runs_params = Params(*(jnp.tile(x, w) for x in gains))
    if tol is not None:
        runs_params = runs_params._replace(tol=jnp.repeat(jnp.broadcast_to(jnp.asarray(tol, dtype), (w,)), k))
    res = plan_batch(runs_start, runs_params, _repeat_env(env, w, k), dataclasses.replace(options, record=False))
    return res, runs_start, runs_params


def plan_portfolio(
    starts: Array,
    env: Env,
    gains: Params | None = None,
    options: Options = Options(method="iapf_plus"),
    settings: PortfolioOptions = PortfolioOptions(),
    tol=None,
) -> PortfolioResult:
    """Plans each world with every gain set of ``gains`` and keeps the shortest collision-free path.

    Args:
      starts: (2,) one start, or (W, 2) one per world.
      env: one :class:`Env` for every start, or W worlds (:func:`~iapf_jax.types.stack_envs`).
      gains: a :class:`Params` of (K,) arrays (scalars are shared); None:
        :func:`default_gains`.
      options: the runs' options (I-APF+ by default; ``record`` is ignored).
      settings: :class:`PortfolioOptions`.
      tol: (W,) goal tolerance per world, overriding ``gains.tol`` (None: the gains').

    Returns:
      a :class:`PortfolioResult` (W = 1 for a single start).
    """
    starts = jnp.asarray(starts)
    single = starts.ndim == 1
    starts = starts[None] if single else starts
    w = starts.shape[0]
    dtype = starts.dtype
    gains = default_gains(dtype) if gains is None else gains
    k = max((jnp.shape(x)[0] for x in gains if jnp.ndim(x) == 1), default=1)
    gains = Params(*(jnp.broadcast_to(jnp.asarray(x, dtype), (k,)) for x in gains))
    options = dataclasses.replace(options, record=False)

    # 1. every world with every gain set, one batch (world-major: run w * k + j)
    res, runs_start, runs_params = _run_all(starts, env, gains, options, tol)
    status = np.asarray(res.status).reshape(w, k)
    steps = np.asarray(res.steps).reshape(w, k)
    d_trav = np.asarray(res.d_trav).reshape(w, k)
    reached = status == Status.REACHED

    # 2. the `top` shortest reached runs of each world, recorded again and shortcut
    top = min(settings.top, k)
    order = np.argsort(np.where(reached, d_trav, np.inf), axis=1, kind="stable")[:, :top]
    rows = (np.arange(w)[:, None] * k + order).reshape(-1)
    worlds = np.repeat(np.arange(w), top)
    flat = (reached.reshape(-1), steps.reshape(-1))
    pts, cnt, length = _candidates(runs_start, runs_params, env, w, rows, worlds, *flat, options, settings)
    length = length.reshape(w, top)
    n, size = rows.shape[0], settings.size

    # 3. the shortest per world
    best = np.argmin(length, axis=1)
    found = np.isfinite(length[np.arange(w), best])
    pick = np.arange(w) * top + best
    winner = np.where(found, order[np.arange(w), best], -1).astype(np.int32)
    # no path: COLLIDED when runs reached the goal but no collision-free path came of them, else gain set 0's status
    out_status = np.where(found, int(Status.REACHED), np.where(reached.any(axis=1), int(Status.COLLIDED), status[:, 0]))
    result = PortfolioResult(
        status=out_status.astype(np.int32),
        points=pts.reshape(n, size, 2)[pick],
        n_points=np.where(found, cnt[pick], 0).astype(np.int32),
        length=np.where(found, length[np.arange(w), best], np.inf),
        d_trav=np.where(found, d_trav[np.arange(w), np.maximum(winner, 0)], np.inf),
        winner=winner,
        reached=reached,
        steps=steps,
    )
    return result


# Candidate runs recorded per call (memory: chunk x 2^ceil(log2(steps)) x 6 floats).
_CHUNK = 256


def _candidates(runs_start, runs_params, env, w, rows, worlds, reached, steps, options, settings):
    """(points (n, size, 2), count (n,), length (n,); inf where not a collision-free reached path) of runs ``rows``."""
    n, size = len(rows), settings.size
    pts = np.zeros((n, size, 2))
    cnt = np.zeros(n, np.int32)
    length = np.full(n, np.inf)
    live = np.flatnonzero(reached[rows])
    if not len(live):
        return pts, cnt, length
    longest = int(steps[rows[live]].max())
    max_steps = 1 << max(int(np.ceil(np.log2(max(longest, 1)))), 4)  # a power of two: few compiled sizes
    rec = dataclasses.replace(options, record=True, max_steps=max_steps)
    for lo in range(0, len(live), _CHUNK):
        sel = live[lo : lo + _CHUNK]
        width = _CHUNK if len(live) > _CHUNK else 1 << max(int(np.ceil(np.log2(len(sel)))), 3)  # few shapes
        pad = np.concatenate([sel, np.repeat(sel[-1:], width - len(sel))])
        r = rows[pad]
        p = Params(*(x[r] for x in runs_params))
        e = _take_env(env, w, worlds[pad])
        out = _record_and_shortcut(runs_start[r], p, e, rec, settings)
        got_pts, got_cnt, got_len, ok = (np.asarray(x)[: len(sel)] for x in out)
        pts[sel], cnt[sel] = got_pts, got_cnt
        length[sel] = np.where(ok, got_len, np.inf)
    return pts, cnt, length


def score_gains(
    starts,
    env,
    gains: Params,
    options: Options = Options(method="iapf_plus"),
    settings: PortfolioOptions = PortfolioOptions(),
    tol=None,
) -> np.ndarray:
    """(W, K) polyline length of every world with every gain set (shortcut as in :func:`plan_portfolio`).

    inf where the run did not reach the goal or no collision-free path came of
    it. What ``benchmarks/portfolio_train.py`` chooses the default portfolio from.
    """
    starts = jnp.asarray(starts)
    w, k = starts.shape[0], max((jnp.shape(x)[0] for x in gains if jnp.ndim(x) == 1), default=1)
    res, runs_start, runs_params = _run_all(starts, env, gains, options, tol)
    reached = np.asarray(res.status) == Status.REACHED
    rows = np.arange(w * k)
    _, _, length = _candidates(
        runs_start,
        runs_params,
        env,
        w,
        rows,
        rows // k,
        reached,
        np.asarray(res.steps),
        dataclasses.replace(options, record=False),
        settings,
    )
    return length.reshape(w, k)


@functools.partial(jax.jit, static_argnames=("options", "settings"))
def _record_and_shortcut(starts, params, env, options: Options, settings: PortfolioOptions):
    """Per candidate run: (polyline (size, 2), count, length, the recorded run reached collision-free).

    The polyline is the shortcut path; without ``settings.shortcut``, or when
    shortcutting fails (a resampled chord of the path is not clear by the
    margin), the candidate is kept only if its own path has at most ``size``
    points (then it is that path, padded).
    """
    p_axes, e_axes = batch_axes(params, env)
    size = settings.size

    def one(s, p, e):
        r = plan(s, p, e, options)
        count = r.steps + 1
        ok = (r.status == Status.REACHED) & (path_clearance(r.trajectory, count, e) > 0)
        traj = r.trajectory
        if traj.shape[0] < size:
            traj = jnp.concatenate([traj, jnp.broadcast_to(traj[-1], (size - traj.shape[0], 2))])
        own = jnp.where(
            jnp.arange(size, dtype=jnp.int32)[:, None] < count, traj[:size], traj[jnp.minimum(count, size) - 1]
        )
        own_fits = count <= size
        if not settings.shortcut:
            return own, count, r.d_trav, ok & own_fits
        sc = shortcut(r.trajectory, count, e, size, settings.passes, settings.margin)
        use = sc.ok & (sc.length <= r.d_trav)
        pts = jnp.where(use, sc.points, own)
        cnt = jnp.where(use, sc.n_points, count)
        length = jnp.where(use, sc.length, r.d_trav)
        return pts, cnt, length, ok & (use | own_fits)

    return jax.vmap(one, in_axes=(0, p_axes, e_axes))(starts, params, env)
