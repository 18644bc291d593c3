"""A gain portfolio: K gain sets per world in one batch; the shortest collision-free reached path wins.

The batch engine makes trying many gains per map cheap: ``plan_portfolio``
runs every world with every gain set of the portfolio in one batch that keeps
its runs' paths (:func:`~iapf_jax.batch.plan_batch_traced`), shortcuts the
paths of the ``top`` shortest reached runs of each world
(:mod:`iapf_jax.shortcut`; a run's own path, where it is the answer itself,
is checked segment by segment: :mod:`iapf_jax.collision`) and keeps the
shortest collision-free polyline per world (ranked after the shortcut's first
pass; only the winner gets the further passes). :data:`DEFAULT_PORTFOLIO` was
chosen by measurement on a training suite (``benchmarks/portfolio_train.py``;
docs/any-map.md).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from .batch import batch_devices, blocks_needed, host_trace, plan_batch_traced, trace_paths
from .batch.pool import batch_axes, env_axes
from .collision import path_is_clear
from .planner import make_stepper
from .shortcut import DEFAULT_MARGIN, DEFAULT_PASSES, DEFAULT_SIZE, Shortcut, _resample, refine, shortcut
from .types import ArrayLike, Env, Options, Params, Status, as_dtype, run_dtype

# The default portfolio for arbitrary maps (I-APF+): rows of (xi, eta, r, m, n_aux, n_adapt, c, tol, mirror),
# mirror 1: the set runs in the world mirrored about the start's y (see :func:`plan_portfolio`).
# Chosen by benchmarks/portfolio_train.py on a training suite (seed 7, 200 worlds, 720 candidates run
# with PORTFOLIO_OPTIONS), never the evaluation suite (seed 2026): a greedy pass that weighs path length
# against work (each 1,000 steps per world of batch and recording count as 0.03 of length ratio per
# world) and stops when no candidate pays for itself. Three sets with c = 0.1-0.2: training median
# 1.0055 and p90 1.072 at 0.61 k steps per world, against 1.0026 and 1.063 at 1.9 k for the previous
# default (three sets with c = 0.05, trapped test every 100 moves, weight 0.01; docs/any-map.md).
DEFAULT_PORTFOLIO = np.array(
    [
        [0.4, 2.0, 0.6, 1.0, 3.0, 1.0, 0.1, 0.01, 1.0],
        [0.21, 0.1, 1.5, 1.0, 10.0, 1.0, 0.2, 0.01, 0.0],
        [0.21, 0.1, 1.5, 6.0, 1.0, 1.0, 0.2, 0.01, 1.0],
    ]
)


# The runs' options of the portfolio: I-APF+ with the trapped test every 25 moves (the paper's
# planner keeps 100). At c = 0.2 a window of 100 moves is 20 units of travel, and a trapped run spent
# up to 100 moves before each of its 8 escapes; on the training suite the three c = 0.2 sets chosen
# with a window of 100 took 279 steps per world with 25 against 468 with 100, at the same success and
# p90. The default portfolio was then chosen with these options (benchmarks/portfolio_train.py scores
# with them).
PORTFOLIO_OPTIONS = Options(method="iapf_plus", trap_window=25)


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
      status: (W,) int32: REACHED when a collision-free path was found (a
        reached run's shortcut, or its own path checked segment by segment);
        COLLIDED when runs reached the goal but no collision-free path came of
        them; else the status of gain set 0's run.
      points: (W, size, 2) the winning polyline (shortcut, or the run's own
        path resampled when shortcutting could not improve it), start first,
        its last point within tol of the goal; the rest repeats the last point
        (zeros where no path was found).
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
      top: reached runs per world shortcut (the shortest by D_trav);
        the default, 4, is at least the 3 sets of the default portfolio, so
        every reached run is, as it was trained.
      size, passes, margin: the shortcut's (:func:`iapf_jax.shortcut.shortcut`); every
        candidate gets the first pass, and only each world's shortest after it
        the further ``passes - 1`` (:func:`iapf_jax.shortcut.refine`).
      shortcut: False keeps the runs' own paths (resampled to ``size`` points).
    """

    top: int = 4
    size: int = DEFAULT_SIZE
    passes: int = DEFAULT_PASSES
    margin: float = DEFAULT_MARGIN
    shortcut: bool = True

    def __post_init__(self):
        if self.top < 1 or self.passes < 1 or self.size < 2:
            raise ValueError(
                f"PortfolioOptions: top and passes must be >= 1 and size >= 2, got top={self.top}, "
                f"passes={self.passes}, size={self.size}"
            )


