"""``plan_portfolio`` and ``score_gains``: every world with every gain set, the shortest collision-free path."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..collision import host_clearance
from ..layout import broadcast_per_run, check_env, first_slots, is_per_world, pad_host, take_rows, unmirror_paths
from ..planner import as_start
from ..types import ArrayLike, Env, Options, Params, Status, run_dtype
from .candidates import Stages, candidates
from .defaults import PORTFOLIO_OPTIONS, default_gains, default_mirror
from .guided import guide_pass
from .options import PortfolioBatch, PortfolioOptions, PortfolioResult
from .runs import host_inputs, mirror_flags, run_all

__all__ = ["plan_portfolio", "score_gains"]


def plan_portfolio(
    starts: ArrayLike,
    env: Env,
    gains: Params | None = None,
    options: Options = PORTFOLIO_OPTIONS,
    settings: PortfolioOptions = PortfolioOptions(),
    tol=None,
    mirror=None,
    *,
    batch: PortfolioBatch = PortfolioBatch(),
    stages: Stages = Stages(),
) -> PortfolioResult:
    """Plans each world with every gain set of ``gains`` and keeps the shortest collision-free path.

    A mirrored set runs in the world reflected about the horizontal line
    through its start (y -> 2 y_start - y: obstacles and goal), and its path is
    reflected back. The auxiliary force v (eq 18) always turns the robot the
    same way in the world's frame (towards -y at an obstacle ahead), so a
    mirrored set goes round obstacles and along walls the other way: another
    homotopy class for the same gains.

    Every world's runs go in one batch that keeps their paths
    (:func:`~iapf_jax.batch.plan_batch_traced`); the ``top`` shortest reached
    runs of each world are shortcut (:mod:`iapf_jax.shortcut`; a run's own
    path, where it is the answer itself, is checked segment by segment:
    :mod:`iapf_jax.collision`), ranked after the shortcut's first pass, and
    only the winner gets the further passes (:mod:`.candidates`).

    Args:
      starts: (2,) one start, or (W, 2) one per world.
      env: one :class:`Env` for every start, or W worlds (:func:`~iapf_jax.layout.stack_envs`).
      gains: a :class:`Params` of (K,) arrays (scalars are shared); None:
        :func:`default_gains`.
      options: the runs' options (:data:`PORTFOLIO_OPTIONS` by default: I-APF+, the trapped
        test every 25 moves; ``record`` is ignored).
      settings: :class:`PortfolioOptions`.
      tol: (W,) goal tolerance per world, overriding ``gains.tol`` (None: the gains').
      mirror: (K,) bool, which sets run mirrored; None: :func:`default_mirror`
        with the default gains, no set mirrored with given ``gains``.
      batch: :class:`PortfolioBatch`, how the runs are laid out (the same result but for the rounding of
        ``few_loop``: a call of at most ``batch.few`` worlds sums over obstacles in another order).
      stages: :class:`~.candidates.Stages`, the compiled pieces it calls (the batch, the checks, the shortcuts).

    Returns:
      a :class:`PortfolioResult` (W = 1 for a single start).
    """
    starts = _checked_starts(starts)
    if gains is None:  # the default portfolio, with its own mirror flags unless given
        gains, mirror = default_gains(run_dtype(starts)), default_mirror() if mirror is None else mirror
    _check_world_inputs(starts.shape[0], env, gains, tol, settings)
    starts, env, gains, tol = host_inputs(starts, env, gains, tol)
    w = starts.shape[0]
    options = batch.run_options(options, w)
    mirror = mirror_flags(mirror, np.shape(gains.xi)[0])
    n = int(np.shape(env.obstacles)[-2])
    if w <= batch.few and batch.bucket(n) > n:  # one compiled shape per bucket (bit for bit the same runs)
        env = pad_host(env, batch.bucket(n))
    # worlds of very different obstacle counts: each bucket padded to its own size (a padded obstacle
    # costs as much as a real one); a bucket of many worlds in calls of at most batch.max_worlds
    pieces = batch.split(env, w)
    if len(pieces) == 1:
        res = _plan_bucket(starts, env, gains, mirror, options, settings, tol, batch, stages)
        return _guided(res, starts, env, gains, tol, settings)
    out: dict[str, np.ndarray] = {}
    for rows, n in pieces:
        sub = take_rows(env, rows)
        if is_per_world(env, w) and env.obstacle_mask is not None:
            sub = first_slots(sub, n)
        part = _plan_bucket(
            starts[rows], sub, gains, mirror, options, settings, None if tol is None else tol[rows], batch, stages
        )
        for f, x in zip(PortfolioResult._fields, part):
            if f not in out:
                out[f] = np.zeros((w,) + x.shape[1:], x.dtype)
            out[f][rows] = x
    return _guided(PortfolioResult(**out), starts, env, gains, tol, settings)


def _guided(res: PortfolioResult, starts, env, gains, tol, settings) -> PortfolioResult:
    """``res`` after the coarse guide's pass (``settings.guide``): the worlds one per start (a shared one
    broadcast), the goal tolerance ``tol`` or the gain sets' least."""
    if not settings.guide:
        return res
    w = starts.shape[0]
    worlds = env if is_per_world(env, w) else broadcast_per_run(env, w)
    goal_tol = np.min(np.asarray(gains.tol)) if tol is None else tol
    return guide_pass(res, starts, worlds, goal_tol, settings)


