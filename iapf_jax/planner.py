"""One planner run: force, auxiliary force v, heading, stop rules and metrics.

``plan`` plans one path from one start with one parameter set, on a bounded
``lax.while_loop``; batch it with ``jax.vmap`` from outside (see ``sweep``).
It never raises inside a trace: every run ends with a :class:`Status` code.
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from . import potentials as pot
from .types import Array, Env, Options, Params, Result, Status

# Above this many obstacles the "auto" obstacle loop switches to one vectorised op:
# the unrolled loop's compile time grows with the count (measured in the lane pool,
# E6-like float32: 4 s at 16, 8 s at 32, 18 s at 64 obstacles) while its speed-up
# fades (1.3x at 16, 1.2x at 32, 1.0x at 64; 128 unrolled is 5.6x slower).
_UNROLL_MAX = 32


def _as_dtype(start, params: Params, env: Env):
    start = jnp.asarray(start)
    dtype = start.dtype if jnp.issubdtype(start.dtype, jnp.floating) else jnp.zeros(()).dtype
    cast = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return cast(start), jax.tree.map(cast, params), jax.tree.map(cast, env)


def unrolls(n_obstacles: int, options: Options) -> bool:
    """Whether ``options.obstacle_loop`` writes the sum over ``n_obstacles`` as an unrolled loop."""
    return options.obstacle_loop == "unrolled" or (options.obstacle_loop == "auto" and n_obstacles <= _UNROLL_MAX)


def repulsive_fn(params: Params, env: Env, options: Options):
    """Returns ``u(x, y) -> (U_rep, min surface distance)`` with run constants hoisted.

    The adaptive r_i, eta_i (eqs 20-21) depend only on the goal and obstacles, so
    they are computed once per run here rather than at every step. With
    ``options.obstacle_loop`` "unrolled" the sum over obstacles is a Python loop
    over the static obstacle count (under ``vmap`` each obstacle's term becomes
    elementwise work on contiguous (B,) arrays, which XLA:CPU fuses well);
    "vectorized" is one op on the (N, 2) array ((B, N) temporaries and reduce
    ops under ``vmap``); "auto" unrolls up to ``_UNROLL_MAX`` (32) obstacles. Both forms are the
    same function (tests check they agree). ``u`` takes the two coordinates as
    separate scalars (see :func:`_repulsion`).
    """
    n_obs = env.obstacles.shape[0]
    if options.method == "iapf":
        r_i, eta_i = pot.adaptive_gains(params, env)
        terms = lambda s, i: pot.iapf_repulsive_terms(s, r_i[i], eta_i[i], params.m)  # noqa: E731
    else:
        terms = lambda s, i: pot.tapf_repulsive_terms(s, params.r, params.eta)  # noqa: E731
    unroll = unrolls(n_obs, options)

    def u(x, y):
        if n_obs == 0:
            return jnp.zeros((), x.dtype), jnp.asarray(jnp.inf, x.dtype)
        ox, oy = env.obstacles[:, 0], env.obstacles[:, 1]
        if not unroll:
            s = _norm2(x - ox, y - oy) - env.obstacle_radius
            return jnp.sum(terms(s, slice(None))), jnp.min(s)
        total, min_s = 0.0, jnp.inf
        for i in range(n_obs):
            s = _norm2(x - ox[i], y - oy[i]) - env.obstacle_radius[i]
            total = total + terms(s, i)
            min_s = jnp.minimum(min_s, s)
        return total, min_s

    return u


def _repulsion(x: Array, y: Array, params: Params, env: Env, options: Options, u):
    """(F_rep,x, F_rep,y, min S) at the point (x, y): the costly part of a step, on scalars.

    The step works on the two coordinates as separate scalars, never on a (2,)
    vector sliced apart: sums over a size-2 axis become reduce ops that split
    XLA:CPU's fusions under a wide ``vmap``.
    """
    if options.force == "eq22" and options.method == "iapf":
        f_rep = pot.iapf_repulsive_force_eq22(jnp.stack([x, y]), params, env)
        _, min_s = u(x, y)
        return f_rep[0], f_rep[1], min_s
    (gx, gy), min_s = jax.grad(u, argnums=(0, 1), has_aux=True)(x, y)
    return -gx, -gy, min_s


def _forces(x: Array, y: Array, rx: Array, ry: Array, params: Params, env: Env, options: Options):
    """Eqs 16-19 at (x, y) given its repulsion (rx, ry): (F_x, F_y, v, F_ynew)."""
    fx = -params.xi * (x - env.goal[0]) + rx  # eq 16 (quadratic attraction, ERRATA 1)
    fy = -params.xi * (y - env.goal[1]) + ry
    if options.method == "iapf" and options.aux:
        # eq 18 with the sign that reproduces Table III (ERRATA 3): v = F_rep,x * sigmoid
        v = rx * jax.nn.sigmoid(fy - params.n_aux * fx)
    else:
        v = jnp.zeros_like(fx)
    return fx, fy, v, fy + v


def force_terms(q: Array, params: Params, env: Env, options: Options = Options(), u=None):
    """Forces at ``q`` (2,), eqs 16-19.

    Returns:
      (F_x, F_y, v, F_ynew, F_rep (2,), min surface distance). v is zero for the
      T-APF or with ``options.aux`` off.
    """
    if u is None:
        u = repulsive_fn(params, env, options)
    rx, ry, min_s = _repulsion(q[0], q[1], params, env, options, u)
    fx, fy, v, fynew = _forces(q[0], q[1], rx, ry, params, env, options)
    return fx, fy, v, fynew, jnp.stack([rx, ry]), min_s


def _norm2(dx: Array, dy: Array) -> Array:
    """|(dx, dy)|, elementwise (no reduce op); 0 with a zero gradient at the origin."""
    return pot.safe_sqrt(dx * dx + dy * dy)


def _heading(fx: Array, fy: Array) -> tuple[Array, Array]:
    """(cos delta, sin delta) of the force, as two scalars; see :func:`heading`."""
    sq = fx * fx + fy * fy
    ok = sq > 0
    inv = jnp.where(ok, jax.lax.rsqrt(jnp.where(ok, sq, 1.0)), 0.0)
    return jnp.where(ok, fx * inv, 1.0), fy * inv


def _pack(rx: Array, ry: Array) -> Array:
    """The carried repulsion: one complex value for float32/float64 (see ``make_step``), else a (2,) stack."""
    if rx.dtype in (jnp.float32, jnp.float64):
        return jax.lax.complex(rx, ry)
    return jnp.stack([rx, ry])  # float16 / bfloat16 have no complex type


def _unpack(rep: Array) -> tuple[Array, Array]:
    if jnp.iscomplexobj(rep):
        return jnp.real(rep), jnp.imag(rep)
    return rep[0], rep[1]


def heading(fx: Array, fy: Array) -> Array:
    """Unit vector (cos delta, sin delta), delta = atan2(fy, fx) (eqs 10-11, ERRATA 8).

    Written as F/|F| (the same vector, one rounding apart) with the input masked,
    so a zero force gives (1, 0) = atan2(0, 0)'s heading and a finite gradient.
    """
    return jnp.stack(_heading(fx, fy))


class _State(NamedTuple):
    """One run's loop state: the position as two scalars (see :func:`_repulsion`)
    and the repulsion there, computed by the step that moved to it (or by
    :func:`init_state`), so that a step evaluates the gradient once, at its end.
    """

    x: Array  # ()
    y: Array  # ()
    rep: Array  # () complex F_rep,x + i F_rep,y at (x, y) ((2,) for float16/bfloat16)
    min_s: Array  # () smallest surface distance at (x, y)
    steps: Array  # () int32
    status: Array  # () int32
    d_trav: Array  # ()
    min_clear: Array  # ()
    e_rg: Array  # () goal distance of q, computed where q is decided (the last step)
    anchor_x: Array  # () position at the last trap check
    anchor_y: Array  # ()
    traj: Array  # (max_steps + 1, 2) or (0, 2)
    forces: Array  # (max_steps, 4) or (0, 4)

    @property
    def q(self) -> Array:
        """(2,) position."""
        return jnp.stack([self.x, self.y], axis=-1)


def make_step(params: Params, env: Env, options: Options):
    """Returns the loop body ``step(state) -> state`` of one run.

    A finished state (status != RUNNING) passes through unchanged, so the same
    body serves ``while_loop`` and a bounded ``scan`` with a done mask.
    """
    u = repulsive_fn(params, env, options)
    window_dist = options.trap_ratio * options.trap_window * params.c

    def step_fun(st: _State) -> _State:
        x, y = st.x, st.y
        running = st.status == Status.RUNNING
        fx, fy, v, fynew = _forces(x, y, *_unpack(st.rep), params, env, options)
        clear = st.min_s - env.robot_radius
        dgoal = _norm2(x - env.goal[0], y - env.goal[1])
        check_trap = (st.steps > 0) & (st.steps % options.trap_window == 0)
        trapped = check_trap & (_norm2(x - st.anchor_x, y - st.anchor_y) < window_dist)
        # the first rule that holds decides (nested where: elementwise, unlike
        # jnp.select's argmax, so it fuses with the rest of the step)
        status = jnp.int32(Status.RUNNING)
        for cond, code in (
            (st.steps >= options.max_steps, Status.MAX_STEPS),
            (trapped, Status.TRAPPED),
            (clear <= 0, Status.COLLIDED),
            (dgoal < params.tol, Status.REACHED),
        ):
            status = jnp.where(cond, jnp.int32(code), status)
        status = jnp.where(running, status, st.status)
        move = status == Status.RUNNING
        hx, hy = _heading(fx, fynew)
        x_new = jnp.where(move, x + params.c * hx, x)
        y_new = jnp.where(move, y + params.c * hy, y)
        # the repulsion at the new point, for the next step, carried as ONE complex
        # value: under vmap XLA:CPU then computes the whole gradient in one fusion
        # whose real and imaginary parts share every intermediate (as two outputs,
        # or a (2,) stack, it is recomputed per output; docs/performance.md:
        # 16.2 against 10.0 and 6.9 M lane-steps/s per core)
        rx, ry, min_s = _repulsion(x_new, y_new, params, env, options, u)
        steps = st.steps + move.astype(jnp.int32)
        traj, forces = st.traj, st.forces
        if options.record:
            traj = jnp.where(move, traj.at[steps].set(jnp.stack([x_new, y_new])), traj)
            forces = jnp.where(move, forces.at[st.steps].set(jnp.stack([fx, fy, v, fynew])), forces)
        return _State(
            x=x_new,
            y=y_new,
            rep=_pack(rx, ry),
            min_s=min_s,
            steps=steps,
            status=status,
            d_trav=st.d_trav + jnp.where(move, _norm2(x_new - x, y_new - y), 0.0),
            min_clear=jnp.where(running, jnp.minimum(st.min_clear, clear), st.min_clear),
            # the run ends at the q of the step that decides the status, so E_rg is
            # that step's dgoal: the same arithmetic in a batched and a single run
            e_rg=jnp.where(running, dgoal, st.e_rg),
            anchor_x=jnp.where(running & check_trap, x, st.anchor_x),
            anchor_y=jnp.where(running & check_trap, y, st.anchor_y),
            traj=traj,
            forces=forces,
        )

    return step_fun


def init_state(start: Array, params: Params, env: Env, options: Options) -> _State:
    """The loop state before the first step, from ``start`` (2,) (its repulsion included)."""
    dtype = start.dtype
    rx, ry, min_s = _repulsion(start[0], start[1], params, env, options, repulsive_fn(params, env, options))
    n_traj = options.max_steps + 1 if options.record else 0
    n_force = options.max_steps if options.record else 0
    return _State(
        x=start[0],
        y=start[1],
        rep=_pack(rx, ry),
        min_s=min_s,
        steps=jnp.zeros((), jnp.int32),
        status=jnp.asarray(Status.RUNNING, jnp.int32),
        d_trav=jnp.zeros((), dtype),
        min_clear=jnp.asarray(jnp.inf, dtype),
        e_rg=jnp.asarray(jnp.inf, dtype),
        anchor_x=start[0],
        anchor_y=start[1],
        traj=jnp.zeros((n_traj, 2), dtype).at[:1].set(start),
        forces=jnp.zeros((n_force, 4), dtype),
    )


def finish(st: _State, options: Options) -> Result:
    """The :class:`Result` of a final loop state."""
    traj = forces = None
    if options.record:
        idx = jnp.arange(st.traj.shape[0], dtype=jnp.int32)[:, None]
        traj = jnp.where(idx <= st.steps, st.traj, st.q)
        forces = st.forces
    return Result(
        status=st.status,
        steps=st.steps,
        e_rg=st.e_rg,
        d_trav=st.d_trav,
        min_clearance=st.min_clear,
        final=st.q,
        trajectory=traj,
        forces=forces,
    )


def plan(start: Array, params: Params, env: Env, options: Options = Options()) -> Result:
    """Plans one path with the I-APF (or T-APF) from ``start`` (2,).

    At each visited point q, in this order: if |q - q_g| < tol the run has
    REACHED; if q is on or inside an obstacle (clearance <= 0) it has COLLIDED;
    every ``trap_window`` moves, if the net displacement since the last check is
    below ``trap_ratio * trap_window * c`` it is TRAPPED; after ``max_steps``
    moves it stops with MAX_STEPS. Otherwise it moves c along the heading of
    (F_x, F_ynew).

    The float dtype of ``start`` sets the dtype of the whole run. Jit it with
    ``jax.jit(plan, static_argnames="options")``. ``options.loop`` picks the
    loop kind (see :func:`run_loop`): the default ``"while"`` is forward-mode
    differentiable only (``jax.jvp``/``jacfwd``); ``"scan"`` and
    ``"checkpointed"`` give the same outcome and also support reverse mode.

    Args:
      start: (2,) start position.
      params: :class:`Params` of scalars.
      env: :class:`Env`.
      options: static :class:`Options`.

    Returns:
      a :class:`Result` of scalars (and (max_steps + 1, 2) / (max_steps, 4)
      buffers with ``options.record``).
    """
    start, params, env = _as_dtype(start, params, env)
    step_fun = make_step(params, env, options)
    st = run_loop(step_fun, init_state(start, params, env, options), lambda st: st.status == Status.RUNNING, options)
    return finish(st, options)


def checkpoint_block(n_iter: int) -> int:
    """Steps per checkpointed block of the ``"checkpointed"`` loop: ceil(sqrt(n_iter))."""
    return math.isqrt(n_iter - 1) + 1 if n_iter > 1 else 1


def run_loop(body: Callable, carry, running: Callable, options: Options):
    """Iterates ``body`` (which passes finished carries through unchanged).

    ``options.loop`` picks the kind; each gives the same final carry:
      ``"while"``: ``lax.while_loop`` while ``running(carry)``; no reverse mode.
      ``"scan"``: ``lax.scan`` of ``max_steps + 1`` iterations (a run never needs
      more); reverse mode stores every iteration's residuals.
      ``"checkpointed"``: an outer scan over blocks of ``checkpoint_block(n)``
      iterations, each block under ``jax.checkpoint``: reverse mode stores one
      carry per block plus one block's residuals, O(sqrt(max_steps)) memory.

    Args:
      body: ``carry -> carry``.
      carry: the initial loop state (a pytree).
      running: ``carry -> bool array``; used by the while kind only.
      options: static :class:`Options` (``loop`` and ``max_steps``).
    """
    n_iter = options.max_steps + 1
    if options.loop == "while":
        return jax.lax.while_loop(running, body, carry)
    scan_body = lambda c, _: (body(c), None)  # noqa: E731
    if options.loop == "scan":
        return jax.lax.scan(scan_body, carry, None, length=n_iter)[0]
    k = checkpoint_block(n_iter)
    block = jax.checkpoint(lambda c: jax.lax.scan(scan_body, c, None, length=k)[0], prevent_cse=False)
    # ceil(n_iter / k) blocks: the few extra iterations see a finished carry.
    return jax.lax.scan(lambda c, _: (block(c), None), carry, None, length=-(-n_iter // k))[0]
