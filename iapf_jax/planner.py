"""One planner run: force, auxiliary force v, heading, stop rules and metrics.

:func:`make_stepper` builds the :class:`Stepper` of one run (``init``, ``step``,
``finish``); :func:`plan` iterates it on a bounded loop (:mod:`iapf_jax.loops`)
and :mod:`iapf_jax.batch` runs many steppers at once. Nothing here raises inside
a trace: every run ends with a :class:`Status` code.

Extension points: a new potential is a :class:`iapf_jax.potentials.Method`;
the auxiliary force and the heading are the :class:`Rules` of a run; the stop
rules are :func:`stop_status`.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import potentials as pot
from .layout import check_env
from .loops import run_loop
from .programs import stored_jit
from .types import Array, Env, Options, Params, Result, Status, as_dtype, check_params

__all__ = [
    "AuxRule",
    "HeadingRule",
    "MAX_PATH_POINTS",
    "PrecisionWarning",
    "Rules",
    "State",
    "Stepper",
    "as_start",
    "aux_eq18",
    "check_inputs",
    "check_settings",
    "force_terms",
    "heading",
    "is_running",
    "make_stepper",
    "plan",
    "plan_path",
    "run_steps",
    "stop_status",
    "unit_heading",
]

# (F_x, F_y, F_rep,x, F_rep,y, params) -> v, the auxiliary force added to F_y (eq 19)
AuxRule = Callable[[Array, Array, Array, Array, Params], Array]
# (F_x, F_ynew) -> (cos delta, sin delta), the unit heading of a move (eqs 10-11)
HeadingRule = Callable[[Array, Array], tuple[Array, Array]]


def aux_eq18(fx: Array, fy: Array, rx: Array, ry: Array, params: Params) -> Array:
    """Eq 18 with the sign that reproduces Table III (docs/reading.md, R3): v = F_rep,x sigmoid(F_y - n F_x)."""
    return rx * jax.nn.sigmoid(fy - params.n_aux * fx)


def unit_heading(fx: Array, fy: Array) -> tuple[Array, Array]:
    """(cos delta, sin delta) of the force, delta = atan2(fy, fx) (eqs 10-11, docs/reading.md, R8).

    Written as F/|F| (the same vector, one rounding apart) with the input masked,
    so a zero force gives (1, 0) = atan2(0, 0)'s heading and a finite gradient.
    """
    sq = fx * fx + fy * fy
    ok = sq > 0
    inv = pot.safe_mask(ok, jax.lax.rsqrt, sq)
    return jnp.where(ok, fx * inv, 1.0), fy * inv


class Rules(NamedTuple):
    """The replaceable formulas of a step (hashable: a static argument of ``plan``).

    Attributes:
      aux: the auxiliary force v (:data:`AuxRule`); applied when the method has
        one and ``Options.aux`` is on.
      heading: the unit heading of a move (:data:`HeadingRule`).
    """

    aux: AuxRule = aux_eq18
    heading: HeadingRule = unit_heading


def heading(fx: Array, fy: Array) -> Array:
    """Unit vector (cos delta, sin delta) of the force (fx, fy); (1, 0) for a zero force. Shape (2,)."""
    return jnp.stack(unit_heading(fx, fy))


def stop_status(
    steps: Array,
    dgoal: Array,
    clearance: Array,
    trapped: Array,
    finite: Array,
    params: Params,
    options: Options,
) -> Array:
    """The stop rules, in one place: the int32 :class:`Status` at a visited point (RUNNING: move on).

    The first rule that holds decides: INVALID (not ``finite``: the position or
    the force is NaN or inf, or the clearance NaN; the masked distances would
    read 0 and fake an arrival), REACHED (goal distance ``dgoal`` < tol), COLLIDED (``clearance``
    <= 0), TRAPPED (``trapped``, the window test), MAX_STEPS (``steps`` >=
    ``options.max_steps``). Written as nested ``where`` (elementwise, unlike
    ``jnp.select``'s argmax, so it fuses with the rest of the step).
    """
    status = jnp.int32(Status.RUNNING)
    for cond, code in (
        (steps >= options.max_steps, Status.MAX_STEPS),
        (trapped, Status.TRAPPED),
        (clearance <= 0, Status.COLLIDED),
        (dgoal < params.tol, Status.REACHED),
        (~finite, Status.INVALID),
    ):
        status = jnp.where(cond, jnp.int32(code), status)
    return status


class State(NamedTuple):
    """One run's loop state.

    The position is two scalars (see :func:`iapf_jax.potentials.norm2`); the
    repulsion there is computed by the step that moved to it (or by ``init``),
    so a step evaluates the gradient once, at its end.
    """

    x: Array  # ()
    y: Array  # ()
    rep: Array  # () complex F_rep,x + i F_rep,y at (x, y) ((2,) for float16/bfloat16)
    steps: Array  # () int32
    status: Array  # () int32
    d_trav: Array  # ()
    min_clear: Array  # ()
    e_rg: Array  # () goal distance of q, computed where q is decided (the last step)
    anchor_x: Array  # () position at the last trap check
    anchor_y: Array  # ()
    traj: Array  # (max_steps + 1, 2) or (0, 2)
    forces: Array  # (max_steps, 4) or (0, 4)
    virt: Array  # (K, 2) virtual obstacles (a method with ``escape`` K; else (0, 2))
    n_virt: Array  # () int32 virtual obstacles placed
    # the neighbour list of a culled run (Options.obstacle_loop): a (4 + C, cull_k) table (potentials.listed),
    # or (cull_k,) int32 indices for a method without constants; else (0,)
    near: Array
    near_at: Array  # (2,) d_trav where it was chosen and the (k+1)-th surface distance there (else (0,))

    @property
    def q(self) -> Array:
        """(2,) position."""
        return jnp.stack([self.x, self.y], axis=-1)


class Stepper(NamedTuple):
    """The functions of one run, built by :func:`make_stepper`.

    Attributes:
      init: ``start (2,) -> State``, the state before the first move.
      step: ``State -> State``, one move; a finished state (status != RUNNING)
        passes through unchanged, so any loop kind can iterate it.
      finish: ``State -> Result``.
      every: a culled run (``Options.obstacle_loop="culled"``) chooses its neighbour list again at the
        moves that are multiples of ``every`` (0: not culled) ...
      refresh: ... ``State -> State``, the list chosen again if due (a select, not a branch) ...
      move: ... and ``State -> State``, a step that keeps the list: ``step`` is ``move(refresh(st))``
        with ``refresh`` under a branch. A loop over blocks of ``every`` moves from a multiple of it
        calls ``refresh`` once per block (:func:`run_steps`), the same run without a branch per step.
      reforce: ``State -> State``, the carried repulsion computed again at the state's point (a team's
        robot, whose world moved since: :mod:`iapf_jax.team`).
    """

    init: Callable[[Array], State]
    step: Callable[[State], State]
    finish: Callable[[State], Result]
    every: int = 0
    refresh: Callable[[State], State] = lambda st: st
    move: Callable[[State], State] | None = None
    reforce: Callable[[State], State] | None = None


def run_steps(stepper: Stepper, st: State, length: int, trace: bool = False):
    """``length`` moves of ``stepper`` from ``st`` (a stopped run stays put): the state after, and with
    ``trace`` the position after each move (length, 2), else None.

    A culled run whose list interval divides ``length`` runs blocks of ``stepper.every`` moves, the
    list chosen once per block; the same bits as ``length`` calls of ``stepper.step``.
    """

    def body(s, _):
        s = stepper.step(s)
        return s, jnp.stack([s.x, s.y]) if trace else None

    if stepper.every and stepper.move is not None and length % stepper.every == 0:
        move = stepper.move

        def block(s, _):
            s = stepper.refresh(s)
            listed = s.near  # a constant of the block's loop (XLA reads it as one), not a loop carry

            def inner(s, _):
                s = move(s, listed)
                return s, jnp.stack([s.x, s.y]) if trace else None

            return jax.lax.scan(inner, s, None, length=stepper.every)

        if not trace:
            return jax.lax.fori_loop(0, length // stepper.every, lambda i, s: block(s, None)[0], st), None
        st, ys = jax.lax.scan(block, st, None, length=length // stepper.every)
        return st, ys.reshape(length, 2)
    if not trace:
        return jax.lax.fori_loop(0, length, lambda i, s: stepper.step(s), st), None
    return jax.lax.scan(body, st, None, length=length)


def _pack(rx: Array, ry: Array) -> Array:
    """The carried repulsion: one complex value for float32/float64, else a (2,) stack.

    As one complex output XLA:CPU computes the whole gradient in one fusion whose
    real and imaginary parts share every intermediate; as two outputs or a (2,)
    stack it recomputes it per output (measured in docs/performance.md).
    """
    if rx.dtype in (jnp.float32, jnp.float64):
        return jax.lax.complex(rx, ry)
    return jnp.stack([rx, ry])  # float16 / bfloat16 have no complex type


def _unpack(rep: Array) -> tuple[Array, Array]:
    if jnp.iscomplexobj(rep):
        return jnp.real(rep), jnp.imag(rep)
    return rep[0], rep[1]


def _force_fns(params: Params, env: Env, options: Options, rules: Rules):
    """(repulsion(x, y) -> (F_rep,x, F_rep,y), min_s(x, y) -> min S, forces(x, y, rx, ry) -> (F_x, F_y, v, F_ynew))."""
    method = pot.get_method(options.method)
    if options.force == "eq22" and method.closed_form is None:
        raise ValueError(f"force='eq22' is a closed form of the iapf method; method {options.method!r} has none")
    u = pot.repulsive_fn(params, env, options.method, options.obstacle_loop, options.cull_k)
    u_virtual = pot.virtual_fn(params, env, method.goal_fade) if method.escape else None

    def u_at(t):
        """The repulsion of the world at time ``t`` (a static world: ``u``, whatever ``t``)."""
        if not env.moving:
            return u
        return pot.moving_repulsive_fn(params, env, t, options.method)

    def repulsion(x, y, virt=None, n_virt=None, near=None, t=None):
        """(F_rep,x, F_rep,y) at (x, y) (at time ``t`` with moving discs), with the virtual obstacles if
        given (over ``near`` if given)."""
        if options.force == "eq22":
            f_rep = method.closed_form(jnp.stack([x, y]), params, pot.at_time(env, t) if env.moving else env)
            return f_rep[0], f_rep[1]
        u_t = u_at(t)

        def total(x, y):
            value = u_t(x, y, near)[0]
            if u_virtual is not None and virt is not None:
                value = value + u_virtual(x, y, virt, n_virt)
            return value

        gx, gy = jax.grad(total, argnums=(0, 1))(x, y)
        return -gx, -gy

    def min_s(x, y, near=None, t=None):
        """The smallest surface distance of the real obstacles at (x, y) (of those in ``near`` if given)."""
        return u_at(t)(x, y, near)[1]

    with_aux = method.aux and options.aux

    def forces(x, y, rx, ry):
        fx = -params.xi * (x - env.goal[0]) + rx  # eq 16 (quadratic attraction, docs/reading.md R1)
        fy = -params.xi * (y - env.goal[1]) + ry
        v = rules.aux(fx, fy, rx, ry, params) if with_aux else jnp.zeros_like(fx)
        return fx, fy, v, fy + v  # eq 19

    return repulsion, min_s, forces


def make_stepper(params: Params, env: Env, options: Options = Options(), rules: Rules = Rules()) -> Stepper:
    """The :class:`Stepper` of one run; ``params``, ``env`` already in the run's dtype (see ``as_dtype``).

    Raises (before any trace): ValueError for an unknown method or a force kind
    the method lacks.
    """
    repulsion, min_surface, forces = _force_fns(params, env, options, rules)
    window_dist = options.trap_ratio * options.trap_window * params.c
    method = pot.get_method(options.method)
    n_escape = method.escape
    cull = pot.culls(int(jnp.shape(env.obstacles)[0]), options.obstacle_loop, options.cull_k) and not env.moving
    moving = env.moving

    def time_of(steps):
        """The time at the point after ``steps`` moves (moving discs; else None)."""
        if not moving:
            return None
        return steps.astype(env.obstacles.dtype) * (1.0 if env.dt is None else env.dt)

    def choose(x, y, d_trav):
        """The neighbour list at (x, y) and where it was chosen (culled runs; else empty)."""
        if not cull:
            return jnp.zeros((0,), jnp.int32), jnp.zeros((0,), x.dtype)
        if method.constants is not None and method.term is not None:  # the listed rows, no gather per step
            near, s_next = pot.listed(params, env, options.method, x, y, options.cull_k)
            near = near.astype(x.dtype)
        else:
            near, s_next = pot.nearest(x, y, env, options.cull_k)
        return near, jnp.stack([d_trav, s_next.astype(x.dtype)])

    def init(start: Array) -> State:
        dtype = start.dtype
        virt, n_virt = jnp.zeros((n_escape, 2), dtype), jnp.zeros((), jnp.int32)
        near, near_at = choose(start[0], start[1], jnp.zeros((), dtype))
        rx, ry = repulsion(start[0], start[1], virt, n_virt, near if cull else None, time_of(jnp.zeros((), jnp.int32)))
        n_traj = options.max_steps + 1 if options.record else 0
        n_force = options.max_steps if options.record else 0
        return State(
            x=start[0],
            y=start[1],
            rep=_pack(rx, ry),
            steps=jnp.zeros((), jnp.int32),
            status=jnp.asarray(Status.RUNNING, jnp.int32),
            d_trav=jnp.zeros((), dtype),
            min_clear=jnp.asarray(jnp.inf, dtype),
            e_rg=jnp.asarray(jnp.inf, dtype),
            anchor_x=start[0],
            anchor_y=start[1],
            traj=jnp.zeros((n_traj, 2), dtype).at[:1].set(start),
            forces=jnp.zeros((n_force, 4), dtype),
            virt=virt,
            n_virt=n_virt,
            near=near,
            near_at=near_at,
        )

    def move(st: State, listed: Array | None = None) -> State:
        x, y = st.x, st.y
        running = st.status == Status.RUNNING
        fx, fy, v, fynew = forces(x, y, *_unpack(st.rep))
        near = (st.near if listed is None else listed) if cull else None
        t = time_of(st.steps)
        s_min = min_surface(x, y, near, t)
        if cull:  # an obstacle off the list is at least the (k+1)-th distance less the way since away
            s_min = jnp.minimum(s_min, st.near_at[1] - (st.d_trav - st.near_at[0]))
        clear = s_min - env.robot_radius
        dgoal = pot.norm2(x - env.goal[0], y - env.goal[1])
        check_trap = (st.steps > 0) & (st.steps % options.trap_window == 0)
        trapped = check_trap & (pot.norm2(x - st.anchor_x, y - st.anchor_y) < window_dist)
        virt, n_virt = st.virt, st.n_virt
        if n_escape:
            # settling at the goal is no trap; elsewhere a trap places a virtual obstacle while any is left
            trapped = trapped & (dgoal >= 2 * params.c)
            escape = running & trapped & (n_virt < n_escape)
            trapped = trapped & (n_virt >= n_escape)
            # a select, not a scatter: XLA:CPU compiles a small loop as one kernel only without scatters
            slot = jnp.arange(n_escape, dtype=jnp.int32) == jnp.minimum(n_virt, n_escape - 1)
            virt = jnp.where(escape & slot[:, None], jnp.stack([x, y]), virt)
            n_virt = n_virt + escape.astype(jnp.int32)
        # the clearance test reads the running minimum: a run stops at its first point with clear <= 0, so for
        # a running lane min_clear <= 0 exactly when clear <= 0; reading one value keeps the 12 distances in one
        # fusion (XLA:CPU writes out an expensive op, here sqrt, that two fusions read)
        min_clear = jnp.where(running, jnp.minimum(st.min_clear, clear), st.min_clear)
        # |F|^2 too: a finite force too large to square would give a zero heading (rsqrt(inf)); a NaN
        # clearance (a NaN radius in a traced world; the minimum keeps it) would switch the collision test off.
        # Read from min_clear, not clear: a second reader of clear split the step's fusion (0.7x steps/s)
        finite = jnp.isfinite(x) & jnp.isfinite(y) & jnp.isfinite(fx * fx + fynew * fynew) & ~jnp.isnan(min_clear)
        # with moving discs a collision on the last move is seen at its end point: it outranks the arrival
        reach = jnp.where(min_clear <= 0, jnp.inf, dgoal) if moving else dgoal
        status = stop_status(st.steps, reach, min_clear, trapped, finite, params, options)
        status = jnp.where(running, status, st.status)
        move = status == Status.RUNNING
        hx, hy = rules.heading(fx, fynew)
        length = jnp.minimum(params.c, dgoal) if method.goal_step else params.c
        x_new = jnp.where(move, x + length * hx, x)
        y_new = jnp.where(move, y + length * hy, y)
        rx, ry = repulsion(x_new, y_new, virt, n_virt, near, time_of(st.steps + 1))  # for the next step (State)
        steps = st.steps + move.astype(jnp.int32)
        if moving:  # the move against every disc's own move over the step, exactly (read at the next step)
            swept = pot.swept_clearance(x, y, x_new, y_new, env, t, time_of(st.steps + 1)) - env.robot_radius
            min_clear = jnp.where(move, jnp.minimum(min_clear, swept), min_clear)
        traj, force_trace = st.traj, st.forces
        if options.record:
            traj = jnp.where(move, traj.at[steps].set(jnp.stack([x_new, y_new])), traj)
            force_trace = jnp.where(move, force_trace.at[st.steps].set(jnp.stack([fx, fy, v, fynew])), force_trace)
        return State(
            x=x_new,
            y=y_new,
            rep=_pack(rx, ry),
            steps=steps,
            status=status,
            d_trav=st.d_trav + jnp.where(move, pot.norm2(x_new - x, y_new - y), 0.0),
            min_clear=min_clear,
            # the run ends at the q of the step that decides the status, so E_rg is
            # that step's dgoal: the same arithmetic in a batched and a single run
            e_rg=jnp.where(running, jnp.where(finite, dgoal, jnp.nan), st.e_rg),
            anchor_x=jnp.where(running & check_trap, x, st.anchor_x),
            anchor_y=jnp.where(running & check_trap, y, st.anchor_y),
            traj=traj,
            forces=force_trace,
            virt=virt,
            n_virt=n_virt,
            near=st.near,
            near_at=st.near_at,
        )

    def due(st: State) -> Array:
        return (st.status == Status.RUNNING) & (st.steps % options.cull_every == 0)

    def rechoose(st: State) -> State:
        near, near_at = choose(st.x, st.y, st.d_trav)
        return st._replace(near=near, near_at=near_at)

    def refresh(st: State) -> State:
        fresh, keep = rechoose(st), due(st)
        return st._replace(
            near=jnp.where(keep, fresh.near, st.near), near_at=jnp.where(keep, fresh.near_at, st.near_at)
        )

    def step(st: State) -> State:
        if cull:
            st = jax.lax.cond(due(st), rechoose, lambda s: s, st)
        return move(st)

    def finish(st: State) -> Result:
        traj = force_trace = None
        if options.record:
            idx = jnp.arange(st.traj.shape[0], dtype=jnp.int32)[:, None]
            traj = jnp.where(idx <= st.steps, st.traj, st.q)
            force_trace = st.forces
        return Result(
            status=st.status,
            steps=st.steps,
            e_rg=st.e_rg,
            d_trav=st.d_trav,
            min_clearance=st.min_clear,
            final=st.q,
            trajectory=traj,
            forces=force_trace,
        )

    def reforce(st: State) -> State:
        rx, ry = repulsion(st.x, st.y, st.virt, st.n_virt, st.near if cull else None, time_of(st.steps))
        return st._replace(rep=_pack(rx, ry))

    if not cull:
        return Stepper(init=init, step=step, finish=finish, move=move, reforce=reforce)
    return Stepper(
        init=init, step=step, finish=finish, every=options.cull_every, refresh=refresh, move=move, reforce=reforce
    )


def is_running(st: State) -> Array:
    """Whether the run of ``st`` goes on (the while loop's condition)."""
    return st.status == Status.RUNNING


def force_terms(q: Array, params: Params, env: Env, options: Options = Options(), rules: Rules = Rules()):
    """Forces at ``q`` (2,), eqs 16-19.

    Returns:
      (F_x, F_y, v, F_ynew, F_rep (2,), min surface distance). v is zero for a
      method without an auxiliary force or with ``options.aux`` off.
    """
    if env.moving:
        raise ValueError("force_terms: a static world; for moving discs pass potentials.at_time(env, t)")
    q, params, env = as_dtype(q, params, env)
    repulsion, min_surface, forces = _force_fns(params, env, options, rules)
    rx, ry = repulsion(q[0], q[1])
    fx, fy, v, fynew = forces(q[0], q[1], rx, ry)
    return fx, fy, v, fynew, jnp.stack([rx, ry]), min_surface(q[0], q[1])


def as_start(start, where: str = "start"):
    """``start`` as an array (a list or tuple of numbers becomes one; JAX and NumPy arrays pass as they are).

    Raises:
      ValueError: not numbers.

    Warns:
      PrecisionWarning: a float dtype narrower than float32 (the run computes in it).
    """
    if isinstance(start, (list, tuple)):
        if any(isinstance(v, (str, bytes)) or v is None for v in start):
            raise ValueError(f"{where} must be numbers, got {start!r}")
        try:
            start = jnp.asarray(start)
        except (TypeError, ValueError):
            raise ValueError(f"{where} must be numbers, got {start!r}") from None
    if not hasattr(start, "dtype") or not hasattr(start, "shape"):
        if isinstance(start, (int, float)) and not isinstance(start, bool):
            raise ValueError(f"{where} must have shape (2,), got a number {start!r}")
        raise ValueError(f"{where} must be an array of shape (2,), got {type(start).__name__}")
    dtype = np.dtype(start.dtype)
    if dtype.kind == "f" and dtype.itemsize < 4 or dtype.name == "bfloat16":
        warnings.warn(
            f"{where} has dtype {dtype.name}: the run computes in {dtype.name} (about 3 significant digits); "
            "cast it to float32 or float64 for the paper's precision",
            PrecisionWarning,
            stacklevel=3,
        )
    elif dtype.kind not in "fiu":
        raise ValueError(f"{where} must be real numbers, got dtype {dtype.name}")
    return start


class PrecisionWarning(UserWarning):
    """A run in a precision lower than float32 (float16, bfloat16): it runs, and says so."""


def check_settings(options, rules=None) -> None:
    """ValueError unless ``options`` is an :class:`Options` (and ``rules``, when given, a :class:`Rules`)."""
    if not isinstance(options, Options):
        raise ValueError(f"options must be an iapf_jax.Options, got {type(options).__name__}")
    if rules is not None and not isinstance(rules, Rules):
        raise ValueError(f"rules must be an iapf_jax.planner.Rules, got {type(rules).__name__}")


def check_inputs(start: Array, params: Params, env: Env) -> None:
    """ValueError unless ``start`` (2,), ``params`` and ``env`` are the inputs of one run.

    A batch belongs in ``plan_batch`` or ``jax.vmap(plan)``; the messages say so.
    """
    if jnp.shape(start) != (2,):
        raise ValueError(
            f"start must have shape (2,), got {jnp.shape(start)}; for many starts use plan_batch or jax.vmap(plan)"
        )
    if jnp.iscomplexobj(start):
        raise ValueError(f"start must be real, got dtype {jnp.asarray(start).dtype}")
    check_params(params)
    check_env(env)


def plan(start: Array, params: Params, env: Env, options: Options = Options(), rules: Rules = Rules()) -> Result:
    """Plans one path with the method of ``options`` (I-APF by default) from ``start`` (2,).

    At each visited point q the stop rules (:func:`stop_status`) decide whether
    the run has REACHED the goal, COLLIDED, is TRAPPED or hit MAX_STEPS;
    otherwise it moves c along the heading of (F_x, F_ynew).

    The float dtype of ``start`` sets the dtype of the whole run (a list is an
    array of JAX's default float). ``plan`` checks its inputs (a one-line
    ValueError naming the argument), then runs a jitted program (``options`` and
    ``rules`` static); call it as it is, ``vmap`` it, or
    nest it in your own ``jit``. ``options.loop`` picks the loop kind
    (:mod:`iapf_jax.loops`): the default ``"while"`` is forward-mode
    differentiable only (``jax.jvp``/``jacfwd``); ``"scan"`` and
    ``"checkpointed"`` give the same outcome and also support reverse mode.

    Args:
      start: (2,) start position.
      params: :class:`Params` of scalars.
      env: :class:`Env`.
      options: static :class:`Options`.
      rules: static :class:`Rules` (the aux force and the heading).

    Returns:
      a :class:`Result` of scalars (and (max_steps + 1, 2) / (max_steps, 4)
      buffers with ``options.record``).
    """
    start = as_start(start)
    check_settings(options, rules)
    check_inputs(start, params, env)
    return _plan(start, params, env, options, rules)


@stored_jit(static_argnames=("options", "rules"))
def _plan(start: Array, params: Params, env: Env, options: Options, rules: Rules) -> Result:
    start, params, env = as_dtype(start, params, env)
    stepper = make_stepper(params, env, options, rules)
    return stepper.finish(run_loop(stepper.step, stepper.init(start), is_running, options))


# Most points plan_path records by default: (points, 2) + (points, 4) floats.
MAX_PATH_POINTS = 10**7


def plan_path(
    start: Array,
    params: Params,
    env: Env,
    options: Options = Options(),
    rules: Rules = Rules(),
    max_points: int = MAX_PATH_POINTS,
) -> Result:
    """:func:`plan` with the trajectory and force trace, their buffers sized to the run, not to ``max_steps``.

    Two runs: one without buffers counts the moves K, one with ``max_steps = K``
    records them; the second is the same run (a status other than MAX_STEPS
    takes precedence over the step limit at step K), so a ``max_steps`` of 10^9
    costs no memory unless the run is that long.

    Returns:
      a :class:`Result` with ``trajectory`` (K + 1, 2) and ``forces`` (K, 4).

    Raises:
      ValueError: the run has more than ``max_points`` points.
    """
    check_settings(options, rules)
    first = plan(start, params, env, dataclasses.replace(options, record=False), rules)
    k = int(first.steps)
    if k + 1 > max_points:
        raise ValueError(f"the path has {k + 1:,} points, more than max_points={max_points:,}")
    return plan(start, params, env, dataclasses.replace(options, record=True, max_steps=max(k, 1)), rules)
