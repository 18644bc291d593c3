"""The refilled lane pool: many runs of one device on a fixed-width vmapped stepper.

``lanes`` runs advance ``segment`` steps at a time (``jax.vmap`` of the one-run
step, a fixed trip count); after each segment, lanes whose run has ended hand
their result back and take the next pending run. A batch then costs about the
sum of its runs' steps, not ``B x`` the slowest run, and the pool's (lanes,)
temporaries stay in cache. Once nothing is pending and few runs are left, they
move to a narrower pool, so the last runs do not drain a wide pool of idle lanes.
"""

from __future__ import annotations

import functools
import math
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import potentials as pot
from ..layout import batch_axes, take
from ..planner import Rules, State, Stepper, make_stepper, run_steps
from ..types import Array, Env, Options, Params, Status
from .trace import Trace

__all__ = [
    "LaneProgram",
    "auto_lanes",
    "auto_segment",
    "checked_valid",
    "robot_program",
    "run_lanes",
    "run_pool",
    "stage_widths",
    "traced_segment",
]

# Pool width per device: the unrolled pool is flat over a wide range of widths; the vectorised (lanes, N)
# form slows down above about 1,536 elements (measured: docs/performance.md, "What made the step fast": pool width).
_UNROLLED_LANES = 1024
# Small float32 batches take 64 lanes: XLA:CPU runs a loop body in the calling thread only while every buffer
# is at most 512 bytes, 64 lanes of complex64 repulsion (measured: docs/performance.md, "Small batches").
_SEQUENTIAL_LANES = {"float32": 64}
_SMALL_RUNS_PER_DEVICE = 1024
_POOL_ELEMENTS = 1536
_MAX_LANES = 512
# Steps between refills. A finished lane idles for the rest of its segment (about
# segment / 2 steps per run) and each refill costs the pool a few lane-steps per
# lane (the new runs' first force evaluation, the result scatter), so the best
# segment grows like sqrt(run length); runs are at most max_steps + 1 long.
_SEGMENT_MIN, _SEGMENT_MAX = 16, 64
# The tail stage of the pool (see :func:`run_pool`) is this many times narrower than the first, and at least 16
# lanes wide: each stage is a compiled copy of the step, and one tail stage keeps most of what more stages
# bought (measured: docs/performance.md, "The fast path" and "Where the compile time goes").
_TAIL_RATIO = 4
_MIN_STAGE_LANES = 16
# Status of a lane that holds no run (any code but RUNNING: the step passes it through).
_IDLE = Status.MAX_STEPS


def auto_segment(max_steps: int) -> int:
    """The default segment: the power of two nearest sqrt(5 max_steps), in [16, 64]."""
    return int(min(_SEGMENT_MAX, max(_SEGMENT_MIN, 2 ** round(math.log2(math.sqrt(5 * max_steps))))))