def _per_world(env: Env, w: int) -> bool:
    return np.ndim(env.obstacles) == 3 and np.shape(env.obstacles)[0] == w


def _host_inputs(starts: np.ndarray, env: Env, gains, tol) -> tuple[np.ndarray, Any, Params, Any]:
    """(starts (W, 2), env, gains (K,) each, tol (W,) or None) as NumPy arrays, every float in the dtype a
    run from ``starts`` runs in (``types.run_dtype``; JAX's: float64 is float32 without x64).

    The portfolio's host-side gathers, repeats and reflections are then NumPy
    indexing, not one eager JAX op per field and index.
    """
    dtype = run_dtype(starts)

    def host(x, field):
        if x is None:
            return None
        return np.asarray(x, bool if field == "obstacle_mask" else dtype)

    env = Env._make(host(x, f) for x, f in zip(env, Env._fields))
    tol = None if tol is None else np.broadcast_to(np.asarray(tol, dtype), (starts.shape[0],))
    return starts.astype(dtype, copy=False), env, _gain_sets(gains, dtype), tol


def _per_run(env: Env, fn) -> Any:  # an Env of NumPy fields
    """``fn`` applied to the per-run fields of ``env`` (leading axis; see ``env_axes``), the shared ones kept."""
    return Env._make(x if ax is None else fn(x) for x, ax in zip(env, env_axes(env)))


def _repeat_env(env: Env, k: int) -> Any:
    """Each world's fields repeated ``k`` times (world-major); shared fields as they are."""
    return _per_run(env, lambda x: np.repeat(x, k, axis=0))


def _every_per_run(env: Env, r: int) -> Any:  # an Env of NumPy fields
    """``env`` with every field per run: the shared ones broadcast to a leading axis of ``r`` (None kept)."""
    return Env._make(
        x if x is None or ax == 0 else np.broadcast_to(x, (r,) + np.shape(x)) for x, ax in zip(env, env_axes(env))
    )


def _first_slots(env, n: int) -> Any:  # an Env of NumPy fields, obstacles and mask per run
    """``env`` with only its first ``n`` obstacle slots (per-run obstacles, radii and mask)."""
    return env._replace(
        obstacles=env.obstacles[:, :n],
        obstacle_radius=env.obstacle_radius[:, :n],
        obstacle_mask=env.obstacle_mask[:, :n],
    )


def _take_env(env: Env, rows) -> Any:
    """The rows ``rows`` of ``env``'s per-run fields; shared fields as they are."""
    return _per_run(env, lambda x: x[rows])


def _gain_sets(gains, dtype) -> Params:
    """``gains`` (a :class:`Params`, or its fields in order) with every leaf a (K,) NumPy array of ``dtype``
    (scalars shared by the K sets)."""
    k = max((np.shape(x)[0] for x in gains if np.ndim(x) == 1), default=1)
    return Params._make(np.broadcast_to(np.asarray(x, dtype), (k,)) for x in gains)


def _mirror_flags(mirror, k: int) -> np.ndarray:
    """(K,) bool mirror flags: ``mirror`` (checked: one per gain set), or none mirrored when None."""
    flags = np.zeros(k, bool) if mirror is None else np.asarray(mirror, bool).reshape(-1)
    if flags.shape != (k,):
        raise ValueError(f"mirror: one flag per gain set ({k}), got shape {flags.shape}")
    return flags


def _mirrored(env: Env, sy, flip) -> Env:
    """``env`` (per run, leading axis R; NumPy) with the runs ``flip`` (R,) reflected about y = ``sy`` (R,)."""

    def reflect(y, axes):
        f = flip.reshape((-1,) + (1,) * axes)
        return np.where(f, 2 * sy.reshape((-1,) + (1,) * axes) - y, y)

    obstacles = env.obstacles.copy()
    obstacles[..., 1] = reflect(env.obstacles[..., 1], 1)
    goal = env.goal.copy()
    goal[:, 1] = reflect(env.goal[:, 1], 0)
    return env._replace(goal=goal, obstacles=obstacles)


