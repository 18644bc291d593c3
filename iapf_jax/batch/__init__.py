"""Many runs at once: the one-run :class:`~iapf_jax.planner.Stepper` over a flat batch.

This is the one place where a batch axis appears; everything below it is
written for one run and reused unchanged, so every run's result is the one
``plan`` gives for it. Two engines, each a trade-off:

* ``"pool"`` (the default): a refilled lane pool (:mod:`.pool`); with several
  devices (``XLA_FLAGS=--xla_force_host_platform_device_count=2`` on a 2-core
  CPU) the runs are dealt out round-robin and each device runs its own pool
  (:mod:`.shard`).
* ``"vmap"``: ``jax.vmap(plan)``, the straightforward form: one batched
  ``while_loop`` that spins until the slowest run ends. Kept as the reference
  (tests check the pool against it), for ``Options.record`` and for the
  reverse-mode loop kinds of ``Options.loop``.
"""

from __future__ import annotations

from typing import NamedTuple, overload

import jax
import jax.numpy as jnp
import numpy as np

from ..layout import batch_axes, check_env
from ..loops import no_reverse_mode
from ..planner import Rules, as_start, check_settings, plan
from ..programs import stored_jit
from ..team import Team, TeamResult
from ..types import (
    Array,
    ArrayLike,
    Engine,
    Env,
    Options,
    Params,
    Result,
    Status,
    as_dtype,
    check_params,
    literal_values,
    run_dtype,
)
from .pool import auto_lanes as auto_lanes
from .pool import auto_segment as auto_segment
from .pool import checked_valid as checked_valid
from .pool import run_pool
from .shard import batch_devices as batch_devices
from .shard import sharded_pool
from .teams import auto_team_lanes as auto_team_lanes
from .teams import plan_team_batch as plan_team_batch
from .trace import HostTrace as HostTrace
from .trace import Trace as Trace
from .trace import blocks_needed as blocks_needed
from .trace import host_trace as host_trace
from .trace import trace_paths as trace_paths

__all__ = [
    "BatchStats",
    "HostTrace",
    "Trace",
    "auto_lanes",
    "auto_segment",
    "auto_team_lanes",
    "batch_devices",
    "blocks_needed",
    "checked_valid",
    "host_trace",
    "lane_utilisation",
    "plan_batch",
    "plan_batch_stats",
    "plan_batch_traced",
    "plan_team_batch",
    "trace_paths",
]


class BatchStats(NamedTuple):
    """Work done by the ``"pool"`` engine, to measure lane utilisation.

    Attributes:
      iterations: (D, S) int32 step evaluations of the pool per device and stage
        (the pool narrows in stages as the last runs drain).
      lanes: (D, S) int32 pool width per device and stage.

    Executed lane-steps are ``sum(iterations * lanes)`` (use int64 on the host);
    useful steps are ``sum(result.steps)``; see :func:`lane_utilisation`.
    """

    iterations: Array
    lanes: Array


def lane_utilisation(result: Result, stats: BatchStats) -> float:
    """Useful steps (moves) over executed lane-steps, on the host, in [0, 1]."""
    useful = np.asarray(result.steps, np.int64).sum()
    executed = (np.asarray(stats.iterations, np.int64) * np.asarray(stats.lanes, np.int64)).sum()
    return float(useful / executed) if executed else 1.0


def _check(starts, params: Params, env: Env) -> int:
    if not hasattr(starts, "shape"):
        raise ValueError(f"starts must be an array of shape (B, 2), got {type(starts).__name__}")
    if jnp.ndim(starts) != 2 or jnp.shape(starts)[1] != 2:
        raise ValueError(f"starts must have shape (B, 2), got {jnp.shape(starts)}; for one start use plan")
    if jnp.iscomplexobj(starts):
        raise ValueError(f"starts must be real, got dtype {jnp.asarray(starts).dtype}")
    b = jnp.shape(starts)[0]
    check_params(params, batch=b)
    check_env(env, batch=b)
    return b


@overload
def plan_batch(
    starts: Team,
    params: Params,
    env: Env,
    options: Options = Options(),
    *,
    engine: Engine = "pool",
    lanes: int | None = None,
    segment: int | None = None,
    devices=None,
    rules: Rules = Rules(),
    valid=None,
) -> TeamResult: ...