def _checked_starts(starts) -> np.ndarray:
    """``starts`` as a (W, 2) NumPy array (a (2,) start is W = 1); ValueError naming what is wrong."""
    try:
        arr = np.asarray(jnp.asarray(as_start(starts, "starts")))
    except TypeError:
        raise ValueError(f"plan_portfolio: starts must be numbers, got {type(starts).__name__}") from None
    if arr.shape == (2,):
        return arr[None]
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 1:
        raise ValueError(f"plan_portfolio: starts must have shape (2,) or (W, 2) with W >= 1, got {arr.shape}")
    return arr


def _check_world_inputs(w: int, env, gains, tol, settings) -> None:
    """ValueError unless ``env`` is one world or ``w`` of them, ``gains`` a Params of scalars or (K,)
    arrays, ``tol`` () or (W,), and ``settings`` a PortfolioOptions."""
    if not isinstance(env, Env):
        raise ValueError(f"plan_portfolio: env must be an Env (make_env / stack_envs), got {type(env).__name__}")
    if env.moving:
        raise ValueError("plan_portfolio: plans static worlds only; this one has moving discs (docs/dynamic.md)")
    if not isinstance(settings, PortfolioOptions):
        raise ValueError(f"plan_portfolio: settings must be a PortfolioOptions, got {type(settings).__name__}")
    if np.ndim(env.obstacles) == 3 and np.shape(env.obstacles)[0] != w:
        raise ValueError(f"plan_portfolio: env holds {np.shape(env.obstacles)[0]} worlds for {w} starts")
    check_env(env, batch=w)
    if not isinstance(gains, Params):
        raise ValueError(f"plan_portfolio: gains must be a Params of (K,) arrays, got {type(gains).__name__}")
    sizes = {np.shape(x)[0] for x in gains if np.ndim(x) == 1}
    if any(np.ndim(x) > 1 for x in gains) or len(sizes) > 1 or 0 in sizes:
        shapes = {f: np.shape(x) for f, x in zip(Params._fields, gains)}
        raise ValueError(f"plan_portfolio: every gain must be a scalar or one (K,) array, K >= 1, got {shapes}")
    if tol is not None and np.shape(tol) not in ((), (w,)):
        raise ValueError(f"plan_portfolio: tol must be a scalar or have shape ({w},), got {np.shape(tol)}")


