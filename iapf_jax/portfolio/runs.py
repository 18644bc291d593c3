"""The portfolio's batch: every world with every gain set in one traced batch (world-major runs)."""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import numpy as np

from ..batch import HostTrace, batch_devices, host_trace, plan_batch_traced
from ..layout import broadcast_per_run, host_env, mirror_worlds, repeat_worlds
from ..types import Env, Options, Params, Result, run_dtype
from .options import PortfolioBatch

__all__ = ["Runs", "gain_sets", "host_inputs", "mirror_flags", "run_all"]


class Runs(NamedTuple):
    """The W K runs of a portfolio batch (world-major: run ``w K + j`` is world w with gain set j).

    Attributes:
      result: the batch's :class:`~iapf_jax.types.Result` (leaves (W K, ...)).
      starts: (W K, 2) NumPy start points.
      params: :class:`~iapf_jax.types.Params` of (W K,) NumPy leaves.
      env: the runs' own worlds (NumPy; per run when a set is mirrored, then reflected).
      flip: (W K,) bool, which runs ran in the mirrored world.
      trace: the batch's paths, on the host (:func:`~iapf_jax.batch.host_trace`).
      segment: steps per trace block.
    """

    result: Result
    starts: np.ndarray
    params: Params
    env: Any
    flip: np.ndarray
    trace: HostTrace
    segment: int


def gain_sets(gains, dtype) -> Params:
    """``gains`` (a :class:`Params`, or its fields in order) with every leaf a (K,) NumPy array of ``dtype``
    (scalars shared by the K sets)."""
    k = max((np.shape(x)[0] for x in gains if np.ndim(x) == 1), default=1)
    return Params._make(np.broadcast_to(np.asarray(x, dtype), (k,)) for x in gains)


def host_inputs(starts: np.ndarray, env: Env, gains, tol) -> tuple[np.ndarray, Any, Params, Any]:
    """(starts (W, 2), env, gains (K,) each, tol (W,) or None) as NumPy arrays, every float in the dtype a
    run from ``starts`` runs in (``types.run_dtype``; JAX's: float64 is float32 without x64).

    The portfolio's host-side gathers, repeats and reflections are then NumPy
    indexing, not one eager JAX op per field and index.
    """
    dtype = run_dtype(starts)
    tol = None if tol is None else np.broadcast_to(np.asarray(tol, dtype), (starts.shape[0],))
    return starts.astype(dtype, copy=False), host_env(env, dtype), gain_sets(gains, dtype), tol


def mirror_flags(mirror, k: int) -> np.ndarray:
    """(K,) bool mirror flags: ``mirror`` (checked: one per gain set), or none mirrored when None."""
    flags = np.zeros(k, bool) if mirror is None else np.asarray(mirror, bool).reshape(-1)
    if flags.shape != (k,):
        raise ValueError(f"mirror: one flag per gain set ({k}), got shape {flags.shape}")
    return flags


def run_all(
    starts, env, gains: Params, mirror: np.ndarray, options: Options, tol, batch: PortfolioBatch, run=plan_batch_traced
) -> Runs:
    """``run`` (``plan_batch_traced``) of every world (W) with every gain set (K, from :func:`gain_sets`).

    ``starts``, ``env``, ``gains`` and ``tol`` are NumPy (:func:`host_inputs`).
    """
    w, k = starts.shape[0], np.shape(gains.xi)[0]
    runs_start = np.repeat(starts, k, axis=0)
    runs_params = Params._make(np.tile(x, w) for x in gains)
    if tol is not None:
        runs_params = Params(**{**runs_params._asdict(), "tol": np.repeat(tol, k)})
    runs_env = repeat_worlds(env, k)
    flip = np.tile(mirror, w)
    if flip.any():  # every field per run, then the mirrored runs' worlds reflected
        runs_env = mirror_worlds(broadcast_per_run(runs_env, w * k), runs_start[:, 1], flip)
    devs = batch.devices(w * k)
    per_device = -(-w * k // len(batch_devices(w * k, devs)))
    res, _, trace = run(
        runs_start,
        runs_params,
        runs_env,
        dataclasses.replace(options, record=False),
        capacity=batch.capacity(per_device),
        lanes=batch.pool_lanes(per_device),
        segment=batch.trace_segment,
        devices=devs,
    )
    return Runs(res, runs_start, runs_params, runs_env, flip, host_trace(trace), batch.trace_segment)
