"""Gradient-based tuning of the gains: shorter paths that still reach the goal safely.

:func:`tune` chooses values for some gains (any of xi, eta, r, m, n_aux, n_adapt)
that minimise the mean path length over one or many starts, subject to every
run reaching the goal with a clearance of at least ``clearance``. In three
stages:

1. **Grid seed.** A coarse log-spaced grid over the chosen gains (the given
   gains included), every point run by the exact planner
   (:func:`iapf_jax.plan_batch`, vmapped); the best feasible points seed stage 2.
2. **Adam (optax) on a smooth surrogate**, in log space, from each seed at
   once (``jax.vmap`` of ``jax.value_and_grad`` through the checkpointed loop):
   ``mean(arrival_length) + w * mean(relu(clearance + margin - soft_clearance)^2
   + relu(margin_target - reach_margin)^2)`` (see :mod:`iapf_jax.metrics`), with
   ``margin_target = tol - reach_slack * sqrt(tol^2 - c^2 / 4)``.
3. **Exact verification.** Every iterate is rerun by the exact planner
   (``plan_batch``, the ``while`` loop and the config's ``max_steps``); the
   result is the feasible point (all runs reached, min clearance >=
   ``clearance``) with the smallest mean D_trav, never a surrogate value.

Nothing here prints or reads files; ``iapf tune`` (``iapf_jax.cli.tune``) does.
"""

from __future__ import annotations

import itertools
import math
from typing import NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax

from .batch import plan_batch
from .metrics import Smoothing, path_metrics
from .types import GAINS, Array, Env, Options, Params, Result, Status

__all__ = [
    "DEFAULT_LEARNING_RATE",
    "GRID_RANGES",
    "TuneResult",
    "grid_values",
    "tune",
]

# Log-spaced grid ranges of each gain (positive values only: the search is in log space).
GRID_RANGES = {
    "xi": (0.05, 3.0),
    "eta": (0.05, 5.0),
    "r": (0.5, 10.0),
    "m": (1.0, 200.0),
    "n_aux": (0.01, 10.0),
    "n_adapt": (0.05, 10.0),
}


# Adam's step size in log(gain), the default of tune() and of `iapf tune --lr`.
DEFAULT_LEARNING_RATE = 0.01
# Default grid size: at most this many points, and 3 to this many values per gain.
_GRID_BUDGET = 16384
_GRID_AXIS_MAX = 33


class TuneResult(NamedTuple):
    """What :func:`tune` found.

    Attributes:
      names: the tuned gains.
      before_params, after_params: :class:`Params` before and after.
      before, after: exact :class:`Result` of every start (leading axis S),
        from :func:`iapf_jax.plan_batch` with the config's ``max_steps``.
      feasible: whether ``after`` meets the constraints (else ``after`` is ``before``).
      grid_size: number of grid points run in stage 1.
      seeds: (n_seeds, k) the seeds of stage 2 (gains in ``names`` order).
      objective: (iters, n_seeds) surrogate objective along the Adam iterations.
      candidates: number of points verified with the exact planner.
      seed_d_trav: () mean exact D_trav of the best grid point (nan if none is
        feasible), to tell what stage 2 added.
    """

    names: tuple[str, ...]
    before_params: Params
    after_params: Params
    before: Result
    after: Result
    feasible: bool
    grid_size: int
    seeds: np.ndarray
    objective: np.ndarray
    candidates: int
    seed_d_trav: float


def _with_gains(params: Params, names: Sequence[str], values) -> Params:
    return params._replace(**{k: values[..., i] for i, k in enumerate(names)})


def _exact(starts: Array, params: Params, env: Env, names, values: np.ndarray, max_steps: int) -> Result:
    """Exact runs of every (candidate, start) pair; leaves shaped (C, S)."""
    n_c, n_s = values.shape[0], starts.shape[0]
    dtype = starts.dtype
    flat = jnp.asarray(np.repeat(values, n_s, axis=0), dtype)
    p = jax.tree.map(lambda x: jnp.full((n_c * n_s,), x, dtype), params)
    p = _with_gains(p, names, flat)
    res = plan_batch(jnp.tile(starts, (n_c, 1)), p, env, Options(max_steps=max_steps))
    return jax.tree.map(lambda x: np.asarray(x).reshape((n_c, n_s) + x.shape[1:]), res)


def _score(res: Result, clearance: float) -> tuple[np.ndarray, np.ndarray]:
    """(feasible (C,), mean D_trav (C,)) of exact runs shaped (C, S)."""
    ok = np.all((res.status == Status.REACHED) & (res.min_clearance >= clearance), axis=1)
    return ok, np.mean(res.d_trav, axis=1)


def grid_values(names: Sequence[str], base: Params, points: int) -> np.ndarray:
    """(G, k) the stage-1 grid: ``points`` log-spaced values per gain, plus ``base``."""
    axes = [np.geomspace(*GRID_RANGES[k], points) for k in names]
    grid = np.array(list(itertools.product(*axes)), float).reshape(-1, len(names))
    here = np.array([[float(getattr(base, k)) for k in names]])
    return np.concatenate([here, grid])


