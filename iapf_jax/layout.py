"""A world's layout: building and checking an :class:`~iapf_jax.types.Env`, padding, stacking, per-run axes.

The one module that knows how a world is laid out in arrays: which fields are
per run in a batch (a leading axis), how worlds of different obstacle counts
are padded to one size (``obstacle_mask``) and stacked, how rows are taken,
repeated and broadcast, and how a world is mirrored about a start's y. The
batch engine, the portfolio and the sweep ask it; nothing else re-derives it.

Host-side helpers (``take_rows``, ``repeat_worlds``, ...) work on an Env whose
fields are NumPy arrays (:func:`host_env`), so the portfolio's gathers and
reflections are NumPy indexing, not one eager JAX op per field.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .potentials import positions_at
from .types import Env, Params

__all__ = [
    "batch_axes",
    "broadcast_per_run",
    "check_env",
    "check_env_values",
    "env_axes",
    "first_slots",
    "host_env",
    "is_per_world",
    "make_env",
    "map_per_run",
    "mirror_worlds",
    "pad_env",
    "pad_host",
    "repeat_worlds",
    "stack_envs",
    "take",
    "take_rows",
    "unmirror_paths",
]

# The rank of each field in a single run's Env; one more axis means one value per run.
_SINGLE_RANK = {
    "goal": 1,
    "obstacles": 2,
    "obstacle_radius": 1,
    "robot_radius": 0,
    "obstacle_mask": 1,
    "velocity": 2,
    "times": 2,
    "waypoints": 3,
    "dt": 0,
}


def _traced(env: Env) -> bool:
    return any(isinstance(x, jax.core.Tracer) for x in env if x is not None)


def _concrete(x) -> np.ndarray | None:
    """``x`` as a NumPy array, or None inside a trace (values cannot be checked there)."""
    if isinstance(x, jax.core.Tracer):
        return None
    return np.asarray(x)


def make_env(
    goal,
    obstacles=(),
    obstacle_radius=None,
    robot_radius=0.0,
    dtype=None,
    *,
    velocity=None,
    times=None,
    waypoints=None,
    dt=None,
) -> Env:
    """Builds an :class:`Env` from array-likes, checking shapes and values.

    Args:
      goal: (2,) goal position.
      obstacles: (N, 2) centres, or (N, 3) ``[x, y, radius]`` rows (then
        ``obstacle_radius`` must be None); one obstacle may be given flat, as
        (2,) or (3,); ``()`` or ``[]`` for none.
      obstacle_radius: (N,) radii (or one radius for all), or None: the radii of
        (N, 3) rows, else 0 (the paper's point obstacles).
      robot_radius: scalar robot radius, >= 0.
      dtype: float dtype; default: JAX's default float dtype.
      velocity: moving discs (docs/dynamic.md): (N, 2) a constant velocity per disc (0 for a static one) ...
      times, waypoints: ... and/or (N, P) strictly increasing times and (N, P, 2) positions per disc
        (piecewise linear, held before the first and after the last; a static disc repeats its
        position); the centres of ``obstacles`` must be where the waypoints put the discs at t = 0.
      dt: time per planner step with moving discs (default 1.0).

    Raises:
      ValueError: naming the argument, its shape and what it should be.
    """
    dtype = dtype or jnp.zeros(()).dtype
    obs = jnp.asarray(obstacles, dtype)
    if obs.size == 0:
        obs = obs.reshape(0, 2)
    if obs.ndim == 1 and obs.shape[0] in (2, 3):
        obs = obs[None]
    if obs.ndim != 2 or obs.shape[1] not in (2, 3):
        raise ValueError(
            f"make_env: obstacles must have shape (N, 2) or (N, 3) ([x, y] or [x, y, radius] rows), got {obs.shape}"
        )
    n = obs.shape[0]
    if obs.shape[1] == 3:
        if obstacle_radius is not None:
            raise ValueError("make_env: obstacles has [x, y, radius] rows and obstacle_radius is given too; pass one")
        obs, radius = obs[:, :2], obs[:, 2]
    elif obstacle_radius is None:
        radius = jnp.zeros(n, dtype)
    else:
        radius = jnp.asarray(obstacle_radius, dtype)
        if radius.ndim == 0:
            radius = jnp.full(n, radius, dtype)
        if radius.shape != (n,):
            raise ValueError(f"make_env: obstacle_radius must have shape ({n},) for {n} obstacles, got {radius.shape}")
    goal = jnp.asarray(goal, dtype)
    if goal.shape != (2,):
        raise ValueError(f"make_env: goal must have shape (2,), got {goal.shape}")
    robot = jnp.asarray(robot_radius, dtype)
    if robot.shape != ():
        raise ValueError(f"make_env: robot_radius must be a scalar, got shape {robot.shape}")
    for name, x in (("goal", goal), ("obstacles", obs), ("obstacle_radius", radius), ("robot_radius", robot)):
        v = _concrete(x)
        if v is not None and not np.all(np.isfinite(v)):
            raise ValueError(f"make_env: {name} must be finite (in {jnp.dtype(dtype).name}), got {v.tolist()}")
    for name, x in (("obstacle_radius", radius), ("robot_radius", robot)):
        v = _concrete(x)
        if v is not None and np.any(v < 0):
            raise ValueError(f"make_env: {name} must be >= 0, got {v.tolist()}")
    env = Env(goal=goal, obstacles=obs, obstacle_radius=radius, robot_radius=robot)
    if velocity is None and times is None and waypoints is None:
        if dt is not None:
            raise ValueError("make_env: dt is the time step of moving discs; give velocity or times and waypoints")
        return env
    return _with_motion(env, velocity, times, waypoints, 1.0 if dt is None else dt, dtype)


def _with_motion(env: Env, velocity, times, waypoints, dt, dtype) -> Env:
    """``env`` with the checked fields of moving discs (see :func:`make_env`)."""
    n = env.obstacles.shape[0]
    out: dict[str, Any] = {}
    if velocity is not None:
        vel = jnp.asarray(velocity, dtype)
        if vel.shape != (n, 2):
            raise ValueError(f"make_env: velocity must have shape ({n}, 2), one per disc, got {vel.shape}")
        out["velocity"] = vel
    if (times is None) != (waypoints is None):
        raise ValueError("make_env: times and waypoints go together (one time per waypoint)")
    if times is not None:
        t, w = jnp.asarray(times, dtype), jnp.asarray(waypoints, dtype)
        if t.ndim != 2 or t.shape[0] != n or t.shape[1] < 1:
            raise ValueError(f"make_env: times must have shape ({n}, P), P >= 1, got {t.shape}")
        if w.shape != (*t.shape, 2):
            raise ValueError(f"make_env: waypoints must have shape {(*t.shape, 2)} (one per time), got {w.shape}")
        tv = _concrete(t)
        if tv is not None and tv.shape[1] > 1 and not np.all(np.diff(tv, axis=1) > 0):
            i = int(np.flatnonzero(~np.all(np.diff(tv, axis=1) > 0, axis=1))[0])
            raise ValueError(f"make_env: times of disc {i} must be strictly increasing, got {tv[i].tolist()}")
        out["times"], out["waypoints"] = t, w
    step = jnp.asarray(dt, dtype)
    if step.shape != ():
        raise ValueError(f"make_env: dt must be a scalar, got shape {step.shape}")
    out["dt"] = step
    for name, x in out.items():
        v = _concrete(x)
        if v is not None and not np.all(np.isfinite(v)):
            raise ValueError(f"make_env: {name} must be finite, got {v.tolist()}")
    dv = _concrete(step)
    if dv is not None and not dv > 0:
        raise ValueError(f"make_env: dt must be > 0, got {float(dv)}")
    env = env._replace(**out)
    if times is not None:  # the discs' centres at t = 0 are the waypoints'
        at0 = positions_at(env, jnp.zeros((), dtype))
        given, want = _concrete(env.obstacles), _concrete(at0)
        if n and given is not None and want is not None and not _close(given, want):
            raise ValueError(
                "make_env: obstacles must be where the waypoints put the discs at t = 0 "
                f"({want.tolist()}), got {given.tolist()}"
            )
        env = env._replace(obstacles=at0)
    return env


def _close(a, b) -> bool:
    if a is None or b is None:
        return True
    return bool(np.allclose(a, b, rtol=0, atol=1e-9 * max(1.0, float(np.max(np.abs(b), initial=0)))))


def _pad(env: Any, n: int, xp) -> Any:
    """The obstacles, radii and mask of ``env`` (one world or stacked ones) padded to ``n`` with ``xp``
    (NumPy or ``jax.numpy``); goal and robot radius as they are."""
    n_obs = xp.shape(env.obstacles)[-2]
    if n < n_obs:
        raise ValueError(f"pad_env: the world has {n_obs} obstacles, more than n={n}")
    obstacles = xp.asarray(env.obstacles)
    lead = obstacles.shape[:-2]  # () for one world, (B,) for stacked ones
    mask = xp.ones((*lead, n_obs), bool) if env.obstacle_mask is None else xp.asarray(env.obstacle_mask, bool)
    extra = n - n_obs
    moving = {}
    if env.velocity is not None:  # padding discs stand still
        v = xp.asarray(env.velocity)
        moving["velocity"] = xp.concatenate([v, xp.zeros((*lead, extra, 2), v.dtype)], axis=-2)
    if env.times is not None:  # ... at a zero waypoint, with the first disc's times
        t, w = xp.asarray(env.times), xp.asarray(env.waypoints)
        fill = xp.zeros((*lead, extra, t.shape[-1]), t.dtype) + t[..., :1, :]
        moving["times"] = xp.concatenate([t, fill], axis=-2)
        moving["waypoints"] = xp.concatenate([w, xp.zeros((*lead, extra, *w.shape[-2:]), w.dtype)], axis=-3)
    return env._replace(
        obstacles=xp.concatenate([obstacles, xp.zeros((*lead, extra, 2), obstacles.dtype)], axis=-2),
        obstacle_radius=xp.concatenate(
            [xp.asarray(env.obstacle_radius), xp.zeros((*lead, extra), obstacles.dtype)], axis=-1
        ),
        obstacle_mask=xp.concatenate([mask, xp.zeros((*lead, extra), bool)], axis=-1),
        **moving,
    )


def pad_host(env: Any, n: int) -> Any:  # an Env of NumPy padded fields
    """:func:`pad_env` on the host: the obstacles, radii and mask of ``env`` (one world or stacked ones)
    padded to ``n`` in NumPy (no JAX program is compiled); goal and robot radius as they are."""
    return _pad(env, n, np)


def pad_env(env: Env, n: int) -> Env:
    """``env`` with its obstacles padded to ``n`` by entries that contribute nothing (``obstacle_mask``).

    A run in the padded world is the run in ``env``, bit for bit. The padded
    fields are JAX arrays; a concrete world is padded on the host
    (:func:`pad_host`, no JAX program per world shape), a traced one in JAX.
    A mask is added even when nothing is padded (one pytree shape).
    """
    if not _traced(env):
        host = pad_host(env, n)
        return host._replace(**{f: jnp.asarray(getattr(host, f)) for f in _PADDED if getattr(host, f) is not None})
    return _pad(env, n, jnp)


# The fields of moving discs.
_MOTION = ("velocity", "times", "waypoints", "dt")
# The fields padding changes.
_PADDED = ("obstacles", "obstacle_radius", "obstacle_mask", "velocity", "times", "waypoints")


def stack_envs(envs, n: int | None = None) -> Env:
    """One batched :class:`Env` of B worlds, each padded to ``n`` obstacles (default: the most of any).

    Returns goal (B, 2), obstacles (B, N, 2), obstacle_radius (B, N),
    robot_radius (B,) and obstacle_mask (B, N) as JAX arrays: ``plan_batch``
    plans run b in world b. Concrete worlds are padded and stacked on the host
    (one transfer per field, no JAX program per world shape).
    """
    envs = list(envs)
    if not envs:
        raise ValueError("stack_envs: no worlds")
    kinds = {
        tuple(getattr(e, f) is None for f in _MOTION) + (np.shape(e.times)[-1:] if e.times is not None else (),)
        for e in envs
    }
    if len(kinds) > 1:
        raise ValueError(
            "stack_envs: the worlds must all be static or all move the same way (velocity, times and "
            "waypoints set in all or none, the same waypoint count)"
        )
    n = max(np.shape(e.obstacles)[0] for e in envs) if n is None else n
    if any(_traced(e) for e in envs):
        padded = [pad_env(e, n) for e in envs]
        return jax.tree.map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]), *padded)

    def stack(*xs):
        if all(isinstance(x, np.ndarray) or (isinstance(x, jax.Array) and not x.weak_type) for x in xs):
            return jnp.asarray(np.stack([np.asarray(x) for x in xs]))
        return jnp.stack([jnp.asarray(x) for x in xs])  # Python scalars: JAX's weak types kept

    return jax.tree.map(stack, *[pad_host(e, n) for e in envs])


def check_env(env: Env, batch: int | None = None, where: str = "env") -> None:
    """ValueError unless ``env`` has the shapes of one run.

    With ``batch`` (``plan_batch``), the goal may also be (batch, 2), and the
    world may be one per run: obstacles (batch, N, 2), radii and mask (batch, N),
    robot radius (batch,) (see :func:`stack_envs`).
    """
    per_run = batch is not None and jnp.ndim(env.obstacles) == 3
    lead = (batch,) if per_run else ()
    shape = jnp.shape(env.obstacles)
    ok = len(shape) == 2 + len(lead) and shape[-1] == 2 and tuple(shape[: len(lead)]) == lead
    n = shape[-2] if ok else None
    goal_ok = ((2,),) if batch is None else ((2,), (batch, 2))
    if jnp.shape(env.goal) not in goal_ok:
        want = " or ".join(str(s) for s in goal_ok)
        raise ValueError(f"{where}.goal must have shape {want}, got {jnp.shape(env.goal)}")
    if n is None:
        want = "(N, 2)" if batch is None else f"(N, 2) or ({batch}, N, 2)"
        raise ValueError(f"{where}.obstacles must have shape {want}, got {shape}; build it with make_env")
    for name in ("obstacle_radius", "obstacle_mask"):
        x = getattr(env, name)
        if x is not None and jnp.shape(x) != (*lead, n):
            raise ValueError(f"{where}.{name} must have shape {(*lead, n)}, got {jnp.shape(x)}")
    if jnp.shape(env.robot_radius) not in ((), lead):
        raise ValueError(f"{where}.robot_radius must be a scalar, got shape {jnp.shape(env.robot_radius)}")
    _check_motion(env, lead, n, where)
    check_env_values(env, where)


def _check_motion(env: Env, lead: tuple, n: int, where: str) -> None:
    """ValueError unless the fields of moving discs (if any) have the shapes of ``n`` discs."""
    if env.velocity is not None and jnp.shape(env.velocity) != (*lead, n, 2):
        raise ValueError(f"{where}.velocity must have shape {(*lead, n, 2)}, got {jnp.shape(env.velocity)}")
    if (env.times is None) != (env.waypoints is None):
        raise ValueError(f"{where}.times and {where}.waypoints go together")
    if env.times is not None and env.waypoints is not None:
        ts = jnp.shape(env.times)
        if len(ts) != len(lead) + 2 or ts[: len(lead) + 1] != (*lead, n) or ts[-1] < 1:
            raise ValueError(f"{where}.times must have shape {(*lead, n)} + (P,), got {ts}")
        if jnp.shape(env.waypoints) != (*ts, 2):
            raise ValueError(f"{where}.waypoints must have shape {(*ts, 2)}, got {jnp.shape(env.waypoints)}")
    if env.moving and env.dt is not None and jnp.shape(env.dt) not in ((), lead):
        raise ValueError(f"{where}.dt must be a scalar, got shape {jnp.shape(env.dt)}")


def check_env_values(env: Env, where: str = "env") -> None:
    """ValueError unless ``env``'s concrete radii are >= 0 (a negative radius would weaken the collision
    test). Non-finite values are not refused here: a run with them stops INVALID, never reached."""
    for name in ("obstacle_radius", "robot_radius"):
        v = _concrete(getattr(env, name))
        if v is None or v.size == 0:
            continue
        if v.dtype.kind not in "fiub":
            raise ValueError(f"{where}.{name} must be real numbers, got dtype {v.dtype}")
        if np.any(v < 0):
            raise ValueError(f"{where}.{name} must be >= 0, got {float(v[v < 0].ravel()[0])}")


def env_axes(env: Env) -> Env:
    """``vmap`` in_axes of ``env``: 0 for a per-run field, None for a shared one (or a None mask).

    A field is per run when it has one axis more than in a single run's
    :class:`Env`: a (B, 2) goal; (B, N, 2) obstacles with (B, N) radii and mask;
    a (B,) robot radius.
    """
    return Env._make(
        None if x is None else (0 if jnp.ndim(x) > _SINGLE_RANK[k] else None) for k, x in zip(Env._fields, env)
    )


def batch_axes(params: Params, env: Env) -> tuple[Any, Any]:
    """``vmap`` in_axes of ``params`` ((B,) leaves: 0, scalars: None) and ``env`` (:func:`env_axes`).

    Returns a :class:`Params` and an :class:`Env` whose leaves are axes (0 or
    None; a None mask stays None).
    """
    return Params._make(0 if jnp.ndim(x) == 1 else None for x in params), env_axes(env)


def take(tree, axes, row):
    """The leaves of ``tree`` whose axis is 0, at ``row``; the others as they are."""
    return jax.tree.map(lambda x, ax: x if ax is None else x[row], tree, axes, is_leaf=lambda x: x is None)


# Host-side layout (Envs of NumPy fields) --------------------------------------------------------------


def host_env(env: Env, dtype) -> Any:  # an Env of NumPy fields
    """``env`` with every field a NumPy array: floats in ``dtype``, the mask bool (None kept)."""

    def host(x, field):
        if x is None:
            return None
        return np.asarray(x, bool if field == "obstacle_mask" else dtype)

    return Env._make(host(x, f) for x, f in zip(env, Env._fields))


def is_per_world(env: Env, w: int) -> bool:
    """Whether ``env`` holds ``w`` worlds (obstacles (w, N, 2)) rather than one shared world."""
    return np.ndim(env.obstacles) == 3 and np.shape(env.obstacles)[0] == w


def map_per_run(env: Env, fn: Callable) -> Any:  # an Env of NumPy fields
    """``fn`` applied to the per-run fields of ``env`` (leading axis; see :func:`env_axes`), the shared ones kept."""
    return Env._make(x if ax is None else fn(x) for x, ax in zip(env, env_axes(env)))


def take_rows(env: Env, rows) -> Any:
    """The rows ``rows`` of ``env``'s per-run fields; shared fields as they are."""
    return map_per_run(env, lambda x: x[rows])