@overload
def plan_batch(
    starts: ArrayLike,
    params: Params,
    env: Env,
    options: Options = Options(),
    *,
    engine: Engine = "pool",
    lanes: int | None = None,
    segment: int | None = None,
    devices=None,
    rules: Rules = Rules(),
    valid=None,
) -> Result: ...


def plan_batch(
    starts: ArrayLike | Team,
    params: Params,
    env: Env,
    options: Options = Options(),
    *,
    engine: Engine = "pool",
    lanes: int | None = None,
    segment: int | None = None,
    devices=None,
    rules: Rules = Rules(),
    valid=None,
) -> Result | TeamResult:
    """Plans B runs at once; run b's result is ``plan(starts[b], params[b], env[b], options)``.

    Compiled on the first call for each (B, obstacle count, dtype, options,
    engine settings) and reused after (no need to jit it yourself).

    Args:
      starts: (B, 2) start points.
      params: :class:`Params` whose leaves are scalars (shared) or (B,) arrays.
      env: :class:`Env`; ``goal`` is (2,) (shared) or (B, 2); the obstacles are
        shared ((N, 2)) or one world per run ((B, N, 2), from
        :func:`~iapf_jax.layout.stack_envs`, padded by ``obstacle_mask``).
      options: static :class:`Options` (shared by the batch).
      engine: ``"pool"`` (refilled lane pool, sharded over devices; the fast
        path) or ``"vmap"`` (``jax.vmap(plan)``, the reference). With
        ``options.record``, or a loop kind other than ``"while"``
        (``Options.loop``, for reverse mode), it uses ``"vmap"``.
      lanes: pool width per device (``"pool"`` only; capped at the runs per
        device); None: chosen from the obstacle count, the dtype and the runs
        per device, see :func:`auto_lanes`.
      segment: steps between refills (``"pool"`` only); None: from
        ``options.max_steps``, see :func:`auto_segment`.
      devices: devices to split the batch over; None: all of ``jax.devices()``
        when there are at least 256 runs per device, else one.
      rules: static :class:`~iapf_jax.planner.Rules`.
      valid: the first ``valid`` rows are real (an int, or a traced () int;
        None: all B); the others are padding and come back with status RUNNING
        and 0 steps (their other fields are meaningless). The pool engine never
        starts them, so a caller that pads its batches to one size compiles once
        and pays for its real runs only; the ``"vmap"`` engine runs them anyway.

    Teams: with a :class:`~iapf_jax.team.Team` for ``starts`` (fields (R, ...) shared or (B, R, ...) one
    per team) it plans B teams, a team to a lane of the same pool, and returns a
    :class:`~iapf_jax.team.TeamResult` with a leading axis B (:func:`~.teams.plan_team_batch`;
    ``rules`` must be the default).

    Returns:
      a :class:`Result` whose leaves have a leading batch axis B.
    """
    if isinstance(starts, Team):
        if rules != Rules():
            raise ValueError("plan_batch of teams takes the default rules")
        return plan_team_batch(
            starts, params, env, options, engine=engine, lanes=lanes, segment=segment, devices=devices, valid=valid
        )
    return plan_batch_stats(
        starts,
        params,
        env,
        options,
        engine=engine,
        lanes=lanes,
        segment=segment,
        devices=devices,
        rules=rules,
        valid=valid,
    )[0]


def plan_batch_stats(
    starts: ArrayLike,
    params: Params,
    env: Env,
    options: Options = Options(),
    *,
    engine: Engine = "pool",
    lanes: int | None = None,
    segment: int | None = None,
    devices=None,
    rules: Rules = Rules(),
    valid=None,
) -> tuple[Result, BatchStats]:
    """:func:`plan_batch`, also returning the :class:`BatchStats` of the work done.

    For ``engine="vmap"`` the stats count the batched ``while_loop``'s
    iterations (the slowest run's steps + 1) over all B lanes.
    """
    args = _settings(starts, params, env, options, engine, lanes, segment, devices, valid, rules)
    res, stats, _ = _plan_batch_stats(*args, rules, 0)
    return res, stats