def tune(
    starts: Array,
    params: Params,
    env: Env,
    names: Sequence[str],
    *,
    clearance: float = 0.25,
    max_steps: int = 5000,
    grid_points: int | None = None,
    n_seeds: int = 4,
    iters: int = 60,
    learning_rate: float = DEFAULT_LEARNING_RATE,
    margin: float = 0.02,
    reach_slack: float = 0.9,
    penalty: float = 1e4,
    smoothing: Smoothing = Smoothing(),
) -> TuneResult:
    """Tunes the gains ``names`` to shorten the paths from ``starts``.

    Args:
      starts: (S,) or (S, 2) start points (one or many), float.
      params: :class:`Params` of scalars: the gains before tuning and the fixed rest.
      env: :class:`Env`.
      names: the gains to tune, a subset of ``types.GAINS``.
      clearance: the least min clearance every tuned run must keep.
      max_steps: step limit of the exact runs.
      grid_points: grid values per gain in stage 1; default: as many as keep the
        grid within 16384 points, 3 to 33 per gain (5 per gain for all six).
      n_seeds: how many of the best grid points seed stage 2.
      iters: Adam iterations per seed.
      learning_rate: Adam step size, in log(gain).
      margin: extra clearance the surrogate asks for (the soft clearance is a
        lower bound of the hard one; this absorbs the step to exact runs).
      reach_slack: the surrogate asks the line of the last move to pass within
        ``reach_slack * sqrt(tol^2 - c^2 / 4)`` of the goal (within that bound
        a point always lands inside ``tol``; see ``metrics.Metrics.reach_margin``).
      penalty: weight of the squared constraint violations.
      smoothing: temperatures of the smooth metrics.

    Returns:
      a :class:`TuneResult`; ``after`` comes from the exact planner.
    """
    names = tuple(names)
    bad = [k for k in names if k not in GAINS]
    if not names or bad or len(set(names)) != len(names):
        raise ValueError(f"names must be distinct gains from {', '.join(GAINS)}; got {', '.join(names) or 'none'}")
    starts = jnp.asarray(starts)
    starts = starts.reshape(-1, 2)
    dtype = starts.dtype
    params = jax.tree.map(lambda x: jnp.asarray(x, dtype), params)
    env = jax.tree.map(lambda x: jnp.asarray(x, dtype), env)
    k = len(names)
    base = np.array([float(getattr(params, n)) for n in names])
    if np.any(base <= 0):
        raise ValueError("tuned gains must start positive (the search is in log space)")

    # 1. the grid seed, exact runs
    if grid_points is None:
        grid_points = max(3, min(_GRID_AXIS_MAX, int(math.floor(_GRID_BUDGET ** (1.0 / k) + 1e-9))))
    grid = grid_values(names, params, grid_points)
    res = _exact(starts, params, env, names, grid, max_steps)
    ok, dist = _score(res, clearance)
    before = jax.tree.map(lambda x: x[0], res)
    # rank: feasible first by D_trav, then the rest by how close they came
    viol = np.mean(np.maximum(clearance - res.min_clearance, 0.0), axis=1) + np.mean(
        res.status != Status.REACHED, axis=1
    )
    order = np.lexsort((dist, viol, ~ok))
    seeds = grid[order[:n_seeds]]
    seed_d_trav = float(dist[order[0]]) if ok[order[0]] else math.nan
    seed_steps = int(np.max(res.steps[order[:n_seeds]]))

    # 2. Adam on the smooth surrogate, all seeds at once
    n_scan = int(min(max_steps, math.ceil(1.25 * seed_steps) + 50))
    opts = Options(max_steps=n_scan, loop="checkpointed", obstacle_loop="vectorized")
    tol, c = float(params.tol), float(params.c)
    miss_max = reach_slack * math.sqrt(max(tol * tol - 0.25 * c * c, 0.0))
    objective_fn = _objective(starts, params, env, names, opts, smoothing, clearance + margin, tol - miss_max, penalty)
    opt = optax.adam(learning_rate)
    theta = jnp.log(jnp.asarray(seeds, dtype))
    opt_state = jax.vmap(opt.init)(theta)

    @jax.jit
    def update(theta, opt_state):
        val, g = jax.vmap(jax.value_and_grad(objective_fn))(theta)
        g = jnp.where(jnp.isfinite(g), g, 0.0)
        # optax mixes its int32 step count with floats; allow that under strict promotion
        with jax.numpy_dtype_promotion("standard"):
            upd, opt_state = jax.vmap(opt.update)(g, opt_state, theta)
        return optax.apply_updates(theta, upd), opt_state, val

    path, objective = [], []
    for _ in range(iters):
        theta, opt_state, val = update(theta, opt_state)
        path.append(np.exp(np.asarray(theta)))
        objective.append(np.asarray(val))
    cands = np.concatenate([seeds] + path) if path else seeds

    # 3. exact verification of every iterate
    res_c = _exact(starts, params, env, names, cands, max_steps)
    ok_c, dist_c = _score(res_c, clearance)
    feasible = bool(np.any(ok_c))
    if feasible:
        best = int(np.argmin(np.where(ok_c, dist_c, np.inf)))
        values = cands[best]
        after = jax.tree.map(lambda x: x[best], res_c)
    else:
        values, after = base, before
    after_params = _with_gains(params, names, jnp.asarray(values, dtype))
    return TuneResult(
        names=names,
        before_params=params,
        after_params=after_params,
        before=before,
        after=after,
        feasible=feasible,
        grid_size=int(grid.shape[0]),
        seeds=seeds,
        objective=np.array(objective).reshape(-1, seeds.shape[0]),
        candidates=int(cands.shape[0]),
        seed_d_trav=seed_d_trav,
    )


def _objective(starts, params, env, names, options, smoothing, clear_target, margin_target, penalty):
    """The smooth surrogate J(log gains (k,)) -> () of stage 2."""
    metrics_of = jax.vmap(path_metrics, in_axes=(0, None, None, None, None))

    def objective(theta):
        p = _with_gains(params, names, jnp.exp(theta))
        m = metrics_of(starts, p, env, options, smoothing)
        clear_gap = jnp.maximum(clear_target - m.soft_clearance, 0.0)
        reach_gap = jnp.maximum(margin_target - m.reach_margin, 0.0)
        return jnp.mean(m.arrival_length) + penalty * jnp.mean(clear_gap**2 + reach_gap**2)

    return objective
