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
from .batch.pool import batch_axes, env_axes
from .collision import path_clearance
from .planner import make_stepper
from .shortcut import DEFAULT_MARGIN, DEFAULT_PASSES, DEFAULT_SIZE, _resample, shortcut
from .types import Array, Env, Options, Params, Status, as_dtype

# The default portfolio for arbitrary maps (I-APF+): rows of (xi, eta, r, m, n_aux, n_adapt, c, tol, mirror),
# mirror 1: the set runs in the world mirrored about the start's y (see :func:`plan_portfolio`).
# Chosen by benchmarks/portfolio_train.py on a training suite (seed 7, 200 worlds, 432 candidates),
# never the evaluation suite (seed 2026): the first four greedy picks (a fifth moved the training p90
# by less than 0.01 and the median by less than 0.001; docs/any-map.md).
DEFAULT_PORTFOLIO = np.array(
    [
        [0.4, 2.0, 1.5, 1.0, 1.0, 1.0, 0.02, 0.01, 1.0],
        [0.4, 0.1, 4.0, 6.0, 3.0, 1.0, 0.05, 0.01, 0.0],
        [0.21, 0.1, 0.6, 1.0, 10.0, 1.0, 0.01, 0.01, 1.0],
        [0.4, 2.0, 0.6, 6.0, 3.0, 1.0, 0.01, 0.01, 0.0],
    ]
)


def default_gains(dtype=None) -> Params:
    """The gains of :data:`DEFAULT_PORTFOLIO` as a :class:`Params` of (K,) arrays."""
    dtype = dtype or jnp.zeros(()).dtype
    return Params(*(jnp.asarray(col, dtype) for col in DEFAULT_PORTFOLIO[:, : len(Params._fields)].T))


