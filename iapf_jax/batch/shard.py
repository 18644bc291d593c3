"""Several devices: the package's one sharding layer (``jax.shard_map``, no communication).

A batch's runs are dealt out round-robin, one lane pool per device
(:func:`sharded_pool`); the results come back to run order in one gather of one
packed ``uint32`` array (:func:`pack`), not one gather per result field: on
host devices each collective costs about 100 us whatever its size (2-core
Intel Xeon), more than the runs of a small batch take. Per-lane work (the
recording, the portfolio's resampling and shortcuts) splits axis 0 of its
arguments over the devices with :func:`split_map`, its inputs placed once
with :func:`place`.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from ..layout import batch_axes
from ..planner import Rules
from ..types import Array, Env, Options, Params
from .pool import LaneProgram, robot_program, run_lanes

__all__ = [
    "AXIS",
    "MIN_RUNS_PER_DEVICE",
    "Field",
    "batch_devices",
    "deal",
    "mesh",
    "pack",
    "place",
    "sharded_lanes",
    "sharded_pool",
    "spec",
    "split_devices",
    "split_map",
    "undeal",
    "unpack",
]

# The mesh axis every split of the package runs over.
AXIS = "runs"
# A chunk of per-lane work is split over the devices from this many lanes per device (see split_devices).
_MIN_LANES_PER_DEVICE = 8


# Below this many runs per device the batch stays on one device (measured, E6
# float32, 2 host devices on 2 cores: two devices ran at 0.5x one at 128 runs,
# 0.5x at 200, 0.7-1.0x at 256 and 1.5x at 512; docs/performance.md).
MIN_RUNS_PER_DEVICE = 256


def batch_devices(b: int, devices=None) -> tuple:
    """The devices a batch of ``b`` runs is split over: ``devices``, or with None all of ``jax.devices()``
    from 256 runs per device, else the first."""
    devs = tuple(jax.devices()) if devices is None else tuple(devices)
    return devs[:1] if devices is None and b < MIN_RUNS_PER_DEVICE * len(devs) else devs


@functools.lru_cache(maxsize=8)
def mesh(devs: tuple) -> Mesh:
    """The one-axis (:data:`AXIS`) mesh of the devices ``devs``."""
    return Mesh(np.array(devs), (AXIS,))


def spec(ax) -> P:
    """The split of a leaf whose axis (``layout.batch_axes``) is ``ax``: axis 0 over the devices, or whole."""
    return P(AXIS) if ax == 0 else P()


def split_devices(lanes: int) -> tuple:
    """The devices a chunk of ``lanes`` per-lane computations is split over: all of them when each gets
    8 or more (and ``lanes`` divides evenly), else the first."""
    devs = jax.devices()
    even = len(devs) > 1 and lanes % len(devs) == 0 and lanes // len(devs) >= _MIN_LANES_PER_DEVICE
    return tuple(devs) if even else tuple(devs[:1])


def place(tree, axes, devs: tuple):
    """``tree``'s leaves on ``devs`` as :func:`split_map` reads them: axis 0 split where ``axes`` is 0,
    the rest whole on every device (one device: uncommitted, as a batch's inputs are)."""
    if len(devs) == 1:  # uncommitted, like the batch's inputs (jax.default_device decides)
        return jax.tree.map(jax.device_put, tree)
    m = mesh(devs)

    def put(x, ax):
        return x if x is None else jax.device_put(x, NamedSharding(m, spec(ax)))

    return jax.tree.map(put, tree, axes, is_leaf=lambda x: x is None)


def split_map(fn: Callable, devs: tuple, args: tuple, axes: Any):
    """``fn(*args)`` with axis 0 of the ``axes == 0`` leaves split over ``devs`` (``shard_map``, no
    communication); every output is per lane (split on axis 0). One device: ``fn(*args)``."""
    if len(devs) == 1:
        return fn(*args)
    specs = jax.tree.map(spec, axes, is_leaf=lambda x: x is None)
    return jax.shard_map(fn, mesh=mesh(devs), in_specs=specs, out_specs=P(AXIS), check_vma=False)(*args)


def deal(x: Array | float, d: int, n_loc: int) -> Array:
    """(B, ...) -> (d, n_loc, ...): run b goes to device b % d (row b // d), zero-padded."""
    x = jnp.asarray(x)
    pad = d * n_loc - x.shape[0]
    x = jnp.concatenate([x, jnp.zeros((pad,) + x.shape[1:], x.dtype)]) if pad else x
    return jnp.swapaxes(x.reshape((n_loc, d) + x.shape[1:]), 0, 1)


def undeal(x: Array, b: int) -> Array:
    """Inverse of :func:`deal`: (d, n_loc, ...) -> (B, ...)."""
    return jnp.swapaxes(x, 0, 1).reshape((-1,) + x.shape[2:])[:b]


class Field(NamedTuple):
    """Where one leaf sits in a packed row: its dtype, its shape per row and its word count."""

    dtype: str
    shape: tuple[int, ...]
    words: int


def _words(x: Array) -> Array:
    """(n, ...) -> (n, k) uint32 holding each row's bits exactly."""
    if x.dtype == jnp.bool_:
        w = x.astype(jnp.uint32)
    elif x.dtype.itemsize == 2:
        w = jax.lax.bitcast_convert_type(x, jnp.uint16).astype(jnp.uint32)
    else:  # 4 bytes as they are; 8 bytes gain a trailing axis of two words
        w = jax.lax.bitcast_convert_type(x, jnp.uint32)
    return w.reshape(x.shape[0], -1)


def pack(leaves: list[Array]) -> tuple[Array, tuple[Field, ...]]:
    """Leaves with one leading axis n -> one (n, k) uint32 array, and the :class:`Field` of each (bit-exact)."""
    words = [_words(x) for x in leaves]
    fields = tuple(Field(str(x.dtype), tuple(x.shape[1:]), w.shape[1]) for x, w in zip(leaves, words))
    return jnp.concatenate(words, axis=1), fields


def unpack(packed: Array, fields: tuple[Field, ...]) -> list[Array]:
    """Inverse of :func:`pack`: (n, k) uint32 -> the leaves, each (n, *shape)."""
    out, at, n = [], 0, packed.shape[0]
    for f in fields:
        w, at = packed[:, at : at + f.words], at + f.words
        dtype = jnp.dtype(f.dtype)
        if dtype == jnp.bool_:
            out.append(w.reshape((n,) + f.shape) != 0)
        elif dtype.itemsize == 2:
            out.append(jax.lax.bitcast_convert_type(w.astype(jnp.uint16).reshape((n,) + f.shape), dtype))
        else:
            pair = (2,) if dtype.itemsize == 8 else ()
            out.append(jax.lax.bitcast_convert_type(w.reshape((n,) + f.shape + pair), dtype))
    return out


def sharded_pool(
    starts,
    params: Params,
    env: Env,
    valid,
    options: Options,
    rules: Rules,
    lanes: int,
    segment: int,
    devs,
    capacity: int = 0,
):
    """:func:`~.pool.run_pool` on each of the devices ``devs`` for the first ``valid`` rows
    (:func:`sharded_lanes` of :func:`~.pool.robot_program`).

    Returns:
      (Result (B, ...), iterations (D, S), widths (D, S), the :class:`~.trace.Trace`
      or None without a ``capacity``). The trace holds every device's
      ``capacity`` blocks (D C of them), its run numbers the batch's rows and
      ``used`` (D,) the blocks each device asked for.
    """
    p_axes, e_axes = batch_axes(params, env)
    program = robot_program(options, rules)
    inputs, axes = (starts, params, env), (0, p_axes, e_axes)
    return sharded_lanes(program, inputs, axes, valid, options.max_steps, lanes, segment, devs, capacity)


def sharded_lanes(
    program: LaneProgram, inputs, axes, valid, max_steps: int, lanes: int, segment: int, devs, capacity: int = 0
):
    """:func:`~.pool.run_lanes` of ``program`` on each of the devices ``devs`` for the first ``valid`` rows
    of ``inputs`` (its per-run leaves, ``axes`` 0, dealt out round-robin); returns as :func:`sharded_pool`."""
    d = len(devs)
    is_none = lambda x: x is None  # noqa: E731
    leaves, treedef = jax.tree.flatten(inputs, is_leaf=is_none)
    ax_leaves = jax.tree.leaves(axes, is_leaf=is_none)
    batched = [ax == 0 and x is not None for x, ax in zip(leaves, ax_leaves)]
    b = next(x.shape[0] for x, bx in zip(leaves, batched) if bx)
    n_loc = -(-b // d)
    dealt = [deal(x, d, n_loc) if bx else x for x, bx in zip(leaves, batched)]
    # device i holds rows i, i + d, ...: those below ``valid`` are (valid - i + d - 1) // d of them
    n_valid = jnp.maximum((valid - jnp.arange(d, dtype=jnp.int32) + d - 1) // d, 0).astype(jnp.int32)
    out_def: list = []  # the result's tree structure, set by the trace of ``local``

    def local(dealt, n_valid):
        loc = jax.tree.unflatten(treedef, [x[0] if bx else x for x, bx in zip(dealt, batched)])
        res, it, widths, trace = run_lanes(program, loc, axes, n_valid[0], max_steps, lanes, segment, capacity)
        res_leaves, res_def = jax.tree.flatten(res)
        packed, fields = pack(res_leaves)
        out_def[:] = [res_def, fields]
        if trace is not None:  # local rows to the batch's: row r of device i is run r d + i (see deal)
            i = jax.lax.axis_index(AXIS)
            trace = trace._replace(run=jnp.where(trace.run < n_loc, trace.run * d + i, b), used=trace.used[None])
        return packed[None], it[None], jnp.asarray([widths], jnp.int32), trace

    fn = jax.shard_map(
        local,
        mesh=mesh(tuple(devs)),
        in_specs=([spec(0 if bx else None) for bx in batched], P(AXIS)),
        out_specs=(P(AXIS), P(AXIS), P(AXIS), P(AXIS)),
        check_vma=False,  # no collectives: each device runs its own pool
    )
    packed, it, width, trace = fn(dealt, n_valid)
    res_def, fields = out_def
    res = jax.tree.unflatten(res_def, unpack(undeal(packed, b), tuple(fields)))
    return res, it, width, trace
