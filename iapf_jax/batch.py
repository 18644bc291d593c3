"""Many runs at once: the single-run step of ``planner`` over a flat batch.

This is the one place where a batch axis appears; everything below it is
written for one run and reused unchanged (``planner.init_state``,
``planner.make_step``, ``planner.finish``), so every run's result is the one
``plan`` gives for it.

Two engines, each a trade-off:

* ``"pool"`` (the default): a refilled lane pool. ``lanes`` runs advance
  ``segment`` steps at a time (``jax.vmap`` of the one-run step, a fixed
  trip count); after each segment, lanes whose run has ended hand their result
  back and take the next pending run. A batch then costs about the sum of its
  runs' steps, not ``B x`` the slowest run, and the pool's (lanes,) temporaries
  stay in cache.
  With several devices (``XLA_FLAGS=--xla_force_host_platform_device_count=2``
  on a 2-core CPU) the runs are dealt out round-robin and each device runs its
  own pool (``jax.shard_map``, no communication).
* ``"vmap"``: ``jax.vmap(plan)``, the straightforward form: one batched
  ``while_loop`` that spins until the slowest run ends. Kept as the reference
  (tests check the pool against it), for ``Options.record`` and for the
  reverse-mode loop kinds of ``Options.loop``.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import planner
from .planner import _as_dtype, finish, init_state, make_step, plan
from .types import Array, Env, Options, Params, Result, Status

# Pool width, measured on a 2-core x86 CPU (docs/performance.md). With the
# unrolled obstacle loop every temporary is a contiguous (lanes,) array and the
# pool is flat from 512 to 4,096 lanes (E6 float32: 22-26 M steps/s); 1,024 is
# taken. The vectorised (lanes, N) form slows down several-fold above about
# 1,536 elements for small N (XLA:CPU's YNN reduction fusions), so it takes
# 1536 // N lanes below 32 obstacles; from 32 on 512 lanes is faster (measured
# 1.1-1.7x against 1536 // N at 64, 128 and 256 obstacles).
_UNROLLED_LANES = 1024
_POOL_ELEMENTS = 1536
_MAX_LANES = 512
# Steps between refills. A finished lane idles for the rest of its segment (about
# segment / 2 steps per run) and each refill costs the pool a few lane-steps per
# lane (the new runs' first force evaluation, the result scatter), so the best
# segment grows like sqrt(run length); runs are at most max_steps + 1 long.
# Measured, E6 float32, 1,024 lanes: 10^5 runs of 101 steps: 18.9 / 20.2 / 22.3 /
# 19.9 M steps/s with segments 64 / 32 / 16 / 8; a mixed sweep of runs up to
# 3,000 steps: 25.1 / 25.1 / 20.8 with 64 / 32 / 16.
_SEGMENT_MIN, _SEGMENT_MAX = 16, 64


def auto_segment(max_steps: int) -> int:
    """The default segment: the power of two nearest sqrt(5 max_steps), in [16, 64]."""
    return int(min(_SEGMENT_MAX, max(_SEGMENT_MIN, 2 ** round(math.log2(math.sqrt(5 * max_steps))))))


# Below this many runs per device the batch stays on one device (a round
# number, not tuned).
_MIN_RUNS_PER_DEVICE = 64
# The narrowest tail stage of the pool (see ``_pool``). Measured on the mixed E6
# sweep of the benchmark (4,000 runs, 1,024 lanes): one stage 0.705 lane
# utilisation; 1024/64: 0.808 (compile 4.9 s); 1024/256/64/16: 0.880 (7.9 s).
_MIN_STAGE_LANES = 16
# Status of a lane that holds no run (any code but RUNNING: the step passes it through).
_IDLE = Status.MAX_STEPS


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


def auto_lanes(n_obstacles: int, options: Options) -> int:
    """The default pool width per device for ``n_obstacles`` obstacles (measured; see above)."""
    if planner.unrolls(n_obstacles, options):
        return _UNROLLED_LANES
    if n_obstacles >= 32:
        return _MAX_LANES
    return max(1, min(_MAX_LANES, _POOL_ELEMENTS // max(n_obstacles, 1)))


def _axes(params: Params, env: Env):
    p_axes = Params(*(0 if jnp.ndim(x) == 1 else None for x in params))
    e_axes = Env(goal=0 if jnp.ndim(env.goal) == 2 else None, obstacles=None, obstacle_radius=None, robot_radius=None)
    return p_axes, e_axes


def _check(starts, params: Params, env: Env) -> int:
    if jnp.ndim(starts) != 2 or jnp.shape(starts)[1] != 2:
        raise ValueError(f"starts must have shape (B, 2), got {jnp.shape(starts)}")
    b = jnp.shape(starts)[0]
    for name, x in zip(Params._fields, params):
        if jnp.ndim(x) not in (0, 1) or (jnp.ndim(x) == 1 and jnp.shape(x)[0] != b):
            raise ValueError(f"params.{name} must be a scalar or have shape ({b},), got {jnp.shape(x)}")
    if jnp.shape(env.goal) not in ((2,), (b, 2)):
        raise ValueError(f"env.goal must have shape (2,) or ({b}, 2), got {jnp.shape(env.goal)}")
    return b


def plan_batch(
    starts: Array,
    params: Params,
    env: Env,
    options: Options = Options(),
    *,
    engine: str = "pool",
    lanes: int | None = None,
    segment: int | None = None,
    devices=None,
) -> Result:
    """Plans B runs at once; run b's result is ``plan(starts[b], params[b], env[b], options)``.

    Jit it with ``jax.jit(plan_batch, static_argnames=("options", "engine",
    "lanes", "segment", "devices"))``.

    Args:
      starts: (B, 2) start points.
      params: :class:`Params` whose leaves are scalars (shared) or (B,) arrays.
      env: :class:`Env`; ``goal`` is (2,) (shared) or (B, 2); obstacles shared.
      options: static :class:`Options` (shared by the batch).
      engine: ``"pool"`` (refilled lane pool, sharded over devices; the fast
        path) or ``"vmap"`` (``jax.vmap(plan)``, the reference). With
        ``options.record``, or a loop kind other than ``"while"``
        (``Options.loop``, for reverse mode), it uses ``"vmap"``.
      lanes: pool width per device (``"pool"`` only; capped at the runs per
        device); None: chosen from the obstacle count, see :func:`auto_lanes`.
      segment: steps between refills (``"pool"`` only); None: from
        ``options.max_steps``, see :func:`auto_segment`.
      devices: a tuple of devices to split the batch over; None: all of
        ``jax.devices()`` when there are at least 64 runs per device, else one.

    Returns:
      a :class:`Result` whose leaves have a leading batch axis B.
    """
    return plan_batch_stats(starts, params, env, options, engine=engine, lanes=lanes, segment=segment, devices=devices)[
        0
    ]


def plan_batch_stats(
    starts: Array,
    params: Params,
    env: Env,
    options: Options = Options(),
    *,
    engine: str = "pool",
    lanes: int | None = None,
    segment: int | None = None,
    devices=None,
) -> tuple[Result, BatchStats]:
    """:func:`plan_batch`, also returning the :class:`BatchStats` of the work done.

    For ``engine="vmap"`` the stats count the batched ``while_loop``'s
    iterations (the slowest run's steps + 1) over all B lanes.
    """
    if engine not in ("pool", "vmap"):
        raise ValueError(f"engine must be 'pool' or 'vmap', got {engine!r}")
    b = _check(starts, params, env)
    lanes = auto_lanes(env.obstacles.shape[0], options) if lanes is None else lanes
    segment = auto_segment(options.max_steps) if segment is None else segment
    if lanes < 1 or segment < 1:
        raise ValueError("lanes and segment must be positive")
    starts, params, env = _as_dtype(starts, params, env)  # the dtype rule of plan
    # The pool is a while loop (forward mode only); record buffers and the
    # reverse-mode loop kinds of ``Options.loop`` go through plain vmap(plan).
    if engine == "vmap" or options.record or options.loop != "while" or b == 0:
        p_axes, e_axes = _axes(params, env)
        res = jax.vmap(plan, in_axes=(0, p_axes, e_axes, None))(starts, params, env, options)
        it = (jnp.max(res.steps, initial=-1) + 1).reshape(1, 1)
        return res, BatchStats(iterations=it, lanes=jnp.full((1, 1), b, jnp.int32))
    devs = tuple(jax.devices()) if devices is None else tuple(devices)
    if devices is None and b < _MIN_RUNS_PER_DEVICE * len(devs):
        devs = devs[:1]
    if len(devs) == 1:
        res, it, widths = _pool(starts, params, env, jnp.asarray(b, jnp.int32), options, lanes, segment)
        return res, BatchStats(iterations=it[None], lanes=jnp.asarray([widths], jnp.int32))
    return _sharded(starts, params, env, options, lanes, segment, devs)


def _deal(x: Array, d: int, n_loc: int) -> Array:
    """(B, ...) -> (d, n_loc, ...): run b goes to device b % d (row b // d), zero-padded."""
    pad = d * n_loc - x.shape[0]
    x = jnp.concatenate([x, jnp.zeros((pad,) + x.shape[1:], x.dtype)]) if pad else x
    return jnp.swapaxes(x.reshape((n_loc, d) + x.shape[1:]), 0, 1)


def _undeal(x: Array, b: int) -> Array:
    """Inverse of :func:`_deal`: (d, n_loc, ...) -> (B, ...)."""
    return jnp.swapaxes(x, 0, 1).reshape((-1,) + x.shape[2:])[:b]


def _sharded(starts, params: Params, env: Env, options: Options, lanes: int, segment: int, devs):
    from jax.sharding import Mesh, PartitionSpec as P

    d, b = len(devs), starts.shape[0]
    n_loc = -(-b // d)
    mesh = Mesh(np.array(devs), ("runs",))
    p_b = Params(*(jnp.ndim(x) == 1 for x in params))
    g_b = jnp.ndim(env.goal) == 2
    dealt_p = Params(*(_deal(x, d, n_loc) if bx else x for x, bx in zip(params, p_b)))
    goal = _deal(env.goal, d, n_loc) if g_b else env.goal
    n_valid = jnp.asarray([len(range(i, b, d)) for i in range(d)], jnp.int32)
    spec = lambda bx: P("runs") if bx else P()  # noqa: E731

    def local(starts, params, goal, n_valid):
        sq = lambda x, bx: x[0] if bx else x  # noqa: E731
        params = Params(*(sq(x, bx) for x, bx in zip(params, p_b)))
        e = env._replace(goal=sq(goal, g_b))
        res, it, widths = _pool(starts[0], params, e, n_valid[0], options, lanes, segment)
        return jax.tree.map(lambda x: x[None], res), it[None], jnp.asarray([widths], jnp.int32)

    res_spec = Result(*(P("runs") for _ in range(6)))
    fn = jax.shard_map(
        local,
        mesh=mesh,
        in_specs=(P("runs"), Params(*(spec(bx) for bx in p_b)), spec(g_b), P("runs")),
        out_specs=(res_spec, P("runs"), P("runs")),
        check_vma=False,  # no collectives: each device runs its own pool
    )
    res, it, width = fn(_deal(starts, d, n_loc), dealt_p, goal, n_valid)
    return jax.tree.map(lambda x: _undeal(x, b), res), BatchStats(iterations=it, lanes=width)


class _Pool(NamedTuple):
    lane: Array  # (W,) int32 run held by each lane; n (one past the last) when idle
    state: object  # planner._State with a leading (W,) axis
    next_run: Array  # () int32 first run not yet handed to a lane
    out: Result  # leaves (n, ...): the results written so far
    iterations: Array  # () int32 pool step evaluations so far in the current stage


def _pool(starts, params: Params, env: Env, n_valid, options: Options, lanes: int, segment: int):
    """Runs ``n_valid`` of the ``n`` rows of ``starts`` (n, 2) on one refilled lane pool.

    Returns:
      (Result with leaves (n, ...), iterations (S,) int32 per stage, the S stage
      widths (Python ints)).
    """
    n, dtype = starts.shape[0], starts.dtype
    w = min(lanes, n)
    p_axes, e_axes = _axes(params, env)

    def lane_inputs(lane):
        row = jnp.minimum(lane, n - 1)
        p = Params(*(x[row] if ax == 0 else x for x, ax in zip(params, p_axes)))
        return p, (env.goal[row] if e_axes.goal == 0 else env.goal), starts[row]

    def fresh(lane, live):
        p, goal, start = lane_inputs(lane)
        init = lambda s, p, g: init_state(s, p, env._replace(goal=g), options)  # noqa: E731
        st = jax.vmap(init, in_axes=(0, p_axes, e_axes.goal))(start, p, goal)
        return st._replace(status=jnp.where(live, Status.RUNNING, _IDLE).astype(jnp.int32))

    def run_segment(p, goal, st):
        # make_step is built once per lane and segment: the run constants
        # (eqs 20-21) are hoisted out of the step loop, as in ``plan``.
        step = make_step(p, env._replace(goal=goal), options)

        # a fixed trip count, not a per-lane condition: under vmap a batched
        # while condition would add a select on every state leaf at every step
        return jax.lax.fori_loop(0, segment, lambda i, s: step(s), st)

    def body(pool: _Pool, refill: bool = True) -> _Pool:
        p, goal, _ = lane_inputs(pool.lane)
        st = jax.vmap(run_segment, in_axes=(p_axes, e_axes.goal, 0))(p, goal, pool.state)
        done = st.status != Status.RUNNING
        res = jax.vmap(lambda s: finish(s, options))(st)
        dest = jnp.where(done & (pool.lane < n), pool.lane, n)
        out = Result(*(o if o is None else o.at[dest].set(r, mode="drop") for o, r in zip(pool.out, res)))
        if not refill:  # tail stages: nothing is pending; a finished lane goes idle
            lane = jnp.where(done, n, pool.lane)
            return pool._replace(lane=lane, state=st, out=out, iterations=pool.iterations + segment)
        new = pool.next_run + jnp.cumsum(done, dtype=jnp.int32) - 1
        take = done & (new < n_valid)
        lane = jnp.where(done, jnp.where(take, new, n), pool.lane)
        new_st = fresh(lane, take)
        st = jax.tree.map(lambda a, f: jnp.where(done.reshape((-1,) + (1,) * (a.ndim - 1)), f, a), st, new_st)
        return _Pool(
            lane=lane,
            state=st,
            next_run=pool.next_run + jnp.sum(take, dtype=jnp.int32),
            out=out,
            iterations=pool.iterations + segment,
        )

    lane0 = jnp.arange(w, dtype=jnp.int32)
    live0 = lane0 < n_valid
    lane0 = jnp.where(live0, lane0, n)
    out0 = Result(
        status=jnp.full((n,), _IDLE, jnp.int32),
        steps=jnp.zeros((n,), jnp.int32),
        e_rg=jnp.zeros((n,), dtype),
        d_trav=jnp.zeros((n,), dtype),
        min_clearance=jnp.zeros((n,), dtype),
        final=jnp.zeros((n, 2), dtype),
    )
    pool = _Pool(
        lane=lane0,
        state=fresh(lane0, live0),
        next_run=jnp.minimum(jnp.asarray(w, jnp.int32), n_valid),
        out=out0,
        iterations=jnp.zeros((), jnp.int32),
    )
    # The tail: once no run is pending and the live lanes fit a pool a quarter as
    # wide, they are moved to one (stable order), so the last runs do not drain a
    # wide pool of idle lanes. The last stage runs until every lane is idle.
    widths = _stage_widths(w)
    iterations = []
    for k, width in enumerate(widths):
        if k:
            order = jnp.argsort(pool.lane >= n, stable=True)[:width]
            pool = pool._replace(lane=pool.lane[order], state=jax.tree.map(lambda a, o=order: a[o], pool.state))
        nxt = widths[k + 1] if k + 1 < len(widths) else 0

        def cond(pl, nxt=nxt):
            live = pl.lane < n
            return jnp.any(live) & ((pl.next_run < n_valid) | (jnp.sum(live) > nxt))

        stage_body = functools.partial(body, refill=k == 0)  # later stages start when nothing is pending
        pool = jax.lax.while_loop(cond, stage_body, pool._replace(iterations=jnp.zeros((), jnp.int32)))
        iterations.append(pool.iterations)
    return pool.out, jnp.stack(iterations), widths


def _stage_widths(w: int) -> tuple[int, ...]:
    """Pool widths of the successive stages: ``w``, then a quarter each time, down to 16 lanes."""
    widths = [w]
    while widths[-1] // 4 >= _MIN_STAGE_LANES:
        widths.append(widths[-1] // 4)
    return tuple(widths)