def auto_lanes(n_obstacles: int, options: Options, dtype=None, runs_per_device: int | None = None) -> int:
    """The default pool width per device for ``n_obstacles`` obstacles (measured; see above).

    With the run ``dtype`` and the ``runs_per_device`` given, a small float32
    batch (at most 1,024 runs per device, obstacle loop unrolled) gets 64 lanes.
    """
    if pot.culls(n_obstacles, options.obstacle_loop, options.cull_k):  # a sum over the listed obstacles
        n_obstacles = options.cull_k
    if pot.unrolls(n_obstacles, options.obstacle_loop, options.cull_k):
        small = runs_per_device is not None and runs_per_device <= _SMALL_RUNS_PER_DEVICE
        if small and dtype is not None:
            return _SEQUENTIAL_LANES.get(str(jnp.dtype(dtype)), _UNROLLED_LANES)
        return _UNROLLED_LANES
    if n_obstacles >= 32:
        return _MAX_LANES
    return max(1, min(_MAX_LANES, _POOL_ELEMENTS // max(n_obstacles, 1)))


def checked_valid(valid, b: int):
    """A batch's ``valid`` (its first real rows; None: all ``b``) checked: a host int32 (no eager
    conversion program to compile), or the traced () int inside a user's jit as it is, cast to int32.
    ValueError unless an int in 0..b."""
    valid = b if valid is None else valid
    if isinstance(valid, jax.core.Tracer):
        return jnp.asarray(valid, jnp.int32)
    v = np.asarray(valid)
    if isinstance(valid, bool) or v.ndim != 0 or v.dtype.kind not in "iu":
        raise ValueError(f"valid must be an int (the real rows), got {valid!r}")
    if not 0 <= int(valid) <= b:
        raise ValueError(f"valid must be in 0..{b} (the real rows of {b}), got {int(valid)}")
    return np.int32(valid)


def stage_widths(w: int) -> tuple[int, ...]:
    """Pool widths of the stages: ``w``, then ``w // 4`` if that is at least 16 lanes."""
    return (w, w // _TAIL_RATIO) if w // _TAIL_RATIO >= _MIN_STAGE_LANES else (w,)


def traced_segment(stepper: Stepper, st: State, length: int) -> tuple[State, Array]:
    """``length`` moves of the one-run ``stepper`` from ``st``: (the state after, the position after each
    move (length, 2)); a stopped run stays put. The segment both the traced pool and the recording run."""
    return run_steps(stepper, st, length, trace=True)


class LaneProgram(NamedTuple):
    """What the lane pool runs, written for one run (one lane): the pool maps it over its lanes.

    A run's inputs are one row of the batch's inputs (a pytree; see :func:`run_lanes`); its state is a
    NamedTuple with a ``status`` field (RUNNING while it goes on); its result a pytree with a ``status``.

    Attributes:
      init: ``inputs -> state``, the state before the first step.
      run: ``(inputs, state, length, trace) -> (state, positions)``: ``length`` steps (a stopped run stays
        put); with ``trace`` (static) the (length, 2) position after each step, else None.
      finish: ``(inputs, state) -> result``.
    """

    init: Callable[[Any], Any]
    run: Callable[[Any, Any, int, bool], tuple[Any, Array | None]]
    finish: Callable[[Any, Any], Any]


def robot_program(options: Options, rules: Rules) -> LaneProgram:
    """The one-robot run of :func:`~iapf_jax.planner.make_stepper` as a :class:`LaneProgram`; its inputs are
    ``(start (2,), params, env)``."""

    def stepper(p, e):
        # built per lane: the run constants (eqs 20-21) are hoisted out of the step loop
        return make_stepper(p, e, options, rules)

    def init(inp):
        start, p, e = inp
        return stepper(p, e).init(start)

    def run(inp, st, length, trace):
        # a fixed trip count, not a per-lane condition: under vmap a batched
        # while condition would add a select on every state leaf at every step
        _, p, e = inp
        return run_steps(stepper(p, e), st, length, trace=trace)

    def finish(inp, st):
        _, p, e = inp
        return stepper(p, e).finish(st)

    return LaneProgram(init=init, run=run, finish=finish)


class _Pool(NamedTuple):
    lane: Array  # (W,) int32 run held by each lane; n (one past the last) when idle
    state: Any  # the program's state with a leading (W,) axis
    next_run: Array  # () int32 first run not yet handed to a lane
    out: Any  # the program's results, leaves (n, ...): those written so far
    iterations: Array  # () int32 pool step evaluations so far in the current stage
    trace: Trace | None = None  # with a capacity: the blocks written so far
    lane_seg: Array | None = None  # with a capacity: (W,) int32 segments each lane's run has run


def run_pool(
    starts,
    params: Params,
    env: Env,
    n_valid,
    options: Options,
    rules: Rules,
    lanes: int,
    segment: int,
    capacity: int = 0,
):
    """Runs ``n_valid`` of the ``n`` rows of ``starts`` (n, 2) on one refilled lane pool (:func:`run_lanes`
    of :func:`robot_program`).

    With a ``capacity`` (static), the pool also keeps the positions its runs
    visit: every segment, each lane whose run is running writes its
    ``segment`` positions to the next of ``capacity`` blocks (a :class:`Trace`;
    blocks past the capacity are dropped, and ``Trace.used`` says how many were
    asked for). The runs and their results are the same bits either way.

    Returns:
      (Result with leaves (n, ...), iterations (S,) int32 per stage, the S stage
      widths (Python ints), the :class:`Trace` or None without a capacity).
    """
    p_axes, e_axes = batch_axes(params, env)
    return run_lanes(
        robot_program(options, rules),
        (starts, params, env),
        (0, p_axes, e_axes),
        n_valid,
        options.max_steps,
        lanes,
        segment,
        capacity,
    )


def run_lanes(
    program: LaneProgram,
    inputs,
    axes,
    n_valid,
    max_steps: int,
    lanes: int,
    segment: int,
    capacity: int = 0,
):
    """Runs ``n_valid`` of the ``n`` runs of ``inputs`` on one refilled lane pool of ``program``.

    Args:
      program: the :class:`LaneProgram`.
      inputs: the batch's inputs, a pytree whose leaves are per run (a leading axis n, where ``axes``
        says 0) or shared (``axes`` None); at least one leaf per run.
      axes: ``inputs``' ``vmap`` axes (0 or None per leaf; a None input stays None).
      n_valid: () int32, the first rows to run.
      max_steps: a run's step limit (bounds the loop).
      lanes, segment: the pool width and the steps between refills.
      capacity: trace blocks (the program's ``run`` must give positions), 0: none.

    Returns:
      (results with leaves (n, ...), iterations (S,) int32 per stage, the S stage widths (Python ints),
      the :class:`Trace` or None without a capacity).
    """
    is_none = lambda x: x is None  # noqa: E731
    pairs = zip(jax.tree.leaves(inputs, is_leaf=is_none), jax.tree.leaves(axes, is_leaf=is_none))
    flat = [x for x, ax in pairs if ax == 0 and x is not None]
    n = flat[0].shape[0]
    w = min(lanes, n)

    def lane_inputs(lane):
        return take(inputs, axes, jnp.minimum(lane, n - 1))

    def fresh(lane, live):
        st = jax.vmap(program.init, in_axes=(axes,))(lane_inputs(lane))
        return st._replace(status=jnp.where(live, Status.RUNNING, _IDLE).astype(jnp.int32))

    def run_segment(inp, st):
        return program.run(inp, st, segment, bool(capacity))

    def body(pl: _Pool, refill: bool = True) -> _Pool:
        lane, st, next_run = pl.lane, pl.state, pl.next_run
        if refill:  # idle lanes take the next pending runs (at the start: every lane)
            idle = lane >= n
            new = next_run + jnp.cumsum(idle, dtype=jnp.int32) - 1
            starting = idle & (new < n_valid)
            lane = jnp.where(starting, new, lane)
            new_st = fresh(lane, starting)
            st = jax.tree.map(lambda a, f: jnp.where(idle.reshape((-1,) + (1,) * (a.ndim - 1)), f, a), st, new_st)
            next_run = next_run + jnp.sum(starting, dtype=jnp.int32)
        inp = lane_inputs(lane)
        running = (lane < n) & (st.status == Status.RUNNING)
        st, ys = jax.vmap(run_segment, in_axes=(axes, 0))(inp, st)
        trace, lane_seg = pl.trace, pl.lane_seg
        if capacity:  # each running lane's positions (W, segment, 2) to the next free blocks
            assert trace is not None and lane_seg is not None  # made with the capacity (static)
            if refill:
                lane_seg = jnp.where(starting, 0, lane_seg)
            to = jnp.where(running, trace.used + jnp.cumsum(running, dtype=jnp.int32) - 1, capacity)
            trace = Trace(
                blocks=trace.blocks.at[to].set(ys, mode="drop"),
                run=trace.run.at[to].set(lane, mode="drop"),
                seq=trace.seq.at[to].set(lane_seg, mode="drop"),
                used=trace.used + jnp.sum(running, dtype=jnp.int32),
            )
            lane_seg = lane_seg + running.astype(jnp.int32)
        done = st.status != Status.RUNNING
        dest = jnp.where(done & (lane < n), lane, n)
        res = jax.vmap(program.finish, in_axes=(axes, 0))(inp, st)
        out = jax.tree.map(lambda o, r: o.at[dest].set(r, mode="drop"), pl.out, res)
        # a finished lane goes idle (refilled at the next segment while runs are pending)
        return _Pool(
            lane=jnp.where(done, n, lane),
            state=st,
            next_run=next_run,
            out=out,
            iterations=pl.iterations + segment,
            trace=trace,
            lane_seg=lane_seg,
        )

    # Every lane starts idle, with a placeholder state: the first segment's refill
    # starts the first runs, so the program holds one copy of ``init``, not two.
    lane0 = jnp.full((w,), n, jnp.int32)
    shapes = jax.eval_shape(fresh, lane0, lane0 < 0)
    state0 = jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), shapes)
    res_shapes = jax.eval_shape(jax.vmap(program.finish, in_axes=(axes, 0)), lane_inputs(lane0), shapes)
    out0 = jax.tree.map(lambda a: jnp.zeros((n,) + a.shape[1:], a.dtype), res_shapes)
    out0 = out0._replace(status=jnp.full((n,), _IDLE, jnp.int32))
    pl = _Pool(
        lane=lane0,
        state=state0._replace(status=jnp.full((w,), _IDLE, jnp.int32)),
        next_run=jnp.zeros((), jnp.int32),
        out=out0,
        iterations=jnp.zeros((), jnp.int32),
    )
    if capacity:
        pl = pl._replace(
            trace=Trace(
                blocks=jnp.zeros((capacity, segment, 2), res_shapes.final.dtype),
                run=jnp.full((capacity,), n, jnp.int32),
                seq=jnp.zeros((capacity,), jnp.int32),
                used=jnp.zeros((), jnp.int32),
            ),
            lane_seg=jnp.zeros((w,), jnp.int32),
        )
    # The tail: once no run is pending and the live lanes fit the next stage's
    # narrower pool, they are moved to it (stable order). The last stage runs
    # until every lane is idle.
    widths = stage_widths(w)
    per_run = -(-(max_steps + 1) // segment) + 1  # segments one run can span (a refill may start it late)
    # in steps, as ``iterations`` counts; capped below int32's range, which no correct stage reaches
    bound = jnp.minimum((jnp.asarray(n_valid, jnp.float32) + 1.0) * float(per_run * segment), 2.0e9)
    iterations = []
    for k, width in enumerate(widths):
        if k:
            order = jnp.argsort(pl.lane >= n, stable=True)[:width]
            pl = pl._replace(lane=pl.lane[order], state=jax.tree.map(lambda a, o=order: a[o], pl.state))
            if pl.lane_seg is not None:
                pl = pl._replace(lane_seg=pl.lane_seg[order])
        nxt = widths[k + 1] if k + 1 < len(widths) else 0

        def cond(p, nxt=nxt):
            # stage 0 (the only one that refills) runs until every run has been started and the live lanes
            # fit the next stage; the last stage until every lane is idle. A run takes at most
            # ceil((max_steps + 1) / segment) segments and stage 0 starts a run in every segment that has
            # an idle lane, so a stage never needs more than `bound` steps of iterations: the loop is
            # bounded even if a fault left a run unstartable (its row then keeps the idle status and 0 steps)
            live = jnp.sum(p.lane < n, dtype=jnp.int32)
            pending = n_valid - p.next_run
            more = (pending > 0) | (live > nxt)
            return more & (p.iterations.astype(jnp.float32) < bound)

        stage_body = functools.partial(body, refill=k == 0)  # later stages start when nothing is pending
        pl = jax.lax.while_loop(cond, stage_body, pl._replace(iterations=jnp.zeros((), jnp.int32)))
        iterations.append(pl.iterations)
    return pl.out, jnp.stack(iterations), widths, pl.trace