def default_mirror() -> np.ndarray:
    """(K,) bool: which sets of :data:`DEFAULT_PORTFOLIO` run in the mirrored world."""
    return DEFAULT_PORTFOLIO[:, len(Params._fields)] != 0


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
      top: reached runs per world recorded and shortcut (the shortest by D_trav);
        the default, 4, is every run of the default portfolio, as it was trained.
      size, passes, margin: the shortcut's (:func:`iapf_jax.shortcut.shortcut`).
      shortcut: False keeps the runs' own paths (resampled to ``size`` points).
    """

    top: int = 4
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


def _gain_sets(gains: Params, dtype) -> Params:
    """``gains`` with every leaf a (K,) array of ``dtype`` (scalars shared by the K sets)."""
    k = max((jnp.shape(x)[0] for x in gains if jnp.ndim(x) == 1), default=1)
    return Params(*(jnp.broadcast_to(jnp.asarray(x, dtype), (k,)) for x in gains))


def _mirror_flags(gains, mirror) -> np.ndarray:
    if mirror is None:
        k = len(DEFAULT_PORTFOLIO) if gains is None else jnp.shape(_gain_sets(gains, jnp.float32).xi)[0]
        return default_mirror() if gains is None else np.zeros(k, bool)
    return np.asarray(mirror, bool).reshape(-1)


def _mirrored(env: Env, sy, flip) -> Env:
    """``env`` (per run, leading axis R) with the runs ``flip`` (R,) reflected about y = ``sy`` (R,)."""

    def reflect(y, axes):
        f = flip.reshape((-1,) + (1,) * axes)
        return jnp.where(f, 2 * sy.reshape((-1,) + (1,) * axes) - y, y)

    obstacles = env.obstacles.at[..., 1].set(reflect(env.obstacles[..., 1], 1))
    return env._replace(goal=env.goal.at[:, 1].set(reflect(env.goal[:, 1], 0)), obstacles=obstacles)


def _run_all(starts, env, gains: Params, mirror: np.ndarray, options: Options, tol):
    """plan_batch of every world (W) with every gain set (K, from :func:`_gain_sets`), world-major.

    Returns (result, starts, params, env, mirrored) of the W K runs: ``env`` is
    the runs' own (per run when a set is mirrored), ``mirrored`` (W K,) bool.
    """
    w, k, dtype = starts.shape[0], jnp.shape(gains.xi)[0], starts.dtype
    runs_start = jnp.repeat(starts, k, axis=0)
    runs_params = Params(*(jnp.tile(x, w) for x in gains))
    if tol is not None:
        runs_params = runs_params._replace(tol=jnp.repeat(jnp.broadcast_to(jnp.asarray(tol, dtype), (w,)), k))
    runs_env = _repeat_env(env, w, k)
    flip = np.tile(mirror, w)
    if flip.any():  # every field per run, then the mirrored runs' worlds reflected
        full = {"goal": 2, "obstacles": 3, "obstacle_radius": 2, "robot_radius": 1, "obstacle_mask": 2}
        runs_env = Env._make(
            None if x is None else (x if jnp.ndim(x) == full[f] else jnp.broadcast_to(x, (w * k,) + jnp.shape(x)))
            for f, x in zip(Env._fields, runs_env)
        )
        runs_env = _mirrored(runs_env, runs_start[:, 1], jnp.asarray(flip))
    res = plan_batch(runs_start, runs_params, runs_env, dataclasses.replace(options, record=False))
    return res, runs_start, runs_params, runs_env, flip


def plan_portfolio(
    starts: Array,
    env: Env,
    gains: Params | None = None,
    options: Options = Options(method="iapf_plus"),
    settings: PortfolioOptions = PortfolioOptions(),
    tol=None,
    mirror=None,
) -> PortfolioResult:
    """Plans each world with every gain set of ``gains`` and keeps the shortest collision-free path.

    A mirrored set runs in the world reflected about the horizontal line
    through its start (y -> 2 y_start - y: obstacles and goal), and its path is
    reflected back. The auxiliary force v (eq 18) always turns the robot the
    same way in the world's frame (towards -y at an obstacle ahead), so a
    mirrored set goes round obstacles and along walls the other way: another
    homotopy class for the same gains.

    Args:
      starts: (2,) one start, or (W, 2) one per world.
      env: one :class:`Env` for every start, or W worlds (:func:`~iapf_jax.types.stack_envs`).
      gains: a :class:`Params` of (K,) arrays (scalars are shared); None:
        :func:`default_gains`.
      options: the runs' options (I-APF+ by default; ``record`` is ignored).
      settings: :class:`PortfolioOptions`.
      tol: (W,) goal tolerance per world, overriding ``gains.tol`` (None: the gains').
      mirror: (K,) bool, which sets run mirrored; None: :func:`default_mirror`
        with the default gains, no set mirrored with given ``gains``.

    Returns:
      a :class:`PortfolioResult` (W = 1 for a single start).
    """
    starts = jnp.asarray(starts)
    starts = starts[None] if starts.ndim == 1 else starts
    w = starts.shape[0]
    dtype = starts.dtype
    mirror = _mirror_flags(gains, mirror)
    gains = _gain_sets(default_gains(dtype) if gains is None else gains, dtype)
    if mirror.shape != (jnp.shape(gains.xi)[0],):
        raise ValueError(f"mirror: one flag per gain set ({jnp.shape(gains.xi)[0]}), got shape {mirror.shape}")
    tol = None if tol is None else jnp.broadcast_to(jnp.asarray(tol, dtype), (w,))
    groups = _buckets(env, w)
    if len(groups) == 1:
        return _plan_portfolio(starts, env, gains, mirror, options, settings, tol)
    # worlds of very different obstacle counts: each bucket padded to its own size (a padded obstacle
    # costs as much as a real one, and up to 32 the obstacle loop is unrolled, several times faster)
    parts = []
    for rows, n in groups:
        sub = jax.tree.map(lambda x, rows=rows: x[rows], env)
        sub = sub._replace(
            obstacles=sub.obstacles[:, :n],
            obstacle_radius=sub.obstacle_radius[:, :n],
            obstacle_mask=sub.obstacle_mask[:, :n],
        )
        parts.append(
            (
                rows,
                _plan_portfolio(
                    starts[rows], sub, gains, mirror, options, settings, None if tol is None else tol[rows]
                ),
            )
        )
    out = {
        f: np.zeros((w,) + getattr(parts[0][1], f).shape[1:], getattr(parts[0][1], f).dtype)
        for f in PortfolioResult._fields
    }
    for rows, res in parts:
        for f in PortfolioResult._fields:
            out[f][rows] = getattr(res, f)
    return PortfolioResult(**out)


# Obstacle counts worlds are padded to when plan_portfolio buckets them.
_BUCKETS = (8, 16, 32, 64, 128, 256)


def _buckets(env: Env, w: int) -> list[tuple[np.ndarray, int]]:
    """(world indices, obstacle count) per bucket of worlds (real obstacles first in every world)."""
    if not _per_world(env, w) or env.obstacle_mask is None:
        return [(np.arange(w), int(jnp.shape(env.obstacles)[-2]))]
    mask = np.asarray(env.obstacle_mask)
    n_max = mask.shape[1]
    if not np.all(np.sort(~mask, axis=1, kind="stable") == ~mask):  # padding not last: keep one group
        return [(np.arange(w), n_max)]
    real = mask.sum(axis=1)
    size = np.array([min(next((b for b in _BUCKETS if b >= r), n_max), n_max) for r in real])
    return [(np.flatnonzero(size == s), int(s)) for s in np.unique(size)]


def _plan_portfolio(starts, env, gains, mirror, options, settings, tol) -> PortfolioResult:
    """plan_portfolio of one bucket of worlds."""
    w, k = starts.shape[0], jnp.shape(gains.xi)[0]

    # 1. every world with every gain set, one batch (world-major: run w * k + j)
    res, runs_start, runs_params, runs_env, flip = _run_all(starts, env, gains, mirror, options, tol)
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
    runs = (runs_start, runs_params, runs_env, flip)
    pts, cnt, length = _candidates(runs, env, w, rows, worlds, *flat, options, settings)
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


def _recorded_run(start, params, env, options: Options):
    """``plan`` of one run with its trajectory, written as a scan whose outputs are the positions.

    ``Options.record`` writes each point into a buffer at the run's own step
    index: under ``vmap`` that is a scatter, which XLA:CPU may copy whole at
    every step. Here every lane emits its position at every iteration (a
    finished run stays where it stopped), so the stacked output is written at
    the loop index, the same for all lanes, in place. The trajectory is
    (options.max_steps + 1, 2), start first; points past ``steps`` repeat the last.
    """
    start, params, env = as_dtype(start, params, env)
    stepper = make_stepper(params, env, dataclasses.replace(options, record=False))

    def body(st, _):
        st = stepper.step(st)
        return st, jnp.stack([st.x, st.y])

    st, ys = jax.lax.scan(body, stepper.init(start), None, length=options.max_steps)
    return stepper.finish(st)._replace(trajectory=jnp.concatenate([start[None], ys]))


# Most candidate runs per compiled call; fewer are padded to a power of two (few compiled shapes).
_CHUNK = 256
# Shortest recording loop (a power of two, like every length: few compiled shapes).
_MIN_RECORD = 256


def _lanes(n: int) -> int:
    return min(_CHUNK, 1 << max(int(np.ceil(np.log2(max(n, 1)))), 3))


def _chunks(sel: np.ndarray):
    """``sel`` in pieces of at most _CHUNK, each padded (by repeating its last entry) to :func:`_lanes`."""
    for lo in range(0, len(sel), _CHUNK):
        part = sel[lo : lo + _CHUNK]
        yield part, np.concatenate([part, np.repeat(part[-1:], _lanes(len(part)) - len(part))])


def _candidates(runs, env, w, rows, worlds, reached, steps, options, settings):
    """(points (n, size, 2), count (n,), length (n,); inf where not a collision-free reached path) of runs ``rows``.

    ``runs``: (starts, params, env, mirrored) of every run, from :func:`_run_all`;
    ``env`` the worlds' own (W). A mirrored run is recorded in its mirrored
    world, its path reflected back, and that path checked again in the world.

    The runs are recorded grouped by their step count (each group's loop as
    long as its longest run, rounded up to a power of two), then shortcut in
    fixed-size chunks; the two are compiled apart, so the shortcut compiles
    once per obstacle count whatever the run lengths.
    """
    runs_start, runs_params, runs_env, flip = runs
    n_runs = runs_start.shape[0]
    n, size = len(rows), settings.size
    dtype = np.dtype(runs_start.dtype)
    pts = np.zeros((n, size, 2), dtype)
    cnt = np.zeros(n, np.int32)
    length = np.full(n, np.inf, dtype)
    live = np.flatnonzero(reached[rows])
    if not len(live):
        return pts, cnt, length
    loop = np.maximum(_MIN_RECORD, 1 << np.ceil(np.log2(np.maximum(steps[rows[live]], 1))).astype(int))
    sampled = np.zeros((n, size, 2), dtype)
    n_steps = np.zeros(n, np.int32)
    d_trav = np.full(n, np.inf, dtype)
    ok = np.zeros(n, bool)
    for max_steps in np.unique(loop):
        rec = dataclasses.replace(options, max_steps=int(max_steps))  # _recorded_run ignores record
        for part, pad in _chunks(live[loop == max_steps]):
            r = rows[pad]
            out = _record(
                runs_start[r], Params(*(x[r] for x in runs_params)), _take_env(runs_env, n_runs, r), rec, size
            )
            got = [np.asarray(x)[: len(part)] for x in out]
            sampled[part], n_steps[part], d_trav[part], ok[part] = got
    back = np.flatnonzero(flip[rows] & ok)  # mirrored runs: their paths reflected back into the world
    if len(back):
        sy = np.asarray(runs_start)[rows[back], 1]
        sampled[back, :, 1] = 2 * sy[:, None] - sampled[back, :, 1]
    # a run's own path, when it has at most `size` points, is kept whole: its resampled points are all of
    # its vertices with points spread between them, so the polyline is all `size` of them
    fits = n_steps + 1 <= size
    # a reflected path that is kept whole is checked again in the world (the reflections round)
    again = back[fits[back]]
    for part, pad in _chunks(again):
        clear = _clearance_many(jnp.asarray(sampled[pad]), _take_env(env, w, worlds[pad]))
        ok[part] &= np.asarray(clear)[: len(part)] > 0
    if not settings.shortcut:
        return sampled, np.full(n, size, np.int32), np.where(ok & fits, d_trav, np.inf)
    for part, pad in _chunks(np.flatnonzero(ok)):
        out = _shortcut_many(jnp.asarray(sampled[pad]), _take_env(env, w, worlds[pad]), settings)
        got_pts, got_cnt, got_len, sc_ok = (np.asarray(x)[: len(part)] for x in out)
        # the shortcut when it worked and is no longer; else the run's own path if it fits in `size` points
        use = sc_ok & (got_len <= d_trav[part])
        pts[part] = np.where(use[:, None, None], got_pts, sampled[part])
        cnt[part] = np.where(use, got_cnt, size)
        length[part] = np.where(use, got_len, np.where(fits[part], d_trav[part], np.inf))
    return pts, cnt, length


def score_gains(
    starts,
    env,
    gains: Params,
    options: Options = Options(method="iapf_plus"),
    settings: PortfolioOptions = PortfolioOptions(),
    tol=None,
    mirror=None,
) -> np.ndarray:
    """(W, K) polyline length of every world with every gain set (shortcut as in :func:`plan_portfolio`).

    inf where the run did not reach the goal or no collision-free path came of
    it. What ``benchmarks/portfolio_train.py`` chooses the default portfolio from.
    """
    starts = jnp.asarray(starts)
    mirror = _mirror_flags(gains, mirror)
    gains = _gain_sets(gains, starts.dtype)
    w, k = starts.shape[0], jnp.shape(gains.xi)[0]
    res, *runs = _run_all(starts, env, gains, mirror, options, tol)
    reached = np.asarray(res.status) == Status.REACHED
    rows = np.arange(w * k)
    _, _, length = _candidates(tuple(runs), env, w, rows, rows // k, reached, np.asarray(res.steps), options, settings)
    return length.reshape(w, k)


@functools.partial(jax.jit, static_argnames=("options", "size"))
def _record(starts, params, env, options: Options, size: int):
    """Per run: (its path resampled to ``size`` points (all vertices when it has no more), steps,
    D_trav, reached with a collision-free path (segment by segment))."""
    p_axes, e_axes = batch_axes(params, env)

    def one(s, p, e):
        r = _recorded_run(s, p, e, options)
        count = r.steps + 1
        ok = (r.status == Status.REACHED) & (path_clearance(r.trajectory, count, e) > 0)
        return _resample(r.trajectory, count, size), r.steps, r.d_trav, ok

    return jax.vmap(one, in_axes=(0, p_axes, e_axes))(starts, params, env)


@jax.jit
def _clearance_many(paths, env):
    """path_clearance of each (size, 2) path, all its points vertices."""
    return jax.vmap(lambda p, e: path_clearance(p, p.shape[0], e), in_axes=(0, env_axes(env)))(paths, env)


@functools.partial(jax.jit, static_argnames=("settings",))
def _shortcut_many(paths, env, settings: PortfolioOptions):
    """:func:`shortcut` of each (size, 2) resampled path (its points all kept as vertices)."""
    e_axes = env_axes(env)
    size = paths.shape[1]

    def one(p, e):
        sc = shortcut(p, size, e, size, settings.passes, settings.margin)
        return sc.points, sc.n_points, sc.length, sc.ok

    return jax.vmap(one, in_axes=(0, e_axes))(paths, env)
