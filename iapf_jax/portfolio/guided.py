"""The field led by a coarse guide: the guide's corners as subgoals, one after another, then shortcut.

:func:`plan_guided` plans W worlds at once (host loop over legs, one
``plan_batch`` per leg over every world still going): leg j of a world runs
I-APF+ from where leg j - 1 ended to the guide's corner j + 1 (:mod:`iapf_jax.guide`),
which counts as reached within ``subgoal_tol`` (the last corner, the goal,
within the world's ``tol``); the field then chooses the path between the
corners, the guide only which way round. The legs' paths are joined and
shortcut with the portfolio's margin (:func:`iapf_jax.shortcut.shortcut`, every kept
segment tested), so a guided path is collision-free at the margin or not
given. ``--planner best`` uses it where the plain portfolio fails or its path
is long against the guide (:func:`iapf_jax.portfolio.plan.plan_portfolio`'s
``guide``; docs/any-map.md, "The coarse guide").
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..batch import plan_batch
from ..collision import host_clearance
from ..guide import DEFAULT_CELLS, Guide, coarse_guide
from ..layout import env_axes, host_env, map_per_run, take_rows
from ..programs import stored_jit
from ..shortcut import shortcut
from ..types import Options, Params, Status
from .options import GUIDE, LED

__all__ = [
    "GUIDE",
    "GUIDED_GAINS",
    "LED",
    "LEG_STEPS",
    "SUBGOAL_TOL",
    "GuidedResult",
    "guide_pass",
    "plan_guided",
    "shortcut_rows",
]

# The gains of the field between two corners: the portfolio's second set (a strong pull, short reach),
# taken as it is (not tuned for the guide: docs/any-map.md, "The coarse guide").
GUIDED_GAINS = Params(xi=0.21, eta=0.1, r=1.5, m=1.0, n_aux=10.0, n_adapt=1.0, c=0.2, tol=0.01)
# A corner other than the goal counts as reached this close (the field then heads for the next).
SUBGOAL_TOL = 0.3
# Steps of one leg (a leg is at most the field's diagonal; at c = 0.2, 1,024 steps walk 205 units).
LEG_STEPS = 1024


def _pad_rows(x: Any, b: int) -> np.ndarray:
    """``x`` (W, ...) padded to ``b`` rows by repeating its last."""
    x = np.asarray(x)
    return np.concatenate([x, np.repeat(x[-1:], b - len(x), 0)]) if b > len(x) else x


def _bucket(w: int) -> int:
    """The padded batch of ``w`` worlds: the next power of two, at least 8 (few compiled shapes)."""
    return max(8, 1 << (w - 1).bit_length())


class GuidedResult(NamedTuple):
    """Guided paths of W worlds (NumPy).

    Attributes:
      status: (W,) int32 REACHED where a collision-free (at the margin) shortcut path came of the legs;
        COLLIDED where the legs reached the goal but their shortcut was not clear; else the status of the
        first leg that did not reach its corner (INVALID: no guide).
      points: (W, size, 2) the shortcut polyline (its first ``n_points``; the rest repeat the last).
      n_points: (W,) int32.
      length: (W,) its length (inf where none).
      steps: (W,) int32 the field's steps over every leg.
    """

    status: np.ndarray
    points: np.ndarray
    n_points: np.ndarray
    length: np.ndarray
    steps: np.ndarray


def plan_guided(
    starts,
    env,
    guides: list[Guide | None],
    tol,
    margin: float,
    gains: Params = GUIDED_GAINS,
    options: Options = Options(method="iapf_plus", trap_window=25),
    subgoal_tol: float = SUBGOAL_TOL,
    size: int = 128,
    passes: int = 3,
) -> GuidedResult:
    """Plans W worlds along their guides (see the module).

    Args:
      starts: (W, 2) starts.
      env: W worlds (:func:`~iapf_jax.layout.stack_envs`; their goals are the guides' last corners).
      guides: one :class:`~iapf_jax.guide.Guide` (or None) per world.
      tol: the goal tolerance, one or (W,).
      margin: the clearance every kept segment has.
      gains: the field's gains (scalars; ``tol`` is set per leg).
      options: the field's options (``record`` and ``max_steps`` are set per leg).
      subgoal_tol: how near a corner other than the goal counts as reached.
      size, passes: the shortcut's resampling and passes.
    """
    starts = np.asarray(starts)
    w = len(starts)
    if len(guides) != w:
        raise ValueError(f"plan_guided: {len(guides)} guides for {w} worlds")
    dtype = starts.dtype
    tol_w = np.broadcast_to(np.asarray(tol, float), (w,))
    corners = [g.corners if g is not None else None for g in guides]
    legs = np.array([0 if c is None else len(c) - 1 for c in corners])
    status = np.where(legs > 0, int(Status.RUNNING), int(Status.INVALID)).astype(np.int32)
    pos = starts.astype(float).copy()
    paths: list[list[np.ndarray]] = [[starts[i : i + 1].astype(float)] for i in range(w)]
    steps = np.zeros(w, np.int32)
    for j in range(int(legs.max(initial=0))):
        go = (status == Status.RUNNING) & (legs > j)
        if not go.any():
            break
        rows = np.nonzero(go)[0]
        goal = pos.copy()
        last = legs == j + 1
        for i in rows:
            c = corners[i]
            assert c is not None  # a world without a guide never runs a leg
            goal[i] = c[j + 1]
        leg_tol = np.where(last, tol_w, subgoal_tol).astype(dtype)
        params = Params._make(
            leg_tol if name == "tol" else np.full(w, float(x), dtype) for name, x in zip(Params._fields, gains)
        )
        # one compiled shape per (bucket of W, obstacle count): every leg gets the same step limit
        opts = dataclasses.replace(options, record=True, max_steps=LEG_STEPS)
        pad = functools.partial(_pad_rows, b=_bucket(w))
        leg_env = map_per_run(host_env(env, dtype)._replace(goal=goal.astype(dtype)), pad)
        leg_params: Any = Params._make(pad(x) for x in params)
        res = plan_batch(jnp.asarray(pad(pos), dtype), leg_params, leg_env, opts, engine="vmap")
        res = jax.tree.map(lambda x: np.asarray(x)[:w], res)
        for i in rows:
            if res.status[i] != Status.REACHED:
                status[i] = res.status[i]
                continue
            k = int(res.steps[i])
            paths[i].append(res.trajectory[i, 1 : k + 1].astype(float))
            pos[i] = res.final[i]
            steps[i] += k
            if last[i]:
                status[i] = Status.REACHED
    # join and shortcut every reached world's path (one compiled shape: padded to the longest)
    done = np.nonzero(status == Status.REACHED)[0]
    points = np.zeros((w, size, 2), dtype)
    n_points = np.zeros(w, np.int32)
    length = np.full(w, np.inf)
    if len(done):
        joined = [np.concatenate(paths[i]) for i in done]
        sc = shortcut_rows(joined, take_rows(host_env(env, dtype), done), size, passes, margin)
        ok = sc.ok
        points[done[ok]] = sc.points[ok]
        n_points[done[ok]] = sc.n_points[ok]
        length[done[ok]] = sc.length[ok]
        status[done[~ok]] = Status.COLLIDED
    return GuidedResult(status=status, points=points, n_points=n_points, length=length, steps=steps)


def guide_pass(result, starts, env, tol, settings, cells: int = DEFAULT_CELLS):
    """``--planner best``'s guide (:class:`~.options.PortfolioOptions` ``guide``): for the worlds of a
    :class:`~.options.PortfolioResult` that failed or whose path is longer than ``settings.guide_long``
    times the straight line, the coarse guide (:func:`iapf_jax.guide.coarse_guide`), the field led along it
    (:func:`plan_guided`) and the guide's own polyline, both shortcut at the margin; the shortest
    collision-free of the three answers. Host NumPy in, a new result out (``winner`` :data:`LED`: the
    field led along the guide, :data:`GUIDE`: the guide's own polyline).

    Args:
      result: the portfolio's result for W worlds.
      starts: (W, 2); env: the W worlds (host, per world); tol: the goal tolerance, one or (W,).
    """
    straight = np.hypot(*(np.asarray(env.goal, float) - np.asarray(starts, float)).T)
    todo = np.nonzero((result.status != Status.REACHED) | (result.length > settings.guide_long * straight))[0]
    if not len(todo):
        return result
    sub = take_rows(env, todo)
    discs = np.concatenate([np.asarray(sub.obstacles, float), np.asarray(sub.obstacle_radius, float)[..., None]], -1)
    mask = np.ones(discs.shape[:2], bool) if sub.obstacle_mask is None else np.asarray(sub.obstacle_mask)
    robot = np.broadcast_to(np.asarray(sub.robot_radius, float), (len(todo),))
    goals = np.broadcast_to(np.asarray(sub.goal, float), (len(todo), 2))  # one goal shared, or one each
    guides = [
        coarse_guide(starts[i], goals[k], discs[k][mask[k]], robot[k], settings.margin, cells)
        for k, i in enumerate(todo)
    ]
    tol_t = np.broadcast_to(np.asarray(tol, float), (len(starts),))[todo]
    led = plan_guided(
        np.asarray(starts)[todo], sub, guides, tol_t, settings.margin, size=settings.size, passes=settings.passes
    )
    own = _guide_polylines(guides, sub, settings)
    out = {f: np.array(x, copy=True) for f, x in zip(result._fields, result)}
    for k, i in enumerate(todo):
        options = [
            (out["length"][i], None, 0),
            (led.length[k], (led.points[k], led.n_points[k]), LED),
            (own[k][0], own[k][1], GUIDE),
        ]
        length, path, tag = min(options, key=lambda o: o[0])
        if path is None or not np.isfinite(length):
            continue
        out["points"][i], out["n_points"][i] = path
        out["length"][i] = length
        out["status"][i] = Status.REACHED
        out["winner"][i] = tag
        out["d_trav"][i] = np.inf  # no run of a gain set made it
    pts, n = out["points"][todo], out["n_points"][todo]
    out["clearance"][todo] = host_clearance(pts, n, sub)
    return type(result)(**out)


def _guide_polylines(guides, env, settings) -> list[tuple[float, tuple | None]]:
    """Each guide's corners shortcut at the margin (one compiled shape): (length, (points, n)) or (inf, None)."""
    have = [k for k, g in enumerate(guides) if g is not None]
    out: list[tuple[float, tuple | None]] = [(np.inf, None)] * len(guides)
    if not have:
        return out
    sub = take_rows(env, np.asarray(have))
    sc = shortcut_rows([guides[k].corners for k in have], sub, settings.size, settings.passes, settings.margin)
    for j, k in enumerate(have):
        if sc.ok[j]:
            out[k] = (float(sc.length[j]), (sc.points[j], sc.n_points[j]))
    return out


def shortcut_rows(paths: list[np.ndarray], env, size: int, passes: int, margin: float):
    """:func:`~iapf_jax.shortcut.shortcut` of each path of ``paths`` ((T_i, 2) each) in its world (row i of
    ``env``, host, per world), host NumPy out. The rows and the points are padded to powers of two (at
    least 8 rows, 64 points): few compiled shapes, kept by the program store."""
    w, t = len(paths), max(len(p) for p in paths)
    rows, pts = _bucket(w), max(64, 1 << (t - 1).bit_length())
    dtype = np.asarray(env.obstacles).dtype
    padded = np.stack([_pad_rows(p, pts) for p in paths] + [_pad_rows(paths[-1], pts)] * (rows - w)).astype(dtype)
    count = np.array([len(p) for p in paths] + [len(paths[-1])] * (rows - w), np.int32)
    env_b = map_per_run(env, functools.partial(_pad_rows, b=rows))
    sc = _shortcut_program(jnp.asarray(padded), jnp.asarray(count), env_b, margin, size, passes)
    return jax.tree.map(lambda x: np.asarray(x)[:w], sc)


# The margin is an argument, not a static setting (as the portfolio's own shortcut programs).
@stored_jit(static_argnames=("size", "passes"))
def _shortcut_program(points, count, env, margin, size: int, passes: int):
    return jax.vmap(lambda p, c, e: shortcut(p, c, e, size, passes, margin), in_axes=(0, 0, env_axes(env)))(
        points, count, env
    )