def _run_all(starts, env, gains: Params, mirror: np.ndarray, options: Options, tol):
    """plan_batch_traced of every world (W) with every gain set (K, from :func:`_gain_sets`), world-major.

    ``starts``, ``env``, ``gains`` and ``tol`` are NumPy (:func:`_host_inputs`).
    Returns (result, starts, params, env, mirrored, trace) of the W K runs:
    ``result`` is the batch's; ``trace`` its paths, on the host
    (:func:`~iapf_jax.batch.host_trace`); the rest NumPy, ``env`` the runs'
    own (per run when a set is mirrored), ``mirrored`` (W K,) bool.
    """
    w, k = starts.shape[0], np.shape(gains.xi)[0]
    runs_start = np.repeat(starts, k, axis=0)
    runs_params = Params._make(np.tile(x, w) for x in gains)
    if tol is not None:
        runs_params = Params(**{**runs_params._asdict(), "tol": np.repeat(tol, k)})
    runs_env = _repeat_env(env, k)
    flip = np.tile(mirror, w)
    if flip.any():  # every field per run, then the mirrored runs' worlds reflected
        runs_env = _mirrored(_every_per_run(runs_env, w * k), runs_start[:, 1], flip)
    devs = _batch_devices(w * k)
    per_device = -(-w * k // len(batch_devices(w * k, devs)))
    res, _, trace = plan_batch_traced(
        runs_start,
        runs_params,
        runs_env,
        dataclasses.replace(options, record=False),
        capacity=min(per_device * _TRACE_BLOCKS_PER_RUN, _TRACE_MAX_BLOCKS),
        lanes=_batch_lanes(per_device),
        segment=_TRACE_SEGMENT,
        devices=devs,
    )
    return res, runs_start, runs_params, runs_env, flip, host_trace(trace)


# On CPU host devices a portfolio batch is split over the devices from this many runs per device.
# plan_batch's own rule (256, measured on short E6 float32 runs) keeps most buckets on one device, but a
# portfolio's runs are long I-APF+ runs over up to 64 obstacles: on the training suite, float64, 2 host
# devices on 2 cores, two devices ran its buckets of 75-225 runs 1.45-1.7x faster than one, and 105 runs
# of 57 obstacles at the same speed. Other platforms keep plan_batch's rule (not measured there).
_BATCH_RUNS_PER_DEVICE = 32


# The batch keeps its runs' paths (plan_batch_traced) in blocks of this many steps, this many blocks per
# run on average (a run of up to 255 moves takes 16), at most _TRACE_MAX_BLOCKS per device (64 MB in
# float64); a run whose blocks did not fit is recorded again (_record).
_TRACE_SEGMENT = 16
_TRACE_BLOCKS_PER_RUN = 16
_TRACE_MAX_BLOCKS = 1 << 18


# Pool width per device of a portfolio batch: 16 lanes, 32 from 256 runs per device. plan_batch's own widths
# (512-1,024, for sweeps of 10^4-10^5 runs) hold every run of a portfolio bucket at once, so the slowest run
# of each bucket sets its time (lane use 0.3-0.6 on the training suite); a narrow pool refills. Measured,
# float64, 2 host devices on 2 cores: 200 training worlds, 16 lanes against the default, 59 against 100-113
# ms for the batch; the same worlds five times over, batch 0.18 s with 32 lanes, 0.20-0.23 with 16, 0.20-0.24
# with 64 and 0.25-0.32 with 8.
_BATCH_LANES = (16, 32)
_BATCH_WIDE_FROM = 256


def _batch_lanes(runs_per_device: int) -> int:
    """Pool width per device of a portfolio batch of ``runs_per_device`` runs per device (see _BATCH_LANES)."""
    return _BATCH_LANES[runs_per_device >= _BATCH_WIDE_FROM]


def _batch_devices(runs: int):
    """The devices a portfolio batch of ``runs`` runs is split over (None: plan_batch's own choice)."""
    devs = jax.devices()
    split = len(devs) > 1 and devs[0].platform == "cpu" and runs >= _BATCH_RUNS_PER_DEVICE * len(devs)
    return tuple(devs) if split else None


def plan_portfolio(
    starts: ArrayLike,
    env: Env,
    gains: Params | None = None,
    options: Options = PORTFOLIO_OPTIONS,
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
      options: the runs' options (:data:`PORTFOLIO_OPTIONS` by default: I-APF+, the trapped
        test every 25 moves; ``record`` is ignored).
      settings: :class:`PortfolioOptions`.
      tol: (W,) goal tolerance per world, overriding ``gains.tol`` (None: the gains').
      mirror: (K,) bool, which sets run mirrored; None: :func:`default_mirror`
        with the default gains, no set mirrored with given ``gains``.

    Returns:
      a :class:`PortfolioResult` (W = 1 for a single start).
    """
    starts = np.asarray(jnp.asarray(starts))
    starts = starts[None] if starts.ndim == 1 else starts
    if gains is None:  # the default portfolio, with its own mirror flags unless given
        gains, mirror = default_gains(run_dtype(starts)), default_mirror() if mirror is None else mirror
    starts, env, gains, tol = _host_inputs(starts, env, gains, tol)
    w = starts.shape[0]
    mirror = _mirror_flags(mirror, np.shape(gains.xi)[0])
    # worlds of very different obstacle counts: each bucket padded to its own size (a padded obstacle
    # costs as much as a real one, and up to 32 the obstacle loop is unrolled, several times faster);
    # a bucket of many worlds in calls of at most _MAX_WORLDS (each batch's paths fit its trace)
    pieces = [
        (rows[lo : lo + _MAX_WORLDS], n) for rows, n in _buckets(env, w) for lo in range(0, len(rows), _MAX_WORLDS)
    ]
    if len(pieces) == 1:
        return _plan_portfolio(starts, env, gains, mirror, options, settings, tol)
    parts = []
    for rows, n in pieces:
        sub = _take_env(env, rows)
        if _per_world(env, w) and env.obstacle_mask is not None:
            sub = _first_slots(sub, n)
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


# Most worlds per batch: with 3 gain sets, 8,192 worlds are 12,288 runs per device of 2, whose paths take
# about 200,000 trace blocks (16 per run) of the 2^18 a device holds; more worlds are planned in several calls.
_MAX_WORLDS = 8192
# Obstacle counts worlds are padded to when plan_portfolio buckets them.
_BUCKETS = (8, 16, 32, 64, 128, 256)


def _buckets(env: Env, w: int) -> list[tuple[np.ndarray, int]]:
    """(world indices, obstacle count) per bucket of worlds (real obstacles first in every world)."""
    if not _per_world(env, w) or env.obstacle_mask is None:
        return [(np.arange(w), int(np.shape(env.obstacles)[-2]))]
    mask = np.asarray(env.obstacle_mask)
    n_max = mask.shape[1]
    if not np.all(np.sort(~mask, axis=1, kind="stable") == ~mask):  # padding not last: keep one group
        return [(np.arange(w), n_max)]
    real = mask.sum(axis=1)
    size = np.array([min(next((b for b in _BUCKETS if b >= r), n_max), n_max) for r in real])
    return [(np.flatnonzero(size == s), int(s)) for s in np.unique(size)]


def _plan_portfolio(starts, env, gains, mirror, options, settings, tol) -> PortfolioResult:
    """plan_portfolio of one bucket of worlds."""
    w, k = starts.shape[0], np.shape(gains.xi)[0]

    # 1. every world with every gain set, one batch (world-major: run w * k + j)
    res, runs_start, runs_params, runs_env, flip, trace = _run_all(starts, env, gains, mirror, options, tol)
    status = np.asarray(res.status).reshape(w, k)
    steps = np.asarray(res.steps).reshape(w, k)
    d_trav = np.asarray(res.d_trav).reshape(w, k)
    reached = status == Status.REACHED

    # 2. the `top` shortest reached runs of each world: their paths shortcut (or checked, where kept as they are)
    top = min(settings.top, k)
    order = np.argsort(np.where(reached, d_trav, np.inf), axis=1, kind="stable")[:, :top]
    rows = (np.arange(w)[:, None] * k + order).reshape(-1)
    worlds = np.repeat(np.arange(w), top)
    runs = (runs_start, runs_params, runs_env, flip, trace)
    pts, cnt, length = _candidates(runs, env, rows, worlds, res, options, settings, groups=worlds)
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


# Most candidate runs per compiled call; fewer are padded to a power of two (few compiled shapes).
_CHUNK = 256
# Steps per recording call: a chunk of runs is recorded by calling one compiled segment of this
# many steps as often as its longest run needs (known from the batch, rounded up to a power of two
# of segments), so one program per obstacle count serves every run length.
_RECORD_SEGMENT = 32


def _record_segments(steps: np.ndarray, max_steps: int) -> np.ndarray:
    """Recording segments for runs of ``steps`` steps: enough for steps + 1 step calls (the call after
    the last step decides the status), rounded up to a power of two, at most what max_steps + 1 calls need."""
    return np.minimum(_pow2(blocks_needed(steps, _RECORD_SEGMENT)), -(-(max_steps + 1) // _RECORD_SEGMENT))


def _lanes(n: int) -> int:
    """Lanes of a chunk of ``n`` runs: a power of two, 8 to _CHUNK."""
    return min(_CHUNK, max(int(_pow2(n)), 8))


def _chunks(sel: np.ndarray):
    """``sel`` in pieces of at most _CHUNK, each padded (by repeating its last entry) to :func:`_lanes`."""
    for lo in range(0, len(sel), _CHUNK):
        part = sel[lo : lo + _CHUNK]
        yield part, np.concatenate([part, np.repeat(part[-1:], _lanes(len(part)) - len(part))])


def _candidates(runs, env, rows, worlds, res, options, settings, groups=None):
    """(points (n, size, 2), count (n,), length (n,); inf where not a collision-free reached path) of runs ``rows``.

    ``runs``: (starts, params, env, mirrored, trace) of every run, from
    :func:`_run_all`; ``res`` their batch result; ``env`` the worlds' own (W).
    A mirrored run's path is in its mirrored world, and is reflected back
    before it is checked (in the world).

    A run's path comes from the batch's trace; a run whose blocks did not fit
    is recorded again (:func:`_record`), in chunks of runs of like step
    counts. Each path is resampled and shortcut, in chunks. A shortcut is
    collision-free by construction (every segment it keeps was tested), so a
    run's own path is checked segment by segment only where it would be the
    candidate itself (the shortcut failed or came out longer, and the path
    fits in ``size`` points; every path when ``settings.shortcut`` is False;
    a recorded run's always). A run whose own path clips a disc between two
    steps can so still give a clear shortcut. The candidate is the shortcut
    where it worked and is no longer than the run's own path; else that path
    if it fits and is clear; else the shortcut if it worked. The
    shortcut's first pass runs for every candidate, its further passes
    (:func:`~iapf_jax.shortcut.refine`) only for the shortest candidate of
    each of ``groups`` ((n,) ids; None: each candidate its own group), where
    that is a shortcut: a pass never lengthens a polyline, so it stays the
    shortest of its group, and the other candidates keep their first pass's
    length. The resampling
    compiles once per obstacle count, chunk width and power of two of the
    path length (the checks once more); the shortcut's first pass and its
    further passes once each per near-obstacle width (:func:`_near_obstacles`)
    and chunk width; the recording segment once per obstacle count and chunk
    width.
    """
    runs_start, runs_params, runs_env, flip, trace = runs
    reached = np.asarray(res.status).reshape(-1) == Status.REACHED
    steps = np.asarray(res.steps).reshape(-1)
    n, size = len(rows), settings.size
    dtype = np.dtype(runs_start.dtype)
    pts = np.zeros((n, size, 2), dtype)
    cnt = np.zeros(n, np.int32)
    length = np.full(n, np.inf, dtype)
    live = np.flatnonzero(reached[rows])
    if not len(live):
        return pts, cnt, length
    sampled = np.zeros((n, size, 2), dtype)
    n_steps = steps[rows].astype(np.int32)
    d_trav = np.asarray(res.d_trav).reshape(-1)[rows].astype(dtype)
    ok = np.zeros(n, bool)  # a candidate: a reached run whose whole path is known
    checked = np.zeros(n, bool)  # its own path checked segment by segment ...
    clear = np.zeros(n, bool)  # ... and found clear

    def traced(sel):  # (part, part padded, their paths from the trace, whole) of the candidates sel
        blocks = _pow2(blocks_needed(steps[rows[sel]], _TRACE_SEGMENT))
        for n_blk in np.unique(blocks).tolist():  # grouped by blocks (a power of two): one check shape each
            for part, pad in _chunks(sel[blocks == n_blk]):
                r = rows[pad]
                traj, got = trace_paths(trace, r, runs_start[r], steps[r], n_blk)
                _reflect_back(traj, flip[r], runs_start[r])
                yield part, pad, traj, got[: len(part)]

    # paths from the trace, resampled; checked segment by segment only where they may be the answer
    # themselves (below): a shortcut is clear by construction (every segment it keeps was tested)
    for part, pad, traj, got in traced(live):
        s_pts, is_clear = _check(traj, steps[rows[pad]], _take_env(env, worlds[pad]), size, not settings.shortcut)
        sampled[part] = s_pts[: len(part)]
        ok[part] = got
        checked[part], clear[part] = not settings.shortcut, is_clear[: len(part)]
    # the runs whose blocks did not fit: recorded again, in groups of the recording segments they need
    again = live[~ok[live]]
    group = _record_segments(steps[rows[again]], options.max_steps)
    for n_seg in np.unique(group).tolist():
        for part, pad in _chunks(again[group == n_seg]):
            r = rows[pad]
            p_r = Params(*(x[r] for x in runs_params))
            worlds_r = _take_env(env, worlds[pad])
            traj, r_steps, r_trav, r_reached = _record(
                runs_start[r], p_r, _take_env(runs_env, r), flip[r], options, n_seg
            )
            s_pts, is_clear = _check(traj, r_steps, worlds_r, size, True)
            sampled[part], n_steps[part], d_trav[part] = s_pts[: len(part)], r_steps[: len(part)], r_trav[: len(part)]
            ok[part] = r_reached[: len(part)]
            checked[part], clear[part] = True, is_clear[: len(part)]
    # a run's own path, when it has at most `size` points, is kept whole: its resampled points are all of
    # its vertices with points spread between them, so the polyline is all `size` of them
    fits = n_steps + 1 <= size
    if not settings.shortcut:
        own = ok & clear & fits
        return np.where(own[:, None, None], sampled, 0), np.where(own, size, 0), np.where(own, d_trav, np.inf)
    sc_ok = np.zeros(n, bool)
    cand = np.flatnonzero(ok)
    first_pass = dataclasses.replace(settings, passes=1)
    near, n_near = _near_obstacles(sampled[cand], _take_env(env, worlds[cand]), settings.margin)
    # grouped by their near obstacles, rounded up to a power of two (one compiled shape each)
    widths = np.minimum(_pow2(np.maximum(n_near, _MIN_NEAR)), near.obstacles.shape[1])

    def by_width(at):  # (part, part padded, their near worlds) of the candidates cand[at], chunked by width
        for width in np.unique(widths[at]).tolist():
            for part, pad in _chunks(at[widths[at] == width]):  # positions in cand
                yield cand[part], cand[pad], _first_slots(_take_env(near, pad), width)

    for part, pad, sub in by_width(np.arange(len(cand))):
        out = _shortcut_many(sampled[pad], sub, first_pass, _record_devices(len(pad)))
        pts[part], cnt[part], length[part], sc_ok[part] = (np.asarray(x)[: len(part)] for x in out)
    # the shortcut where it worked and is no longer than the run's own path; else that path if it fits in
    # `size` points and is clear (checked segment by segment now, if not yet); else the shortcut if it worked
    better = sc_ok & (length <= d_trav)
    again = np.flatnonzero(ok & ~better & fits & ~checked)
    for part, pad, traj, _ in traced(again):
        clear[part] = np.asarray(_check(traj, steps[rows[pad]], _take_env(env, worlds[pad]), size, True)[1])[
            : len(part)
        ]
    own = ok & ~better & fits & clear
    pts[own], cnt[own], length[own] = sampled[own], size, d_trav[own]
    none = ~(better | own | sc_ok)
    pts[none], cnt[none], length[none] = 0, 0, np.inf
    # the further passes: the shortest candidate of each group, where it is a shortcut
    g = np.arange(n) if groups is None else np.asarray(groups)
    by = np.lexsort((length, g))  # by group, then length (stable: the first of equal lengths, as argmin)
    head = by[np.r_[True, g[by][1:] != g[by][:-1]]]
    grow = head[(sc_ok & ~own)[head]]  # its answer is its shortcut (`better` ones included)
    if settings.passes > 1:
        for part, pad, sub in by_width(np.searchsorted(cand, grow)):  # positions in cand: cand is sorted
            got = _refine_many(pts[pad], cnt[pad], sub, settings, _record_devices(len(pad)))
            pts[part], cnt[part], length[part] = (np.asarray(x)[: len(part)] for x in got)
    return pts, cnt, length


# Fewest obstacle slots a shortcut chunk is compiled for (fewer near obstacles are padded to this many).
_MIN_NEAR = 4


def _near_obstacles(paths: np.ndarray, env, margin: float):
    """(each path's world with its near obstacles first, their count (P,)): an :class:`Env` of NumPy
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
    env = _every_per_run(env, p)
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


def score_gains(
    starts,
    env,
    gains: Params,
    options: Options = PORTFOLIO_OPTIONS,
    settings: PortfolioOptions = PortfolioOptions(),
    tol=None,
    mirror=None,
    with_steps: bool = False,
):
    """(W, K) polyline length of every world with every gain set, each shortcut with every pass.

    (:func:`plan_portfolio` gives the passes after the first only to each
    world's shortest candidate after the first; its winner's length is this
    one's for the same gain set.)

    inf where the run did not reach the goal or no collision-free path came of
    it. What ``benchmarks/portfolio_train.py`` chooses the default portfolio from.
    With ``with_steps``, returns (length, steps): steps (W, K) int are the
    moves of each run, reached or not (what the portfolio's batch pays for it).
    """
    starts, env, gains, tol = _host_inputs(np.asarray(jnp.asarray(starts)), env, gains, tol)
    w, k = starts.shape[0], np.shape(gains.xi)[0]
    mirror = _mirror_flags(mirror, k)
    res, *runs = _run_all(starts, env, gains, mirror, options, tol)
    rows = np.arange(w * k)
    steps = np.asarray(res.steps)
    _, _, length = _candidates(tuple(runs), env, rows, rows // k, res, options, settings)
    return (length.reshape(w, k), steps.reshape(w, k)) if with_steps else length.reshape(w, k)


def _record(starts, params, env, flip, options: Options, n_seg: int):
    """Runs the L runs again with their trajectory (L a power of two), ``n_seg`` segments.

    ``env``: the runs' own worlds (mirrored where ``flip`` (L,)). Returns NumPy
    arrays: the paths (L, n_seg _RECORD_SEGMENT, 2), start first, reflected
    back where ``flip``, padded with the final position; steps, D_trav, and
    whether each run reached the goal. The same runs as the batch's: the step is
    the same step, so in float64 without FMA the same bits; with FMA
    (``--planner best``) a separate program may round otherwise, and a long
    run may then end elsewhere (its path is checked on its own; a run still
    running after ``n_seg`` segments, which the caller's count rules out unless
    rounding differs from the batch's, is not REACHED and so not kept).
    """
    devs = _record_devices(starts.shape[0])
    opts = dataclasses.replace(options, record=False)
    parts = [starts[:, None]]
    # placed on the devices once, as the calls below take them: every segment call reads them again
    p_axes, e_axes = batch_axes(params, env)
    placed, params, env = _placed(starts, 0, devs), _placed(params, p_axes, devs), _placed(env, e_axes, devs)
    st = _rec_init(placed, params, env, opts, devs)
    for _ in range(n_seg):  # dispatched without waiting: the segment count is known
        st, ys = _rec_segment(st, params, env, opts, devs)
        parts.append(ys)
    traj = np.concatenate([np.asarray(x) for x in parts], axis=1)  # (L, 1 + segments * _RECORD_SEGMENT, 2), start first
    traj = traj[:, :-1]  # the last call's position: a run this recording reaches the goal in has stopped before
    _reflect_back(traj, flip, starts)
    steps, status, d_trav = (np.asarray(x) for x in _rec_finish(st, params, env, opts, devs))
    return traj, steps, d_trav, status == Status.REACHED


def _reflect_back(traj: np.ndarray, flip: np.ndarray, starts: np.ndarray) -> None:
    """The mirrored runs' paths ``traj`` (L, T, 2) reflected back into their world (about their start's y), in place."""
    traj[flip, :, 1] = 2 * starts[flip, 1][:, None] - traj[flip, :, 1]


def _pow2(x) -> np.ndarray:
    """``x`` (ints >= 1) rounded up to powers of two."""
    return 1 << np.ceil(np.log2(np.maximum(np.asarray(x), 1))).astype(np.int64)


def _check(traj: np.ndarray, steps: np.ndarray, world, size: int, check: bool) -> tuple[np.ndarray, np.ndarray]:
    """(the paths ``traj[:, :steps + 1]`` (L, T, 2) resampled to ``size`` points, whether each is clear of
    ``world``; without ``check``, not checked: all True), NumPy; ``traj`` padded to a power of two of T
    (one compiled shape each)."""
    t_pad = int(_pow2(traj.shape[1]))
    if t_pad > traj.shape[1]:
        traj = np.concatenate([traj, np.repeat(traj[:, -1:], t_pad - traj.shape[1], axis=1)], axis=1)
    sampled, ok = _rec_check(traj, steps + 1, world, size, check, _record_devices(traj.shape[0]))
    return np.asarray(sampled), np.asarray(ok)


def _record_devices(lanes: int) -> tuple:
    """The devices a chunk of ``lanes`` runs is split over: all of them when each gets 8 or more."""
    devs = jax.devices()
    return tuple(devs) if len(devs) > 1 and lanes % len(devs) == 0 and lanes // len(devs) >= 8 else tuple(devs[:1])


def _spec(ax) -> P:
    """The lane split of a leaf whose axis (``batch_axes``) is ``ax``: axis 0 over the devices, or whole."""
    return P("lanes") if ax == 0 else P()


@functools.lru_cache(maxsize=8)
def _mesh(devs: tuple) -> Mesh:
    return Mesh(np.array(devs), ("lanes",))


def _placed(tree, axes, devs: tuple):
    """``tree``'s leaves on ``devs`` as :func:`_lanes_map` reads them: axis 0 split where ``axes`` is 0,
    the rest whole on every device (one device: there)."""
    if len(devs) == 1:  # uncommitted, like the batch's inputs (jax.default_device decides)
        return jax.tree.map(jax.device_put, tree)
    mesh = _mesh(devs)

    def put(x, ax):
        return x if x is None else jax.device_put(x, NamedSharding(mesh, _spec(ax)))

    return jax.tree.map(put, tree, axes, is_leaf=lambda x: x is None)


def _lanes_map(fn, devs, args, axes):
    """``fn(*args)`` with axis 0 of the ``axes == 0`` leaves split over ``devs`` (``shard_map``,
    no communication); every output is per lane."""
    if len(devs) == 1:
        return fn(*args)
    mesh = _mesh(devs)
    specs = jax.tree.map(_spec, axes, is_leaf=lambda x: x is None)
    return jax.shard_map(fn, mesh=mesh, in_specs=specs, out_specs=P("lanes"), check_vma=False)(*args)


def _per_lane(one, devs, st, params, env):
    """``one(st, params, env)`` of each lane (``vmap``; the lanes split over ``devs``), ``st`` per lane."""
    p_axes, e_axes = batch_axes(params, env)
    st_axes = jax.tree.map(lambda _: 0, st)

    def local(st, p, e):
        return jax.vmap(one, in_axes=(st_axes, p_axes, e_axes))(st, p, e)

    return _lanes_map(local, devs, (st, params, env), (st_axes, p_axes, e_axes))


def _stepper(q, params, env, options: Options):
    """One lane's stepper, in the dtype of its position ``q``."""
    return make_stepper(*as_dtype(q, params, env)[1:], options)


@functools.partial(jax.jit, static_argnames=("options", "devs"))
def _rec_init(starts, params, env, options: Options, devs):
    return _per_lane(lambda s, p, e: _stepper(s, p, e, options).init(s), devs, starts, params, env)


@functools.partial(jax.jit, static_argnames=("options", "devs"))
def _rec_segment(st, params, env, options: Options, devs):
    """_RECORD_SEGMENT steps of every lane: (state, positions (L, _RECORD_SEGMENT, 2)); a stopped run stays put."""

    def one(st, p, e):
        step = _stepper(st.q, p, e, options).step

        def body(st, _):
            st = step(st)
            return st, jnp.stack([st.x, st.y])

        return jax.lax.scan(body, st, None, length=_RECORD_SEGMENT)

    return _per_lane(one, devs, st, params, env)


@functools.partial(jax.jit, static_argnames=("options", "devs"))
def _rec_finish(st, params, env, options: Options, devs):
    def one(st, p, e):
        r = _stepper(st.q, p, e, options).finish(st)
        return r.steps, r.status, r.d_trav

    return _per_lane(one, devs, st, params, env)


@functools.partial(jax.jit, static_argnames=("size", "check", "devs"))
def _rec_check(traj, count, env, size: int, check: bool, devs):
    """Per run: (the path ``traj[:count]`` resampled to ``size`` points, whether it is clear of ``env``; all
    True without ``check``); the runs split over ``devs``."""
    e_axes = env_axes(env)

    def one(t, c, e):
        return _resample(t, c, size), path_is_clear(t, c, e) if check else jnp.bool_(True)

    def local(traj, count, env):
        return jax.vmap(one, in_axes=(0, 0, e_axes))(traj, count, env)

    return _lanes_map(local, devs, (traj, count, env), (0, 0, e_axes))


@functools.partial(jax.jit, static_argnames=("settings", "devs"))
def _refine_many(points, n_points, env, settings: PortfolioOptions, devs):
    """:func:`~iapf_jax.shortcut.refine` of each shortcut ((size, 2) points, n_points) by
    ``settings.passes - 1`` passes: (points, n_points, length); split over ``devs``."""
    e_axes = env_axes(env)

    def one(p, k, e):
        sc = refine(Shortcut(p, k, jnp.zeros((), p.dtype), jnp.bool_(True)), e, settings.passes - 1, settings.margin)
        return sc.points, sc.n_points, sc.length

    def local(points, n_points, env):
        return jax.vmap(one, in_axes=(0, 0, e_axes))(points, n_points, env)

    return _lanes_map(local, devs, (points, n_points, env), (0, 0, e_axes))


@functools.partial(jax.jit, static_argnames=("settings", "devs"))
def _shortcut_many(paths, env, settings: PortfolioOptions, devs):
    """:func:`shortcut` of each (size, 2) resampled path (its points all kept as vertices); the paths split
    over ``devs``."""
    e_axes = env_axes(env)
    size = paths.shape[1]

    def one(p, e):
        sc = shortcut(p, size, e, size, settings.passes, settings.margin)
        return sc.points, sc.n_points, sc.length, sc.ok

    def local(paths, env):
        return jax.vmap(one, in_axes=(0, e_axes))(paths, env)

    return _lanes_map(local, devs, (paths, env), (0, e_axes))
