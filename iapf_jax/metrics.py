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
``final_distance``
  |q_K - q_g| (eq 24's E_rg), differentiable while the step count is fixed.
``soft_clearance``
  a soft minimum, ``-tau log sum exp(-d / tau)``, of the surface distances d
  (less the robot radius) over every visited point and every obstacle. It is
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
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp

from . import potentials as pot
from .loops import run_loop
from .planner import check_inputs, is_running, make_stepper
from .programs import stored_jit
from .types import Array, Env, Options, Params, Status, as_dtype, literal_values

__all__ = [
    "Metrics",
    "SmoothMetric",
    "Smoothing",
    "metric_grad",
    "path_metrics",
]

# The fields of Metrics that have a useful derivative.
SmoothMetric = Literal["arrival_length", "final_distance", "soft_clearance", "reach_margin", "reached_soft"]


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

    def soft_clear_at(q):
        if not has_obstacles:
            return jnp.asarray(jnp.inf, q.dtype)
        return _point_soft_clearance(q, env, tau_c)

    def body(carry):
        st, acc = carry
        st_new = stepper.step(st)
        # a move visits a new point (checked by the next call); nothing else does
        moved = st_new.steps > st.steps
        q = st_new.q
        soft_clear = acc.soft_clear
        if has_obstacles:
            soft_clear = jnp.where(moved, _soft_add(acc.soft_clear, soft_clear_at(q), tau_c), acc.soft_clear)
        soft_goal = jnp.where(moved, _soft_add(acc.soft_goal, pot.safe_norm(q - env.goal), tau_g), acc.soft_goal)
        return st_new, _Acc(prev=jnp.where(moved, st.q, acc.prev), soft_clear=soft_clear, soft_goal=soft_goal)

    acc0 = _Acc(prev=start, soft_clear=soft_clear_at(start), soft_goal=pot.safe_norm(start - env.goal))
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
    # d_miss: the goal's distance to the line of the last move (reached), else soft min
    cross = seg[0] * w[1] - seg[1] * w[0]
    line_dist = pot.safe_mask(ok, lambda d: jnp.abs(cross) / d, seg_len)
    margin = params.tol - jnp.where(ok, line_dist, acc.soft_goal)
    return Metrics(
        arrival_length=arrival,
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