def plan_batch_traced(
    starts: ArrayLike,
    params: Params,
    env: Env,
    options: Options = Options(),
    *,
    capacity: int,
    lanes: int | None = None,
    segment: int | None = None,
    devices=None,
    rules: Rules = Rules(),
    valid=None,
) -> tuple[Result, BatchStats, Trace]:
    """:func:`plan_batch_stats` on the pool engine, also keeping the positions every run visits.

    Each device's pool writes its running lanes' positions, one segment at a
    time, to ``capacity`` blocks of ``segment`` positions (a :class:`Trace`);
    :func:`trace_paths` puts a run's path together on the host. The results
    are the bits :func:`plan_batch` gives. A run whose blocks did not fit
    (``trace_paths`` says which) needs recording again.

    Args:
      capacity: blocks per device (static); a run of ``steps`` moves writes
        :func:`blocks_needed` of them.
      the rest: as :func:`plan_batch` (``options.record`` must be off and
        ``options.loop`` ``"while"``).

    Returns:
      (Result, BatchStats, Trace with D capacity blocks, D the devices used).
    """
    if options.record or options.loop != "while":
        raise ValueError("plan_batch_traced runs the pool engine: options.record off and options.loop 'while'")
    if int(capacity) < 1:
        raise ValueError(f"capacity must be positive, got {capacity}")
    if jnp.shape(starts)[0] == 0:
        raise ValueError("plan_batch_traced needs at least one run")
    args = _settings(starts, params, env, options, "pool", lanes, segment, devices, valid, rules)
    return _plan_batch_stats(*args, rules, int(capacity))


def _settings(starts, params, env, options, engine, lanes, segment, devices, valid, rules=None):
    """The checked arguments of :func:`_plan_batch_stats` before ``rules`` (engine settings resolved)."""
    if engine not in literal_values(Engine):
        raise ValueError(f"engine must be one of {'|'.join(literal_values(Engine))}, got {engine!r}")
    check_settings(options, rules)
    if isinstance(starts, (list, tuple)):
        starts = as_start(starts, "starts")
    b = _check(starts, params, env)
    n_obs = jnp.shape(env.obstacles)[-2]
    devs = batch_devices(b, devices)
    if lanes is None:
        lanes = auto_lanes(n_obs, options, run_dtype(starts), -(-b // max(len(devs), 1)))
    lanes = int(lanes)
    segment = auto_segment(options.max_steps) if segment is None else int(segment)
    if lanes < 1 or segment < 1:
        raise ValueError("lanes and segment must be positive")
    valid = checked_valid(valid, b)
    return starts, params, env, valid, options, engine, lanes, segment, devs


@stored_jit(static_argnums=(4, 5, 6, 7, 8, 9, 10))
def _plan_batch_stats(starts, params, env, valid, options, engine, lanes, segment, devs, rules, capacity):
    b = starts.shape[0]
    valid = jnp.clip(valid, 0, b)
    starts, params, env = as_dtype(starts, params, env)  # the dtype rule of plan
    # The pool is a while loop (forward mode only); record buffers and the
    # reverse-mode loop kinds of ``Options.loop`` go through plain vmap(plan).
    if engine == "vmap" or options.record or options.loop != "while" or b == 0:
        p_axes, e_axes = batch_axes(params, env)
        res = jax.vmap(lambda s, p, e: plan(s, p, e, options, rules), in_axes=(0, p_axes, e_axes))(starts, params, env)
        it = (jnp.max(res.steps, initial=-1) + 1).reshape(1, 1)
        return _unstarted(res, valid), BatchStats(iterations=it, lanes=jnp.full((1, 1), b, jnp.int32)), None
    if len(devs) == 1:
        res, it, widths, trace = run_pool(starts, params, env, valid, options, rules, lanes, segment, capacity)
        stats = BatchStats(iterations=it[None], lanes=jnp.asarray([widths], jnp.int32))
    else:
        res, it, width, trace = sharded_pool(starts, params, env, valid, options, rules, lanes, segment, devs, capacity)
        stats = BatchStats(iterations=it, lanes=width)
    return no_reverse_mode(_unstarted(res, valid)), stats, trace


def _unstarted(res: Result, valid) -> Result:
    """Rows from ``valid`` on, as padding: status RUNNING and 0 steps, whatever the engine left there."""
    pad = jnp.arange(res.status.shape[0], dtype=jnp.int32) >= valid
    return res._replace(
        status=jnp.where(pad, jnp.int32(Status.RUNNING), res.status), steps=jnp.where(pad, 0, res.steps)
    )