def repeat_worlds(env: Env, k: int) -> Any:
    """Each world's per-run fields repeated ``k`` times (world-major); shared fields as they are."""
    return map_per_run(env, lambda x: np.repeat(x, k, axis=0))


def broadcast_per_run(env: Env, r: int) -> Any:  # an Env of NumPy fields
    """``env`` with every field per run: the shared ones broadcast to a leading axis of ``r`` (None kept)."""
    return Env._make(
        x if x is None or ax == 0 else np.broadcast_to(x, (r,) + np.shape(x)) for x, ax in zip(env, env_axes(env))
    )


def first_slots(env: Any, n: int) -> Any:  # an Env of NumPy fields, obstacles and mask per run
    """``env`` with only its first ``n`` obstacle slots (per-run obstacles, radii and mask)."""
    return env._replace(
        obstacles=env.obstacles[:, :n],
        obstacle_radius=env.obstacle_radius[:, :n],
        obstacle_mask=env.obstacle_mask[:, :n],
    )


def mirror_worlds(env: Env, sy: np.ndarray, flip: np.ndarray) -> Any:
    """``env`` (per run, leading axis R; NumPy) with the runs ``flip`` (R,) reflected about y = ``sy`` (R,).

    Obstacles and goal are reflected (y -> 2 sy - y); radii and mask are as they are.
    """

    def reflect(y, axes):
        f = flip.reshape((-1,) + (1,) * axes)
        return np.where(f, 2 * sy.reshape((-1,) + (1,) * axes) - y, y)

    obstacles = env.obstacles.copy()
    obstacles[..., 1] = reflect(env.obstacles[..., 1], 1)
    goal = env.goal.copy()
    goal[:, 1] = reflect(env.goal[:, 1], 0)
    return env._replace(goal=goal, obstacles=obstacles)


def unmirror_paths(paths: np.ndarray, flip: np.ndarray, starts: np.ndarray) -> None:
    """The paths ``paths`` (L, T, 2) of runs in mirrored worlds (``flip`` (L,)) reflected back about
    their start's y (``starts`` (L, 2)), in place: the inverse of :func:`mirror_worlds` for a path."""
    paths[flip, :, 1] = 2 * starts[flip, 1][:, None] - paths[flip, :, 1]