def _plan_bucket(starts, env, gains, mirror, options, settings, tol, batch, stages) -> PortfolioResult:
    """plan_portfolio of one bucket of worlds."""
    w, k = starts.shape[0], np.shape(gains.xi)[0]
    # 1. every world with every gain set, one batch (world-major: run w * k + j)
    runs = run_all(starts, env, gains, mirror, options, tol, batch, stages.run)
    status = np.asarray(runs.result.status).reshape(w, k)
    steps = np.asarray(runs.result.steps).reshape(w, k)
    d_trav = np.asarray(runs.result.d_trav).reshape(w, k)
    reached = status == Status.REACHED
    final = np.asarray(runs.result.final).reshape(w * k, 1, 2).copy()
    unmirror_paths(final, runs.flip, runs.starts)  # a one-point path per run

    # 2. the `top` shortest reached runs of each world: their paths shortcut (or checked, where kept as they are)
    top = min(settings.top, k)
    order = np.argsort(np.where(reached, d_trav, np.inf), axis=1, kind="stable")[:, :top]
    rows = (np.arange(w)[:, None] * k + order).reshape(-1)
    worlds = np.repeat(np.arange(w), top)
    few = batch.few_points if w <= batch.few else None
    c = candidates(runs, env, rows, worlds, options, settings, stages, groups=worlds, few_points=few)
    length = c.length.reshape(w, top)

    # 3. the shortest per world
    best = np.argmin(length, axis=1)
    found = np.isfinite(length[np.arange(w), best])
    pick = np.arange(w) * top + best
    winner = np.where(found, order[np.arange(w), best], -1).astype(np.int32)
    # no path: COLLIDED when runs reached the goal but no collision-free path came of them, else gain set 0's status
    out_status = np.where(found, int(Status.REACHED), np.where(reached.any(axis=1), int(Status.COLLIDED), status[:, 0]))
    points = c.points.reshape(len(rows), settings.size, 2)[pick]
    n_points = np.where(found, c.n_points[pick], 0).astype(np.int32)
    return PortfolioResult(
        status=out_status.astype(np.int32),
        points=points,
        n_points=n_points,
        length=np.where(found, length[np.arange(w), best], np.inf),
        d_trav=np.where(found, d_trav[np.arange(w), np.maximum(winner, 0)], np.inf),
        winner=winner,
        reached=reached,
        steps=steps,
        final=final.reshape(w, k, 2),
        clearance=host_clearance(points, n_points, env),
    )


def score_gains(
    starts,
    env,
    gains: Params,
    options: Options = PORTFOLIO_OPTIONS,
    settings: PortfolioOptions = PortfolioOptions(),
    tol=None,
    mirror=None,
    with_steps: bool = False,
    *,
    batch: PortfolioBatch = PortfolioBatch(),
    stages: Stages = Stages(),
):
    """(W, K) polyline length of every world with every gain set, each shortcut with every pass.

    (:func:`plan_portfolio` gives the passes after the first only to each
    world's shortest candidate after the first; its winner's length is this
    one's for the same gain set.)

    inf where the run did not reach the goal or no collision-free path came of
    it. What ``benchmarks/portfolio_train.py`` chooses the default portfolio from.
    With ``with_steps``, returns (length, steps): steps (W, K) int are the
    moves of each run, reached or not (what the portfolio's batch pays for it).
    """
    starts, env, gains, tol = host_inputs(np.asarray(jnp.asarray(starts)), env, gains, tol)
    w, k = starts.shape[0], np.shape(gains.xi)[0]
    options = batch.run_options(options, w)
    runs = run_all(starts, env, gains, mirror_flags(mirror, k), options, tol, batch, stages.run)
    rows = np.arange(w * k)
    few = batch.few_points if w <= batch.few else None
    length = candidates(runs, env, rows, rows // k, options, settings, stages, few_points=few).length.reshape(w, k)
    return (length, np.asarray(runs.result.steps).reshape(w, k)) if with_steps else length
