"""Potentials of one position; forces are ``-jax.grad`` of them.

Every function here is pure and scalar-valued, so ``jax.grad`` gives the force,
``jax.vmap`` maps it over positions and ``jax.hessian`` works too. Distances that
can reach zero are guarded by masking the *input* (the jax-md ``safe_mask``
habit), so neither values nor gradients become NaN on an obstacle, at the goal
or for huge sigmoid exponents.

A method (``"iapf"``, ``"tapf"``, or one added with :func:`register_method`)
is a per-obstacle repulsive term; :func:`obstacle_sum` is the one sum over
obstacles, used both by the public potentials below and by the planner
(through :func:`repulsive_fn`), so editing a term changes what the planner runs.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp

from .types import Array, Env, Params

__all__ = [
    "APPROACH",
    "ESCAPES",
    "GOAL_FADE",
    "METHODS",
    "Method",
    "TermFn",
    "UNROLL_MAX",
    "VIRTUAL_RADIUS",
    "adaptive_gains",
    "at_time",
    "attractive_potential",
    "culls",
    "get_method",
    "goal_fade",
    "iapf_potential",
    "iapf_repulsive_force_eq22",
    "iapf_repulsive_potential",
    "iapf_repulsive_terms",
    "least_norm",
    "listed",
    "moving_repulsive_fn",
    "listed_sum",
    "nearest",
    "norm2",
    "obstacle_sum",
    "positions_at",
    "potential",
    "reciprocal",
    "register_method",
    "repulsive_fn",
    "repulsive_potential",
    "safe_mask",
    "safe_norm",
    "safe_sqrt",
    "surface_distances",
    "swept_clearance",
    "tapf_potential",
    "tapf_repulsive_potential",
    "tapf_repulsive_terms",
    "unrolls",
    "velocities_at",
    "virtual_fn",
]

# Smallest surface distance used in 1/S terms: a robot closer than this is on the
# obstacle (and the planner reports a collision), so the clamp never changes a
# collision-free path.
_MIN_DIST = 1e-6
# Most obstacles the "auto" obstacle loop unrolls (see Options.obstacle_loop): the
# unrolled loop's compile time grows with the count while its speed-up fades
# (measured: docs/performance.md, "What made the step fast").
UNROLL_MAX = 32


def safe_mask(mask: Array, fn: Callable[[Array], Array], x: Array, placeholder=1.0, fill=0.0) -> Array:
    """``fn(x)`` where ``mask``, else ``fill``; ``fn`` only ever sees ``placeholder`` outside the mask.

    jax-md's safe_mask: masking the *input*, not only the output, keeps a
    discarded branch from putting NaN or inf into the gradient (``where`` would
    multiply it by 0, and 0 * inf is NaN).
    """
    return jnp.where(mask, fn(jnp.where(mask, x, placeholder)), fill)


def safe_sqrt(sq: Array) -> Array:
    """sqrt of a squared norm ``sq`` >= 0, with a gradient of 0 (not NaN) at 0."""
    return safe_mask(sq > 0, jnp.sqrt, sq)


def safe_norm(x: Array, axis: int = -1) -> Array:
    """Euclidean norm whose gradient is 0 (not NaN) at x == 0."""
    return safe_sqrt(jnp.sum(x * x, axis=axis))


@jax.custom_jvp
def reciprocal(x: Array) -> Array:
    """1 / x, whose derivative -1/x^2 is formed from the quotient (one division for value and gradient)."""
    return 1.0 / x


@reciprocal.defjvp
def _reciprocal_jvp(primals, tangents):
    (x,), (t,) = primals, tangents
    inv = 1.0 / x
    return inv, -t * inv * inv


def norm2(dx: Array, dy: Array) -> Array:
    """|(dx, dy)|, elementwise (no reduce op); 0 with a zero gradient at the origin.

    The planner works on the two coordinates as separate scalars: a sum over a
    size-2 axis is a reduce op that splits XLA:CPU's fusions under a wide vmap.
    """
    return safe_sqrt(dx * dx + dy * dy)


def _ramps(env: Env, t: Array) -> tuple[Array, Array]:
    """(ramps (N, P-1) in [0, 1]: how far t is along each waypoint segment, slopes (N, P-1): d ramp / dt);
    ``t`` one time () or one per disc (N,)."""
    times = jnp.asarray(env.times)
    t = jnp.asarray(t)
    if t.ndim == 1:
        t = t[:, None]
    t0, t1 = times[:, :-1], times[:, 1:]
    span = t1 - t0
    ok = span > 0
    inv = jnp.where(ok, 1.0 / jnp.where(ok, span, 1.0), 0.0)
    ramp = jnp.clip((t - t0) * inv, 0.0, 1.0)
    inside = ok & (t >= t0) & (t < t1)
    return jnp.where(ok, ramp, (t >= t0).astype(times.dtype)), jnp.where(inside, inv, 0.0)


def positions_at(env: Env, t: Array) -> Array:
    """(N, 2) disc centres at time ``t`` (() or one per disc, (N,)): the waypoints' piecewise-linear path (a
    sum of ramps, held before the first time and after the last) plus ``velocity * t``; ``env.obstacles``
    in a static world."""
    if env.waypoints is not None:
        w = jnp.asarray(env.waypoints)
        ramp, _ = _ramps(env, t)
        p = w[:, 0] + jnp.sum(ramp[..., None] * (w[:, 1:] - w[:, :-1]), axis=1)
    else:
        p = jnp.asarray(env.obstacles)
    if env.velocity is not None:
        t = jnp.asarray(t)
        p = p + jnp.asarray(env.velocity) * (t[:, None] if t.ndim == 1 else t)
    return p


def velocities_at(env: Env, t: Array) -> Array:
    """(N, 2) disc velocities at time ``t`` (the slope of the waypoint segment ``t`` is in, plus
    ``velocity``); zeros in a static world."""
    v = jnp.zeros_like(jnp.asarray(env.obstacles))
    if env.waypoints is not None:
        w = jnp.asarray(env.waypoints)
        _, slope = _ramps(env, t)
        v = v + jnp.sum(slope[..., None] * (w[:, 1:] - w[:, :-1]), axis=1)
    if env.velocity is not None:
        v = v + jnp.asarray(env.velocity)
    return v


def at_time(env: Env, t: Array) -> Env:
    """``env`` as a static world of its discs at time ``t`` (the motion fields dropped)."""
    if not env.moving:
        return env
    return env._replace(obstacles=positions_at(env, t), velocity=None, times=None, waypoints=None, dt=None)


def least_norm(ax: Array, ay: Array, dx: Array, dy: Array) -> Array:
    """The least norm of (ax, ay) + k (dx, dy) over k in [0, 1] (elementwise): the closest two points moving
    linearly come over a step, their relative position going from a to a + d. The one helper of the swept
    checks (:func:`swept_clearance`, a team's robot pairs)."""
    dd = dx * dx + dy * dy
    ok = dd > 0
    k = jnp.where(ok, jnp.clip(-(ax * dx + ay * dy) / jnp.where(ok, dd, 1.0), 0.0, 1.0), 0.0)
    return norm2(ax + k * dx, ay + k * dy)


def swept_clearance(x0: Array, y0: Array, x1: Array, y1: Array, env: Env, t0: Array, t1: Array) -> Array:
    """The least surface distance between a robot moving from (x0, y0) at ``t0`` to (x1, y1) at ``t1`` and
    the discs moving as they do, exactly: per disc, the step is cut at its waypoint times inside it (the
    robot and the disc each move linearly between two cuts), and each piece's least distance is the
    distance from the origin to the segment of their relative positions, less the radius; inf without real
    discs."""
    if env.times is None:  # constant velocities (or static discs): one piece
        cuts = jnp.stack(
            [jnp.broadcast_to(t0, env.obstacles.shape[:1]), jnp.broadcast_to(t1, env.obstacles.shape[:1])], 1
        )
    else:  # (N, P + 2): t0, the disc's waypoint times clipped into [t0, t1] (in order), t1
        inner = jnp.clip(jnp.asarray(env.times), t0, t1)
        n = inner.shape[0]
        cuts = jnp.concatenate([jnp.full((n, 1), t0, inner.dtype), inner, jnp.full((n, 1), t1, inner.dtype)], 1)
    span = t1 - t0
    inv = jnp.where(span > 0, 1.0 / jnp.where(span > 0, span, 1.0), 0.0)
    m = cuts.shape[1]

    def way(j):  # the robot's way along its move at cut j (t1 == t0: the discs stand, the pieces split it)
        return jnp.where(span > 0, (cuts[:, j] - t0) * inv, j / (m - 1))

    best = None
    for j in range(m - 1):
        ta, tb = cuts[:, j], cuts[:, j + 1]
        fa, fb = way(j), way(j + 1)
        oa, ob = positions_at(env, ta), positions_at(env, tb)
        ax, ay = x0 + fa * (x1 - x0) - oa[:, 0], y0 + fa * (y1 - y0) - oa[:, 1]
        dx = (fb - fa) * (x1 - x0) - (ob[:, 0] - oa[:, 0])
        dy = (fb - fa) * (y1 - y0) - (ob[:, 1] - oa[:, 1])
        d = least_norm(ax, ay, dx, dy)
        best = d if best is None else jnp.minimum(best, d)
    assert best is not None
    s = best - jnp.asarray(env.obstacle_radius)
    if env.obstacle_mask is not None:
        s = jnp.where(env.obstacle_mask, s, jnp.inf)
    return jnp.min(s, initial=jnp.inf)


def surface_distances(q: Array, env: Env) -> Array:
    """(N,) distances from ``q`` (2,) to each obstacle surface (may be < 0 inside); inf for a masked one."""
    s = norm2(q[0] - env.obstacles[:, 0], q[1] - env.obstacles[:, 1]) - env.obstacle_radius
    if env.obstacle_mask is None:
        return s
    return jnp.where(env.obstacle_mask, s, jnp.inf)


def attractive_potential(q: Array, params: Params, env: Env) -> Array:
    """Quadratic attraction, eq 1 (its force is eq 16's -xi (q - q_g))."""
    d = q - env.goal
    return 0.5 * params.xi * jnp.sum(d * d)


def adaptive_gains(params: Params, env: Env) -> tuple[Array, Array]:
    """Per-obstacle radius r_i and gain eta_i, eqs 20-21, fixed for a run.

    Eq 20 applies to every obstacle (docs/reading.md, R6) with its own
    ``n_adapt`` (R5); S_og is measured from the goal to the obstacle surface.

    Returns:
      r_i: (N,) adaptive radii; eta_i: (N,) adaptive gains.
    """
    s_og = safe_norm(env.obstacles - env.goal) - env.obstacle_radius
    r_i = params.r * jax.nn.sigmoid(-params.n_adapt * (params.r - s_og))
    eta_i = jnp.where(params.r <= s_og, params.eta, params.eta * r_i / params.r)
    return r_i, eta_i


def iapf_repulsive_terms(s: Array, r_i: Array, eta_i: Array, m: Array | float) -> Array:
    """Per-obstacle I-APF repulsion, eqs 13-14 with r_i, eta_i (eqs 20-21).

    U_i = 0.5 eta_i / (S_i (1 + exp(m (S_i - r_i)))), for surface distances ``s``.
    """
    # a where, not jnp.maximum: max's derivative splits ties (a division and two selects more per obstacle);
    # written so that a NaN distance stays NaN (and the run ends INVALID)
    s_safe = jnp.where(s <= _MIN_DIST, _MIN_DIST, s)
    return 0.5 * eta_i * jax.nn.sigmoid(-m * (s_safe - r_i)) * reciprocal(s_safe)


def tapf_repulsive_terms(s: Array, r: Array | float, eta: Array | float) -> Array:
    """Per-obstacle T-APF repulsion, eq 3: 0.5 eta (1/S - 1/r)^2 inside r, else 0."""
    inside = s <= r
    s_safe = jnp.where(inside, jnp.maximum(s, _MIN_DIST), r)
    return 0.5 * eta * (1.0 / s_safe - 1.0 / r) ** 2


# ---------------------------------------------------------------- methods

# A per-obstacle term, prepared for one run: (surface distance s, obstacle index
# i: an int, or slice(None) for all at once with s (N,)) -> U_i.
TermFn = Callable[[Array, "int | slice"], Array]


@dataclasses.dataclass(frozen=True)
class Method:
    """A repulsive potential, written as one term per obstacle.

    Attributes:
      name: the ``Options.method`` that selects it.
      terms: ``terms(params, env) -> term(s, i)``; called once per run, so run
        constants (e.g. eqs 20-21) are computed there, outside the step loop.
      aux: whether the auxiliary force v (eq 18) applies (``Options.aux``).
      closed_form: ``force(q (2,), params, env) -> (2,)``, the force of
        ``Options(force="eq22")``; None if the method has none.
      goal_fade: kappa > 0 multiplies the repulsion by d^2 / (d^2 + kappa^2),
        d the goal distance, so the goal is an equilibrium of the field (its
        force vanishes there and the attraction dominates near it); 0: off.
      goal_step: a move is min(c, goal distance) long, not c, so a run with
        the tolerance stop off converges to the goal instead of circling it.
      escape: virtual obstacles a run may place: when the trapped test fires,
        a point obstacle is put where the robot is (its repulsion pushes the
        robot out of the local minimum; it is not an obstacle for collisions)
        and the run goes on; TRAPPED only once all are placed. 0: off.
      constants, term: the same terms split in two, for a culled run
        (``Options.obstacle_loop="culled"``) to keep its listed obstacles'
        run constants beside their positions: ``constants(params, env) -> C
        (N,) arrays`` and ``term(s, c, params) -> U`` for one obstacle's
        distance ``s`` and its C constants ``c``; ``terms`` must equal
        ``term(s, [x[i] for x in constants(params, env)], params)``. None: a
        culled run gathers through ``terms`` at every step (slower).
      approach: > 0: velocity-aware among moving discs (:func:`moving_repulsive_fn`): a disc counts
        nearer by its braking distance v_r^2 / (2 approach), v_r its speed towards the robot; 0: off.
    """

    name: str
    terms: Callable[[Params, Env], TermFn]
    aux: bool = False
    closed_form: Callable[[Array, Params, Env], Array] | None = None
    goal_fade: float = 0.0
    goal_step: bool = False
    escape: int = 0
    constants: Callable[[Params, Env], tuple[Array, ...]] | None = None
    term: Callable[[Array, tuple, Params], Array] | None = None
    approach: float = 0.0


METHODS: dict[str, Method] = {}


def register_method(method: Method) -> Method:
    """Adds ``method`` to :data:`METHODS` (``Options(method=method.name)`` then selects it)."""
    METHODS[method.name] = method
    return method


def get_method(name: str) -> Method:
    """The registered :class:`Method` called ``name``; ValueError naming the registered ones."""
    try:
        return METHODS[name]
    except KeyError:
        raise ValueError(f"method must be one of {'|'.join(METHODS)}, got {name!r}") from None


def _iapf_terms(params: Params, env: Env) -> TermFn:
    r_i, eta_i = adaptive_gains(params, env)
    return lambda s, i: iapf_repulsive_terms(s, r_i[i], eta_i[i], params.m)


def _tapf_terms(params: Params, env: Env) -> TermFn:
    return lambda s, i: tapf_repulsive_terms(s, params.r, params.eta)


def _iapf_term(s: Array, c: tuple, params: Params) -> Array:
    return iapf_repulsive_terms(s, c[0], c[1], params.m)


def _tapf_term(s: Array, c: tuple, params: Params) -> Array:
    return tapf_repulsive_terms(s, params.r, params.eta)


def culls(n_obstacles: int, obstacle_loop: str, cull_k: int) -> bool:
    """Whether ``obstacle_loop`` sums over a neighbour list of ``cull_k`` of the ``n_obstacles``."""
    return obstacle_loop == "culled" and n_obstacles > cull_k


def unrolls(n_obstacles: int, obstacle_loop: str, cull_k: int | None = None) -> bool:
    """Whether ``obstacle_loop`` writes the sum over ``n_obstacles`` as an unrolled loop.

    A culled sum (``cull_k`` given, :func:`culls`) is over its ``cull_k`` listed obstacles; a ``"culled"``
    loop that does not cull is ``"auto"``.
    """
    if obstacle_loop == "culled":
        n_obstacles = min(n_obstacles, cull_k or n_obstacles)
        obstacle_loop = "auto"
    return obstacle_loop == "unrolled" or (obstacle_loop == "auto" and n_obstacles <= UNROLL_MAX)


def nearest(x: Array, y: Array, env: Env, k: int) -> tuple[Array, Array]:
    """The neighbour list of ``obstacle_loop="culled"`` at (x, y): the ``k`` obstacles of least surface
    distance (ties: the first slot) and the (k+1)-th least distance (inf past the real ones; NaN if any
    distance is NaN).

    Returns:
      (idx (k,) int32, s_next ()); needs more than ``k`` obstacle slots.
    """
    obstacles = jnp.asarray(env.obstacles)
    s = norm2(x - obstacles[:, 0], y - obstacles[:, 1]) - jnp.asarray(env.obstacle_radius)
    if env.obstacle_mask is not None:
        s = jnp.where(env.obstacle_mask, s, jnp.inf)
    # k passes of argmin, not lax.top_k (XLA:CPU sorts for it: about 10x the time here) nor ranks by
    # counting (N^2 compares: as dear as the moves between two lists); docs/any-map.md, "The obstacle cull"
    slots = jnp.arange(s.shape[0], dtype=jnp.int32)
    left, idx = s, []
    for _ in range(k):
        i = jnp.argmin(left).astype(jnp.int32)
        idx.append(i)
        left = jnp.where(slots == i, jnp.inf, left)
    s_next = jnp.where(jnp.any(jnp.isnan(s)), jnp.nan, jnp.min(left))
    return jax.lax.stop_gradient(jnp.stack(idx)), jax.lax.stop_gradient(s_next)


def listed(params: Params, env: Env, method: str, x: Array, y: Array, k: int) -> tuple[Array, Array]:
    """The neighbour list at (x, y) as a table, for a method with ``constants`` (:class:`Method`):
    (table (4 + C, k), s_next ()), rows x, y, radius, real (1/0) and the C run constants of the ``k``
    nearest obstacles (:func:`nearest`), so a culled step reads them without a gather."""
    m = get_method(method)
    assert m.constants is not None
    near, s_next = nearest(x, y, env, k)
    n = jnp.shape(env.obstacles)[0]
    obstacles = jnp.asarray(env.obstacles)
    radius = jnp.broadcast_to(jnp.asarray(env.obstacle_radius, obstacles.dtype), (n,))
    real = jnp.ones((n,), obstacles.dtype) if env.obstacle_mask is None else env.obstacle_mask.astype(obstacles.dtype)
    cols = [obstacles[:, 0], obstacles[:, 1], radius, real]
    cols += [jnp.broadcast_to(jnp.asarray(c, obstacles.dtype), (n,)) for c in m.constants(params, env)]
    table = jnp.stack(cols)[:, near]  # one gather per list, none per step
    return jax.lax.stop_gradient(table), jax.lax.stop_gradient(s_next)


def listed_sum(x: Array, y: Array, table: Array, method: Method, params: Params, unroll: bool):
    """(sum of the listed obstacles' terms, their least surface distance) at (x, y), from a :func:`listed`
    table (4 + C, k); padding columns (real 0) add 0 and distance inf."""
    assert method.term is not None

    def one(row):
        s = norm2(x - row[0], y - row[1]) - row[2]
        real = row[3] > 0
        u = safe_mask(real, lambda d: method.term(d, tuple(row[4:]), params), s)
        return u, jnp.where(real, s, jnp.inf)

    if not unroll:
        u, s = one(table)
        return jnp.sum(u), jnp.min(s)
    total: Array | float = 0.0
    min_s: Array | float = jnp.inf
    for j in range(table.shape[1]):
        u, s = one(table[:, j])
        total = total + u
        min_s = jnp.minimum(min_s, s)
    return jnp.asarray(total), jnp.asarray(min_s)


def obstacle_sum(
    x: Array, y: Array, env: Env, term: TermFn, unroll: bool = False, near: Array | None = None
) -> tuple[Array, Array]:
    """(sum_i term(S_i, i), min_i S_i) at the point (x, y): the one sum over obstacles.

    ``unroll`` writes it as a Python loop over the static obstacle count (under
    ``vmap`` each obstacle's term is elementwise work on contiguous (B,) arrays,
    which XLA:CPU fuses well); otherwise it is one op on the (N,) distances.
    Both are the same function (tests check they agree). Without obstacles: (0, inf).
    ``near`` (k,) int32 (:func:`nearest`): the sum and the minimum over those obstacles only.
    """
    n_obs = jnp.shape(env.obstacles)[0]
    if n_obs == 0:
        return jnp.zeros((), x.dtype), jnp.asarray(jnp.inf, x.dtype)
    obstacles, radius = jnp.asarray(env.obstacles), jnp.asarray(env.obstacle_radius)
    ox, oy = obstacles[:, 0], obstacles[:, 1]
    mask = env.obstacle_mask
    index: Array | slice = slice(None)
    if near is not None:  # the listed obstacles, gathered; term(s, i) reads their run constants at i = near
        ox, oy, radius, index = ox[near], oy[near], jnp.broadcast_to(radius, (n_obs,))[near], near
        n_obs = near.shape[0]

    def masked(s, i):
        # a padding entry: its term is exactly 0 and its distance inf (input masked: no NaN in a gradient)
        if mask is None:
            return term(s, i), s
        real = mask[i]
        return safe_mask(real, lambda d: term(d, i), s), jnp.where(real, s, jnp.inf)

    if not unroll:
        u, s = masked(norm2(x - ox, y - oy) - radius, index)
        return jnp.sum(u), jnp.min(s)
    total: Array | float = 0.0
    min_s: Array | float = jnp.inf
    for i in range(n_obs):
        u, s = masked(norm2(x - ox[i], y - oy[i]) - radius[i], i if near is None else near[i])
        total = total + u
        min_s = jnp.minimum(min_s, s)
    return jnp.asarray(total), jnp.asarray(min_s)


def goal_fade(x: Array, y: Array, env: Env, kappa: float) -> Array:
    """d^2 / (d^2 + kappa^2) for the goal distance d of (x, y): 0 at the goal, -> 1 far from it."""
    d2 = (x - env.goal[0]) ** 2 + (y - env.goal[1]) ** 2
    return d2 / (d2 + kappa * kappa)


def repulsive_fn(
    params: Params, env: Env, method: str = "iapf", obstacle_loop: str = "vectorized", cull_k: int | None = None
):
    """Returns ``u(x, y, near=None) -> (U_rep, min surface distance)`` for one run, run constants hoisted.

    ``u`` takes the two coordinates as separate scalars (see :func:`norm2`);
    ``near``, a neighbour list (:func:`nearest`) of ``cull_k`` obstacles, sums
    over those only. A method's ``goal_fade`` multiplies U_rep by :func:`goal_fade`.
    """
    m = get_method(method)
    term = m.terms(params, env)
    unroll = unrolls(env.obstacles.shape[0], obstacle_loop, cull_k)

    def total(x, y, near=None):
        if near is not None and jnp.issubdtype(near.dtype, jnp.floating):  # a listed table
            return listed_sum(x, y, near, m, params, unroll)
        return obstacle_sum(x, y, env, term, unroll, near)

    if not m.goal_fade:
        return total

    def faded(x, y, near=None):
        u, min_s = total(x, y, near)
        return goal_fade(x, y, env, m.goal_fade) * u, min_s

    return faded


def moving_repulsive_fn(params: Params, env: Env, t: Array, method: str = "iapf"):
    """:func:`repulsive_fn` of the world at time ``t`` (the discs where they are then, eqs 20-21 there).

    A method with ``approach`` > 0 (:class:`Method`) is velocity-aware: a disc moving towards the point
    counts as nearer by its braking distance v_r^2 / (2 approach), v_r its speed towards the point (Ge
    and Cui 2002's rho_m(v_ro) with the robot's own velocity left out: the potential stays a function of
    position and time); the least distance it returns is the true one.
    """
    m = get_method(method)
    env_t = at_time(env, t)
    if not m.approach:
        return repulsive_fn(params, env_t, method, "vectorized")
    term = m.terms(params, env_t)
    vel = velocities_at(env, t)

    def u(x, y, near=None):
        obstacles = jnp.asarray(env_t.obstacles)
        if obstacles.shape[0] == 0:
            return jnp.zeros((), x.dtype), jnp.asarray(jnp.inf, x.dtype)
        dx, dy = x - obstacles[:, 0], y - obstacles[:, 1]
        d = norm2(dx, dy)
        s = d - jnp.asarray(env_t.obstacle_radius)
        inv_d = jnp.where(d > 0, 1.0 / jnp.where(d > 0, d, 1.0), 0.0)
        v_r = jnp.maximum((vel[:, 0] * dx + vel[:, 1] * dy) * inv_d, 0.0)  # towards the point
        s_eff = s - v_r * v_r / (2.0 * m.approach)
        terms = term(s_eff, slice(None))
        if env_t.obstacle_mask is not None:  # padding: no term, no distance
            terms = safe_mask(env_t.obstacle_mask, lambda z: term(z, slice(None)), s_eff)
            s = jnp.where(env_t.obstacle_mask, s, jnp.inf)
        total = jnp.sum(terms)
        if m.goal_fade:
            total = goal_fade(x, y, env_t, m.goal_fade) * total
        return total, jnp.min(s)

    return u


# I-APF+'s virtual obstacles: point obstacles with the I-APF term of this radius
# of influence (the run's eta and m), small beside the paper's r = 4 so that
# they fill the local minimum they are put in without reshaping the whole field.
VIRTUAL_RADIUS = 0.5


def virtual_fn(params: Params, env: Env, kappa: float):
    """``u(x, y, points (K, 2), count) -> U`` of the first ``count`` virtual point obstacles (faded by ``kappa``)."""

    def u(x, y, points, count):
        # a Python loop (elementwise work in a fixed order, as the unrolled obstacle_sum): the same
        # rounding in a batched and a single run, so the pool equals plan bit for bit
        total = jnp.zeros((), x.dtype)
        for k in range(points.shape[0]):
            s = norm2(x - points[k, 0], y - points[k, 1])
            term = safe_mask(k < count, lambda d: iapf_repulsive_terms(d, VIRTUAL_RADIUS, params.eta, params.m), s)
            total = total + term
        return goal_fade(x, y, env, kappa) * total if kappa else total

    return u


def repulsive_potential(q: Array, params: Params, env: Env, method: str = "iapf") -> Array:
    """Sum of the repulsive potentials of ``method`` at ``q`` (2,); a scalar."""
    return repulsive_fn(params, env, method)(q[0], q[1])[0]


def potential(q: Array, params: Params, env: Env, method: str = "iapf") -> Array:
    """Total potential of ``method`` at ``q`` (2,): eq 1 plus the method's repulsion."""
    return attractive_potential(q, params, env) + repulsive_potential(q, params, env, method)


def iapf_repulsive_potential(q: Array, params: Params, env: Env) -> Array:
    """Sum of the I-APF repulsive potentials at ``q`` (2,), eqs 13-14 with eqs 20-21; a scalar."""
    return repulsive_potential(q, params, env, "iapf")


def iapf_potential(q: Array, params: Params, env: Env) -> Array:
    """Total I-APF potential: eq 1 plus eqs 13-14 (with eqs 20-21)."""
    return potential(q, params, env, "iapf")


def tapf_repulsive_potential(q: Array, params: Params, env: Env) -> Array:
    """Sum of the T-APF repulsive potentials at ``q`` (2,), eq 3; a scalar."""
    return repulsive_potential(q, params, env, "tapf")


def tapf_potential(q: Array, params: Params, env: Env) -> Array:
    """Total T-APF potential, eq 5."""
    return potential(q, params, env, "tapf")


def iapf_repulsive_force_eq22(q: Array, params: Params, env: Env) -> Array:
    """The paper's *printed* closed form of the I-APF repulsive force, eq 22.

    It is not the gradient of eqs 13-14 (it drops a factor exp(m (S - r_i)) in its
    second term; docs/reading.md, R2) and does not reproduce Table III. Kept only
    to compare with the exact ``-jax.grad`` force.

    Returns:
      (2,) force.
    """
    r_i, eta_i = adaptive_gains(params, env)
    s = jnp.maximum(surface_distances(q, env), _MIN_DIST)
    e1 = 1.0 + jnp.exp(jnp.minimum(params.m * (s - r_i), 80.0))
    coef = -0.5 * eta_i / (s**3 * e1) - 0.5 * params.m * eta_i / (s**2 * e1**2)
    if env.obstacle_mask is not None:
        coef = jnp.where(env.obstacle_mask, coef, 0.0)
    return jnp.sum(coef[:, None] * (env.obstacles - q), axis=0)


register_method(
    Method(
        "iapf", _iapf_terms, aux=True, closed_form=iapf_repulsive_force_eq22, constants=adaptive_gains, term=_iapf_term
    )
)
register_method(Method("tapf", _tapf_terms, constants=lambda params, env: (), term=_tapf_term))
# Our variant for arbitrary maps (docs/any-map.md): I-APF whose goal is an
# equilibrium, whose steps shorten at the goal, and which escapes traps.
GOAL_FADE = 0.5
ESCAPES = 8
register_method(
    Method(
        "iapf_plus",
        _iapf_terms,
        aux=True,
        goal_fade=GOAL_FADE,
        goal_step=True,
        escape=ESCAPES,
        constants=adaptive_gains,
        term=_iapf_term,
    )
)
# Velocity-aware I-APF+ among moving discs (docs/dynamic.md): a disc coming at the robot repels from
# farther, by its braking distance at this deceleration (distance per time^2, in the unit of the velocities):
# a disc coming at 0.05 counts 0.625 nearer. Chosen on training worlds (motion_worlds' crossing, oncoming
# and gate, seed 2026, 40 each, robot speed 0.1): 0.0005-0.008 tried, 0.002 reached 114 of 120 (the
# earlier 0.5, a braking distance of at most 0.01 there, 99 of 120, as I-APF+ without the term).
APPROACH = 0.002
register_method(dataclasses.replace(METHODS["iapf_plus"], name="iapf_dynamic", approach=APPROACH))
