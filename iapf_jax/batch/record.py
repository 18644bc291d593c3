"""Runs recorded again: the trajectories of chosen runs, by one compiled segment called as often as needed.

The traced pool (:func:`~iapf_jax.batch.plan_batch_traced`) keeps most runs'
paths; a run whose blocks did not fit its trace is recorded here. A chunk of
runs (a power of two) is stepped by one compiled segment of
:data:`RECORD_SEGMENT` steps, called as often as its longest run needs (known
from the batch), so one program per obstacle count serves every run length.
The step is the pool's step (:func:`~.pool.traced_segment`), so in float64
without FMA a recorded run is the batch's run bit for bit.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from ..layout import batch_axes
from ..planner import make_stepper
from ..programs import stored_jit
from ..types import Env, Options, Params, Status, as_dtype
from ..util import pow2
from .pool import traced_segment
from .shard import place, split_devices, split_map
from .trace import blocks_needed

__all__ = ["RECORD_SEGMENT", "record", "record_segments"]

# Steps per recording call.
RECORD_SEGMENT = 32


def record_segments(steps: np.ndarray, max_steps: int) -> np.ndarray:
    """Recording segments for runs of ``steps`` steps: enough for steps + 1 step calls (the call after
    the last step decides the status), rounded up to a power of two, at most what max_steps + 1 calls need."""
    return np.minimum(pow2(blocks_needed(steps, RECORD_SEGMENT)), -(-(max_steps + 1) // RECORD_SEGMENT))


def record(starts: np.ndarray, params: Params, env: Env, options: Options, n_seg: int):
    """Runs the L runs again with their trajectory (L a power of two), ``n_seg`` segments.

    Args:
      starts: (L, 2) start points; ``params`` (L,) leaves; ``env`` the runs'
        own worlds (per run, or shared); NumPy or JAX arrays.
      options: the runs' options (``record`` is ignored).
      n_seg: segments of :data:`RECORD_SEGMENT` steps (see :func:`record_segments`).

    Returns:
      NumPy (paths (L, n_seg RECORD_SEGMENT, 2), start first, padded with the
      final position; steps (L,); D_trav (L,); reached (L,) bool). With FMA a
      separate program may round otherwise than the batch did, and a long run
      may then end elsewhere; a run still running after ``n_seg`` segments is
      not reached.
    """
    devs = split_devices(starts.shape[0])
    opts = dataclasses.replace(options, record=False)
    parts = [starts[:, None]]
    # placed on the devices once, as the calls below take them: every segment call reads them again
    p_axes, e_axes = batch_axes(params, env)
    placed, params, env = place(starts, 0, devs), place(params, p_axes, devs), place(env, e_axes, devs)
    st = _init(placed, params, env, opts, devs)
    for _ in range(n_seg):  # dispatched without waiting: the segment count is known
        st, ys = _segment(st, params, env, opts, devs)
        parts.append(ys)
    traj = np.concatenate([np.asarray(x) for x in parts], axis=1)  # (L, 1 + n_seg RECORD_SEGMENT, 2)
    traj = traj[:, :-1]  # the last call's position: a run this recording reaches the goal in has stopped before
    steps, status, d_trav = (np.asarray(x) for x in _finish(st, params, env, opts, devs))
    return traj, steps, d_trav, status == Status.REACHED


def _per_lane(one, devs, st, params, env):
    """``one(st, params, env)`` of each lane (``vmap``; the lanes split over ``devs``), ``st`` per lane."""
    p_axes, e_axes = batch_axes(params, env)
    st_axes = jax.tree.map(lambda _: 0, st)

    def local(st, p, e):
        return jax.vmap(one, in_axes=(st_axes, p_axes, e_axes))(st, p, e)

    return split_map(local, devs, (st, params, env), (st_axes, p_axes, e_axes))


def _stepper(q, params, env, options: Options):
    """One lane's stepper, in the dtype of its position ``q``."""
    return make_stepper(*as_dtype(q, params, env)[1:], options)


@stored_jit(static_argnames=("options", "devs"))
def _init(starts, params, env, options: Options, devs):
    return _per_lane(lambda s, p, e: _stepper(s, p, e, options).init(s), devs, starts, params, env)


@stored_jit(static_argnames=("options", "devs"))
def _segment(st, params, env, options: Options, devs):
    """RECORD_SEGMENT steps of every lane: (state, positions (L, RECORD_SEGMENT, 2)); a stopped run stays put."""

    def one(st, p, e):
        return traced_segment(_stepper(st.q, p, e, options), st, RECORD_SEGMENT)

    return _per_lane(one, devs, st, params, env)


@stored_jit(static_argnames=("options", "devs"))
def _finish(st, params, env, options: Options, devs):
    def one(st, p, e):
        r = _stepper(st.q, p, e, options).finish(st)
        return r.steps, r.status, r.d_trav

    return _per_lane(one, devs, st, params, env)
