"""The portfolio's candidates: reached runs' paths made into collision-free polylines, by named stages.

A candidate is one reached run of a world. Its path comes from the batch's
trace (:func:`paths_from_trace`), or, where its blocks did not fit, from a
second recording (:func:`record_again`). A shortcut is collision-free by
construction (every segment it keeps was tested), so a run's own path is
checked segment by segment only where it would be the candidate itself
(:func:`choose`); the shortcut's further passes go to each world's shortest
candidate only (:func:`refine_winners`: a pass never lengthens a polyline).
The stages read and write one :class:`Candidates` record.

The compiled pieces (the resampling and check, the shortcut passes, the
recording) are the :class:`Stages`, replaceable as a whole or one by one, e.g.
to count or to fail them in a test.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..batch import blocks_needed, plan_batch_traced, trace_paths
from ..batch.record import record, record_segments
from ..batch.shard import split_devices, split_map
from ..collision import path_is_clear
from ..layout import env_axes, first_slots, take_rows, unmirror_paths
from ..programs import stored_jit
from ..shortcut import Shortcut, refine, resample, shortcut
from ..types import Options, Params, Status
from ..util import pow2
from .near import near_obstacles
from .options import PortfolioOptions
from .runs import Runs

__all__ = ["Candidates", "Stages", "candidates", "check_paths", "refine_paths", "shortcut_paths"]

# Most candidates per compiled call; fewer are padded to a power of two (few compiled shapes).
_CHUNK = 256
# Fewest obstacle slots a shortcut chunk is compiled for (fewer near obstacles are padded to this many).
_MIN_NEAR = 4


def check_paths(
    traj: np.ndarray, steps: np.ndarray, world, size: int, check: bool, margin: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """(the paths ``traj[:, :steps + 1]`` (L, T, 2) resampled to ``size`` points, whether each keeps a
    clearance above ``margin`` from ``world``; without ``check``, not checked: all True), NumPy; ``traj``
    padded to a power of two of T (one compiled shape each)."""
    t_pad = int(pow2(traj.shape[1]))
    if t_pad > traj.shape[1]:
        traj = np.concatenate([traj, np.repeat(traj[:, -1:], t_pad - traj.shape[1], axis=1)], axis=1)
    sampled, ok = _resample_check(traj, steps + 1, world, float(margin), size, check, split_devices(traj.shape[0]))
    return np.asarray(sampled), np.asarray(ok)


@stored_jit(static_argnames=("size", "check", "devs"))
def _resample_check(traj, count, env, margin, size: int, check: bool, devs):
    e_axes = env_axes(env)

    def one(t, c, e):
        return resample(t, c, size), path_is_clear(t, c, e, margin) if check else jnp.bool_(True)

    def local(traj, count, env):
        return jax.vmap(one, in_axes=(0, 0, e_axes))(traj, count, env)

    return split_map(local, devs, (traj, count, env), (0, 0, e_axes))


def shortcut_paths(paths, env, settings: PortfolioOptions, devs):
    """:func:`~iapf_jax.shortcut.shortcut` of each (size, 2) resampled path (its points all kept as
    vertices), ``settings.passes`` passes: (points, n_points, length, ok); split over ``devs``."""
    return _shortcut_paths(paths, env, settings.margin, settings.passes, devs)


def refine_paths(points, n_points, env, settings: PortfolioOptions, devs):
    """:func:`~iapf_jax.shortcut.refine` of each shortcut ((size, 2) points, n_points) by
    ``settings.passes - 1`` passes: (points, n_points, length); split over ``devs``."""
    return _refine_paths(points, n_points, env, settings.margin, settings.passes, devs)


# The margin is an argument, not a static setting: a program for every margin would compile again.
@stored_jit(static_argnames=("passes", "devs"))
def _shortcut_paths(paths, env, margin, passes: int, devs):
    e_axes = env_axes(env)
    size = paths.shape[1]

    def one(p, e):
        sc = shortcut(p, size, e, size, passes, margin)
        return sc.points, sc.n_points, sc.length, sc.ok

    def local(paths, env):
        return jax.vmap(one, in_axes=(0, e_axes))(paths, env)

    return split_map(local, devs, (paths, env), (0, e_axes))


@stored_jit(static_argnames=("passes", "devs"))
def _refine_paths(points, n_points, env, margin, passes: int, devs):
    e_axes = env_axes(env)

    def one(p, k, e):
        sc = refine(Shortcut(p, k, jnp.zeros((), p.dtype), jnp.bool_(True)), e, passes - 1, margin)
        return sc.points, sc.n_points, sc.length

    def local(points, n_points, env):
        return jax.vmap(one, in_axes=(0, 0, e_axes))(points, n_points, env)

    return split_map(local, devs, (points, n_points, env), (0, 0, e_axes))


class Stages(NamedTuple):
    """The compiled pieces the portfolio calls (each replaceable; the defaults are the portfolio's).

    Attributes:
      run: the portfolio's batch, ``plan_batch_traced``'s signature:
        :func:`~iapf_jax.batch.plan_batch_traced`.
      check: ``(traj, steps, world, size, check, margin=) -> (sampled, clear)``: :func:`check_paths`.
      shortcut: ``(paths, env, settings, devs) -> (points, n_points, length, ok)``: :func:`shortcut_paths`
        (called with ``settings.passes == 1``).
      refine: ``(points, n_points, env, settings, devs) -> (points, n_points, length)``: :func:`refine_paths`.
      near: ``(paths, env, margin) -> (env, n_near)``: :func:`~.near.near_obstacles`.
      record: ``(starts, params, env, options, n_seg) -> (paths, steps, d_trav, reached)``:
        :func:`~iapf_jax.batch.record.record`.
    """

    run: Callable = plan_batch_traced
    check: Callable = check_paths
    shortcut: Callable = shortcut_paths
    refine: Callable = refine_paths
    near: Callable = near_obstacles
    record: Callable = record


@dataclasses.dataclass
class Candidates:
    """The n candidates (runs ``rows`` of worlds ``worlds``) as the stages leave them (NumPy).

    Attributes:
      rows, worlds: (n,) the run and the world of each candidate.
      sampled: (n, size, 2) its own path resampled to ``size`` points.
      n_steps, d_trav: (n,) its moves and its own path's length (a recorded run's own).
      ok: (n,) a reached run whose whole path is known.
      checked, clear: (n,) its own path checked segment by segment, and found clear.
      shortcut_ok: (n,) its shortcut worked (every kept segment tested clear).
      own: (n,) its polyline is its own path (:func:`choose`), not its shortcut.
      points, n_points, length: (n, size, 2), (n,), (n,) the candidate's polyline (inf: none).
    """

    rows: np.ndarray
    worlds: np.ndarray
    sampled: np.ndarray
    n_steps: np.ndarray
    d_trav: np.ndarray
    ok: np.ndarray
    checked: np.ndarray
    clear: np.ndarray
    shortcut_ok: np.ndarray
    own: np.ndarray
    points: np.ndarray
    n_points: np.ndarray
    length: np.ndarray

    @classmethod
    def empty(cls, runs: Runs, rows: np.ndarray, worlds: np.ndarray, size: int) -> Candidates:
        """The candidates ``rows`` before any stage: no path, no length."""
        n, dtype = len(rows), np.dtype(runs.starts.dtype)
        return cls(
            rows=rows,
            worlds=worlds,
            sampled=np.zeros((n, size, 2), dtype),
            n_steps=np.asarray(runs.result.steps).reshape(-1)[rows].astype(np.int32),
            d_trav=np.asarray(runs.result.d_trav).reshape(-1)[rows].astype(dtype),
            ok=np.zeros(n, bool),
            checked=np.zeros(n, bool),
            clear=np.zeros(n, bool),
            shortcut_ok=np.zeros(n, bool),
            own=np.zeros(n, bool),
            points=np.zeros((n, size, 2), dtype),
            n_points=np.zeros(n, np.int32),
            length=np.full(n, np.inf, dtype),
        )

    @property
    def fits(self) -> np.ndarray:
        """(n,) its own path has at most ``size`` points: resampled, it is all of its vertices."""
        return self.n_steps + 1 <= self.sampled.shape[1]


class _Context(NamedTuple):
    runs: Runs
    env: Any  # the worlds' own (W), NumPy
    options: Options
    settings: PortfolioOptions
    stages: Stages
    few_points: int | None = None  # one chunk per stage, paths of at least this many positions, every slot

    @property
    def steps(self) -> np.ndarray:
        return np.asarray(self.runs.result.steps).reshape(-1)


def _lanes(n: int) -> int:
    """Lanes of a chunk of ``n`` candidates: a power of two, 8 to _CHUNK."""
    return min(_CHUNK, max(int(pow2(n)), 8))


def _chunks(sel: np.ndarray) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """``sel`` in pieces of at most _CHUNK, each padded (by repeating its last entry) to :func:`_lanes`."""
    for lo in range(0, len(sel), _CHUNK):
        part = sel[lo : lo + _CHUNK]
        yield part, np.concatenate([part, np.repeat(part[-1:], _lanes(len(part)) - len(part))])


def _traced(c: Candidates, ctx: _Context, sel: np.ndarray):
    """(part, part padded, their paths from the trace, whole) of the candidates ``sel``, in chunks grouped by
    their blocks (a power of two: one check shape each); mirrored runs' paths reflected back into the world."""
    runs, steps = ctx.runs, ctx.steps
    blocks = pow2(blocks_needed(steps[c.rows[sel]], runs.segment))
    if ctx.few_points is not None and len(sel):  # one shape: the most blocks, at least few_points positions
        blocks = np.full_like(blocks, max(int(blocks.max()), int(pow2(-(-ctx.few_points // runs.segment)))))
    for n_blk in np.unique(blocks).tolist():
        for part, pad in _chunks(sel[blocks == n_blk]):
            r = c.rows[pad]
            traj, got = trace_paths(runs.trace, r, runs.starts[r], steps[r], n_blk)
            unmirror_paths(traj, runs.flip[r], runs.starts[r])
            yield part, pad, traj, got[: len(part)]


def paths_from_trace(c: Candidates, ctx: _Context, live: np.ndarray) -> None:
    """The ``live`` candidates' paths from the batch's trace, resampled; checked segment by segment only
    without shortcutting (a shortcut is clear by construction)."""
    check, m = not ctx.settings.shortcut, ctx.settings.margin
    for part, pad, traj, got in _traced(c, ctx, live):
        s_pts, is_clear = ctx.stages.check(
            traj, ctx.steps[c.rows[pad]], take_rows(ctx.env, c.worlds[pad]), c.sampled.shape[1], check, margin=m
        )
        c.sampled[part] = s_pts[: len(part)]
        c.ok[part] = got
        c.checked[part], c.clear[part] = check, is_clear[: len(part)]


def record_again(c: Candidates, ctx: _Context, live: np.ndarray) -> None:
    """The ``live`` candidates whose blocks did not fit the trace: recorded again (in groups of the recording
    segments they need), resampled and checked; their steps and D_trav are the recording's."""
    runs = ctx.runs
    again = live[~c.ok[live]]
    group = record_segments(ctx.steps[c.rows[again]], ctx.options.max_steps)
    for n_seg in np.unique(group).tolist():
        for part, pad in _chunks(again[group == n_seg]):
            r = c.rows[pad]
            params = Params._make(np.asarray(x)[r] for x in runs.params)
            traj, steps, d_trav, reached = ctx.stages.record(
                runs.starts[r], params, take_rows(runs.env, r), ctx.options, n_seg
            )
            unmirror_paths(traj, runs.flip[r], runs.starts[r])
            world = take_rows(ctx.env, c.worlds[pad])
            s_pts, is_clear = ctx.stages.check(traj, steps, world, c.sampled.shape[1], True, margin=ctx.settings.margin)
            n = len(part)
            c.sampled[part], c.n_steps[part], c.d_trav[part] = s_pts[:n], steps[:n], d_trav[:n]
            c.ok[part] = reached[:n]
            c.checked[part], c.clear[part] = True, is_clear[:n]


def own_paths(c: Candidates) -> None:
    """Without shortcutting: each candidate is its own path, where it fits and was checked clear."""
    own = c.ok & c.clear & c.fits
    size = c.sampled.shape[1]
    c.own = own
    c.points = np.where(own[:, None, None], c.sampled, 0)
    c.n_points = np.where(own, size, 0).astype(np.int32)
    c.length = np.where(own, c.d_trav, np.inf)


class _Near(NamedTuple):
    """The candidates with a path (positions ``cand`` in the record), their near worlds and chunk widths."""

    cand: np.ndarray
    worlds: Any
    widths: np.ndarray

    def by_width(self, at: np.ndarray):
        """(candidates, candidates padded, their near worlds) of ``cand[at]``, chunked by width."""
        for width in np.unique(self.widths[at]).tolist():
            for part, pad in _chunks(at[self.widths[at] == width]):  # positions in cand
                yield self.cand[part], self.cand[pad], first_slots(take_rows(self.worlds, pad), width)


def first_pass(c: Candidates, ctx: _Context) -> _Near:
    """The shortcut's first pass of every candidate with a path, each seeing only its near obstacles
    (grouped by their count, rounded up to a power of two: one compiled shape each)."""
    cand = np.flatnonzero(c.ok)
    settings = ctx.settings
    near, n_near = ctx.stages.near(c.sampled[cand], take_rows(ctx.env, c.worlds[cand]), settings.margin)
    widths = np.minimum(pow2(np.maximum(n_near, _MIN_NEAR)), near.obstacles.shape[1])
    if ctx.few_points is not None:  # one shape: every slot (the far ones masked, as past a width)
        widths = np.full_like(widths, near.obstacles.shape[1])
    out = _Near(cand, near, widths)
    once = dataclasses.replace(settings, passes=1)
    for part, pad, sub in out.by_width(np.arange(len(cand))):
        got = ctx.stages.shortcut(c.sampled[pad], sub, once, split_devices(len(pad)))
        pts, n_pts, length, ok = (np.asarray(x)[: len(part)] for x in got)
        c.points[part], c.n_points[part], c.length[part], c.shortcut_ok[part] = pts, n_pts, length, ok
    return out


def choose(c: Candidates, ctx: _Context) -> None:
    """Each candidate's polyline: the shortcut where it worked and is no longer than the run's own path;
    else that path if it fits in ``size`` points and is clear (checked segment by segment now, if not
    yet); else the shortcut if it worked; else none."""
    better = c.shortcut_ok & (c.length <= c.d_trav)
    fits = c.fits
    again = np.flatnonzero(c.ok & ~better & fits & ~c.checked)
    size = c.sampled.shape[1]
    for part, pad, traj, _ in _traced(c, ctx, again):
        world = take_rows(ctx.env, c.worlds[pad])
        _, is_clear = ctx.stages.check(traj, ctx.steps[c.rows[pad]], world, size, True, margin=ctx.settings.margin)
        c.clear[part] = np.asarray(is_clear)[: len(part)]
    own = c.ok & ~better & fits & c.clear
    c.points[own], c.n_points[own], c.length[own] = c.sampled[own], size, c.d_trav[own]
    none = ~(better | own | c.shortcut_ok)
    c.points[none], c.n_points[none], c.length[none] = 0, 0, np.inf
    c.own = own


def refine_winners(c: Candidates, ctx: _Context, near: _Near, groups: np.ndarray) -> None:
    """The further passes for the shortest candidate of each group, where it is a shortcut: a pass never
    lengthens a polyline, so it stays the shortest of its group."""
    if ctx.settings.passes <= 1:
        return
    by = np.lexsort((c.length, groups))  # by group, then length (stable: the first of equal lengths, as argmin)
    head = by[np.r_[True, groups[by][1:] != groups[by][:-1]]]
    grow = head[(c.shortcut_ok & ~c.own)[head]]  # its polyline is its shortcut
    for part, pad, sub in near.by_width(np.searchsorted(near.cand, grow)):  # positions in cand (sorted)
        got = ctx.stages.refine(c.points[pad], c.n_points[pad], sub, ctx.settings, split_devices(len(pad)))
        c.points[part], c.n_points[part], c.length[part] = (np.asarray(x)[: len(part)] for x in got)


def candidates(
    runs: Runs,
    env,
    rows: np.ndarray,
    worlds: np.ndarray,
    options: Options,
    settings: PortfolioOptions,
    stages: Stages = Stages(),
    groups: np.ndarray | None = None,
    few_points: int | None = None,
) -> Candidates:
    """The candidates ``rows`` (runs of :func:`~.runs.run_all`, of worlds ``worlds``) through every stage.

    Args:
      runs: the portfolio's batch; ``env`` the worlds' own (W, NumPy).
      rows, worlds: (n,) the candidate runs and their worlds.
      options, settings: the runs' options and the portfolio's settings.
      stages: the compiled pieces (:class:`Stages`).
      groups: (n,) ids: the further shortcut passes go to the shortest candidate of each group only
        (None: each candidate its own group, every one refined).
      few_points: lay each stage out in one shape (:class:`~.options.PortfolioBatch`'s ``few``).

    Returns:
      the :class:`Candidates`; ``length`` is inf where no collision-free polyline came of a candidate.
    """
    c = Candidates.empty(runs, rows, worlds, settings.size)
    ctx = _Context(runs, env, options, settings, stages, few_points)
    live = np.flatnonzero(np.asarray(runs.result.status).reshape(-1)[rows] == Status.REACHED)
    if not len(live):
        return c
    paths_from_trace(c, ctx, live)
    record_again(c, ctx, live)
    if not settings.shortcut:
        own_paths(c)
        return c
    near = first_pass(c, ctx)
    choose(c, ctx)
    refine_winners(c, ctx, near, np.arange(len(rows)) if groups is None else np.asarray(groups))
    return c
