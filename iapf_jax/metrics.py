"""Differentiable path metrics of one planner run.

The planner's own metrics are piecewise constant in the gains: with a fixed step
length c, ``D_trav = steps * c`` changes only when the step count does, so its
gradient is 0 almost everywhere, and ``status`` is discrete. :func:`path_metrics`
runs the same step rule (:func:`iapf_jax.planner.make_stepper`) and accumulates, along
the way, metrics that are continuous in the gains and the start point:

``arrival_length``
  the path length up to the point where the path first enters the tolerance
  circle |q - q_g| = tol: every move before the last, plus the fraction s of the
  last move that lies outside the circle (s solves |q_{K-1} + s (q_K - q_{K-1}) -
  q_g| = tol, the smaller root). It is continuous where the step count changes
  (s runs from 1 to 0 as one more step is needed) and differentiable between
  such points. Without arrival it is ``d_trav + (e_rg - tol)``: the length
  walked plus the straight way left to the circle.
``arrival_time``
  the time at that crossing, ``(K - 1 + s) dt`` for a run that reached in K
  moves (``dt`` the world's time step, 1 in a static world), else ``(K +
  (e_rg - tol) / c) dt``: the time to goal, continuous in the same way.
``final_distance``
  |q_K - q_g| (eq 24's E_rg), differentiable while the step count is fixed.
``soft_clearance``
  a soft minimum, ``-tau log sum exp(-d / tau)``, of the surface distances d
  (less the robot radius) over every visited point and every obstacle (among
  moving discs: where they are at the point's time). It is
  never above the hard ``min_clearance`` and at most ``tau log(#terms)`` below.
``reach_margin`` and ``reached_soft``
  ``tol - d_miss`` and its smooth indicator ``sigmoid(reach_margin /
  tau_reach)``: a smooth surrogate of "reached". For a run that reached,
  ``d_miss`` is the distance from the goal to the line of the last move (how
  far off centre the path crosses the tolerance circle); otherwise it is the
  soft minimum of |q_k - q_g| over the visited points. The depth of the first
  point inside the circle is a sawtooth in the gains (it depends on where the
  steps fall); the line's distance is not, and a path whose line passes within
  ``sqrt(tol^2 - c^2 / 4)`` of the goal always puts a point inside.

Which transforms work depends on ``options.loop`` (see :class:`Options`):
``"while"`` supports ``jax.jvp``/``jax.jacfwd``; ``"scan"`` and
``"checkpointed"`` also support ``jax.grad``/``jax.vjp``/``jax.jacrev``. All
discrete decisions (status, step count) are constant under differentiation,
so the gradients are those of the metric with the step count held fixed; every
masked branch is masked at its input, so the gradients stay finite.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp

from . import potentials as pot
from .loops import run_loop
from .planner import check_inputs, is_running, make_stepper
from .programs import stored_jit
from .team import Team, plan_team
from .types import Array, Env, Options, Params, Status, as_dtype, literal_values

__all__ = [
    "Metrics",
    "SmoothMetric",
    "Smoothing",
    "TeamMetric",
    "TeamMetrics",
    "metric_grad",
    "path_metrics",
    "team_metric_grad",
    "team_metrics",
]

# The fields of Metrics that have a useful derivative.
SmoothMetric = Literal[
    "arrival_length", "arrival_time", "final_distance", "soft_clearance", "reach_margin", "reached_soft"
]
# The differentiable fields of TeamMetrics (team_metric_grad).
TeamMetric = Literal["time_to_goal", "mean_arrival_time", "soft_separation"]


class Smoothing(NamedTuple):
    """Temperatures (lengths, in the units of the positions) of the smooth metrics.

    Attributes:
      clearance: tau of ``soft_clearance``.
      goal: tau of the soft minimum of the goal distance in ``reach_margin``.
      reach: tau of ``reached_soft = sigmoid(reach_margin / reach)``.
    """

    clearance: float = 0.005
    goal: float = 0.001
    reach: float = 0.002


class Metrics(NamedTuple):
    """Smooth and exact metrics of one run; every field is a () array.

    Attributes:
      arrival_length: path length to the tolerance circle (smooth; see module).
      arrival_time: the time at that point (smooth; see module).
      final_distance: |q_end - q_g| (E_rg).
      soft_clearance: soft minimum clearance along the path (<= min_clearance).
      reach_margin: tol - d_miss (see the module docstring; > 0: got inside).
      reached_soft: sigmoid(reach_margin / tau_reach), in (0, 1).
      status: int32 :class:`Status` of the exact run (not differentiable).
      steps: int32 number of moves (not differentiable).
      d_trav: steps * c, the exact D_trav (piecewise constant).
      min_clearance: the exact (hard) minimum clearance.
    """

    arrival_length: Array
    arrival_time: Array
    final_distance: Array
    soft_clearance: Array
    reach_margin: Array
    reached_soft: Array
    status: Array
    steps: Array
    d_trav: Array
    min_clearance: Array


def _soft_add(a: Array, b: Array, tau) -> Array:
    """Soft minimum of two finite values: -tau log(exp(-a/tau) + exp(-b/tau))."""
    return -tau * jnp.logaddexp(-a / tau, -b / tau)


def _point_soft_clearance(q: Array, env: Env, tau) -> Array:
    d = pot.surface_distances(q, env) - env.robot_radius
    if env.obstacle_mask is not None:  # padding: no term
        d = jnp.where(env.obstacle_mask, d, jnp.inf)
    return -tau * jax.nn.logsumexp(-d / tau)


class _Acc(NamedTuple):
    prev: Array  # (2,) the visited point before the current one
    soft_clear: Array  # () soft min clearance over the visited points so far
    soft_goal: Array  # () soft min goal distance over the visited points so far


@stored_jit(static_argnames="options")
def path_metrics(
    start: Array,
    params: Params,
    env: Env,
    options: Options = Options(loop="checkpointed"),
    smoothing: Smoothing = Smoothing(),
) -> Metrics:
    """Runs the planner from ``start`` (2,) and returns its :class:`Metrics`.

    The run is the one :func:`iapf_jax.plan` makes with the same ``options``
    (same status and steps); ``options.record`` is ignored. Differentiate any
    field with respect to ``start`` or any field of ``params``, e.g.
    ``jax.grad(lambda p: path_metrics(x0, p, env, opts).arrival_length)(params)``
    (``opts.loop`` "scan" or "checkpointed"; "while" allows forward mode only).
    Jitted (``options`` static); no need to jit it yourself.

    Args:
      start: (2,) start position; its float dtype sets the dtype of the run.
      params: :class:`Params` of scalars.
      env: :class:`Env`.
      options: static :class:`Options`; the default uses the checkpointed loop.
      smoothing: :class:`Smoothing` temperatures (floats or () arrays).

    Returns:
      :class:`Metrics` of () arrays.
    """
    options = dataclasses.replace(options, record=False)
    check_inputs(start, params, env)
    start, params, env = as_dtype(start, params, env)
    tau_c, tau_g, tau_r = (jnp.asarray(t, start.dtype) for t in smoothing)
    has_obstacles = env.obstacles.shape[0] > 0
    stepper = make_stepper(params, env, options)

    dt = (jnp.asarray(1.0, start.dtype) if env.dt is None else env.dt) if env.moving else jnp.asarray(1.0, start.dtype)

    def soft_clear_at(q, steps):
        if not has_obstacles:
            return jnp.asarray(jnp.inf, q.dtype)
        return _point_soft_clearance(q, pot.at_time(env, steps.astype(q.dtype) * dt) if env.moving else env, tau_c)

    def body(carry):
        st, acc = carry
        st_new = stepper.step(st)
        # a move visits a new point (checked by the next call); nothing else does
        moved = st_new.steps > st.steps
        q = st_new.q
        soft_clear = acc.soft_clear
        if has_obstacles:
            soft_clear = jnp.where(
                moved, _soft_add(acc.soft_clear, soft_clear_at(q, st_new.steps), tau_c), acc.soft_clear
            )
        soft_goal = jnp.where(moved, _soft_add(acc.soft_goal, pot.safe_norm(q - env.goal), tau_g), acc.soft_goal)
        return st_new, _Acc(prev=jnp.where(moved, st.q, acc.prev), soft_clear=soft_clear, soft_goal=soft_goal)

    acc0 = _Acc(
        prev=start, soft_clear=soft_clear_at(start, jnp.zeros((), jnp.int32)), soft_goal=pot.safe_norm(start - env.goal)
    )
    carry = (stepper.init(start), acc0)
    st, acc = run_loop(body, carry, lambda c: is_running(c[0]), options)
    res = stepper.finish(st)

    # the crossing of the last move with the tolerance circle (mask the input)
    seg = st.q - acc.prev
    seg_len = pot.safe_norm(seg)
    w = acc.prev - env.goal
    dd, wd, ww = seg @ seg, w @ seg, w @ w
    disc = wd * wd - dd * (ww - params.tol**2)
    reached = (st.status == Status.REACHED) & (st.steps > 0)
    ok = reached & (dd > 0) & (disc >= 0)
    root = pot.safe_mask(ok, jnp.sqrt, disc)
    frac = pot.safe_mask(ok, lambda d: (-wd - root) / d, dd, fill=1.0)
    frac = jnp.where(ok, jnp.clip(frac, 0.0, 1.0), 1.0)
    arrival = jnp.where(
        reached,
        st.d_trav - (1.0 - frac) * seg_len,
        st.d_trav + jnp.maximum(res.e_rg - params.tol, 0.0),
    )
    k = st.steps.astype(start.dtype)
    arrival_t = jnp.where(reached, k - 1.0 + frac, k + jnp.maximum(res.e_rg - params.tol, 0.0) / params.c) * dt
    # d_miss: the goal's distance to the line of the last move (reached), else soft min
    cross = seg[0] * w[1] - seg[1] * w[0]
    line_dist = pot.safe_mask(ok, lambda d: jnp.abs(cross) / d, seg_len)
    margin = params.tol - jnp.where(ok, line_dist, acc.soft_goal)
    return Metrics(
        arrival_length=arrival,
        arrival_time=arrival_t,
        final_distance=res.e_rg,
        soft_clearance=acc.soft_clear,
        reach_margin=margin,
        reached_soft=jax.nn.sigmoid(margin / tau_r),
        status=res.status,
        steps=res.steps,
        d_trav=res.d_trav,
        min_clearance=res.min_clearance,
    )


@stored_jit(static_argnames=("metric", "options"))
def metric_grad(
    metric: SmoothMetric,
    start: Array,
    params: Params,
    env: Env,
    options: Options = Options(loop="checkpointed"),
    smoothing: Smoothing = Smoothing(),
) -> tuple[Array, Params, Array]:
    """Value and gradient of one :class:`Metrics` field in the mode ``options.loop`` allows.

    Reverse mode (``jax.value_and_grad``) for the scan kinds; forward mode
    (``jax.jacfwd``) for ``"while"``. Jitted (``metric`` and ``options``
    static); no need to jit it yourself.

    Args:
      metric: a differentiable field name of :class:`Metrics`.
      start, params, env, options, smoothing: as for :func:`path_metrics`.

    Returns:
      (value (), d/d params as a :class:`Params` (c and tol included), d/d start (2,)).
    """
    if metric not in literal_values(SmoothMetric):
        raise ValueError(f"not a differentiable metric: {metric!r} (one of {', '.join(literal_values(SmoothMetric))})")

    def f(p, x0):
        return getattr(path_metrics(x0, p, env, options, smoothing), metric)

    start, params, env = as_dtype(start, params, env)
    if options.loop == "while":
        value = f(params, start)
        g_p, g_x = jax.jacfwd(f, argnums=(0, 1))(params, start)
        return value, g_p, g_x
    value, (g_p, g_x) = jax.value_and_grad(f, argnums=(0, 1))(params, start)
    return value, g_p, g_x


class TeamMetrics(NamedTuple):
    """Smooth and exact metrics of one team run (:func:`team_metrics`).

    Attributes:
      arrival_time: (R,) each robot's time at its tolerance circle (as :class:`Metrics`'
        ``arrival_time``: the crossing of its last move, ``(j - 1 + s) dt`` for the team step j it got
        inside at; a robot that did not arrive: the team's steps plus its distance left over c).
      time_to_goal: () the last robot's arrival time (the team's time to goal).
      mean_arrival_time: () the robots' mean arrival time.
      soft_separation: () a soft minimum (``Smoothing.clearance``) of the gaps between every two robots
        at every team step (never above their least gap at the steps).
      status: int32 team :class:`Status` (not differentiable).
      steps: int32 team steps (not differentiable).
      min_separation: () the exact least gap (swept, as :class:`~iapf_jax.team.TeamResult`).
    """

    arrival_time: Array
    time_to_goal: Array
    mean_arrival_time: Array
    soft_separation: Array
    status: Array
    steps: Array
    min_separation: Array


@functools.partial(jax.jit, static_argnames="options")
def team_metrics(
    team: Team, params: Params, env: Env, options: Options = Options(), reach=None, smoothing: Smoothing = Smoothing()
) -> TeamMetrics:
    """Runs :func:`~iapf_jax.team.plan_team` (the same run: status and steps) and returns its
    :class:`TeamMetrics`. Its loop is a ``while`` loop: differentiate in forward mode (``jax.jvp``,
    ``jax.jacfwd``; :func:`team_metric_grad`). Discrete decisions (who waits, who arrives when) are
    constant under differentiation."""
    res = plan_team(team, params, env, dataclasses.replace(options, record=True), reach)
    traj = res.trajectory  # (T, R, 2), padded with the last positions
    assert traj is not None
    dtype = traj.dtype
    dt = (jnp.asarray(1.0, dtype) if env.dt is None else jnp.asarray(env.dt, dtype)) if env.moving else 1.0
    goals, radii = jnp.asarray(team.goals, dtype), jnp.asarray(team.radii, dtype)
    tol, c = jnp.asarray(params.tol, dtype), jnp.asarray(params.c, dtype)
    idx = jnp.arange(traj.shape[0], dtype=jnp.int32)
    valid = idx <= res.steps  # (T,)
    dist = pot.norm2(traj[..., 0] - goals[:, 0], traj[..., 1] - goals[:, 1])  # (T, R)
    inside = (dist <= tol) & valid[:, None]
    reached = (res.robots.status == Status.REACHED) & jnp.any(inside, axis=0)
    j = jnp.where(reached, jnp.argmax(inside, axis=0), 1)  # (R,) the first team step inside
    robots = jnp.arange(traj.shape[1])
    q1, q0 = traj[j, robots], traj[jnp.maximum(j - 1, 0), robots]  # (R, 2)
    seg, w = q1 - q0, q0 - goals
    dd, wd, ww = jnp.sum(seg * seg, -1), jnp.sum(w * seg, -1), jnp.sum(w * w, -1)
    disc = wd * wd - dd * (ww - tol**2)
    ok = reached & (dd > 0) & (disc >= 0)
    root = pot.safe_mask(ok, jnp.sqrt, disc)
    frac = jnp.where(ok, jnp.clip(pot.safe_mask(ok, lambda d: (-wd - root) / d, dd, fill=1.0), 0.0, 1.0), 1.0)
    left = jnp.maximum(dist[res.steps] - tol, 0.0)
    arrival = jnp.where(reached, (j.astype(dtype) - 1.0 + frac) * dt, (res.steps.astype(dtype) + left / c) * dt)
    a, b = jnp.triu_indices(traj.shape[1], 1)
    gaps = pot.norm2(traj[:, a, 0] - traj[:, b, 0], traj[:, a, 1] - traj[:, b, 1]) - radii[a] - radii[b]  # (T, P)
    tau = jnp.asarray(smoothing.clearance, dtype)
    gaps = jnp.where(valid[:, None], gaps, jnp.inf)
    soft = -tau * jax.nn.logsumexp(-gaps / tau) if a.shape[0] else jnp.asarray(jnp.inf, dtype)
    return TeamMetrics(
        arrival_time=arrival,
        time_to_goal=jnp.max(arrival),
        mean_arrival_time=jnp.mean(arrival),
        soft_separation=soft,
        status=res.status,
        steps=res.steps,
        min_separation=res.min_separation,
    )


def team_metric_grad(
    metric: TeamMetric,
    team: Team,
    params: Params,
    env: Env,
    options: Options = Options(),
    reach=None,
    smoothing: Smoothing = Smoothing(),
) -> tuple[Array, Params]:
    """Value and gradient (forward mode, ``jax.jacfwd``) of one :class:`TeamMetrics` field with respect to
    the gains (a :class:`Params`, c and tol included)."""
    if metric not in literal_values(TeamMetric):
        raise ValueError(
            f"not a differentiable team metric: {metric!r} (one of {', '.join(literal_values(TeamMetric))})"
        )

    def f(p):
        return getattr(team_metrics(team, p, env, options, reach, smoothing), metric)

    params = Params(*(jnp.asarray(x, team.starts.dtype) for x in params))
    return f(params), jax.jacfwd(f)(params)
