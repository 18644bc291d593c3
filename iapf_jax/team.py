"""Teams of robots: R robots in one world, each a disc the others avoid, all stepping at once.

:func:`plan_team` runs one team on a bounded loop: at every step each robot
(``vmap`` over robots) takes one move of the one-robot step rule
(:func:`iapf_jax.planner.make_stepper`) in the world as it is then: the
world's discs where they are at that time, and the other robots as discs of
their radii plus ``reach`` (default 2 c: its own move and theirs in the same
step; with one c, robots of an 8-robot swap touched). A robot whose move
would touch another robot's or a disc waits that step instead (a fixed-length step
cannot slow down: without it, 16-robot swaps touched in 44% of the worlds).
Then every move is checked exactly against every disc's and every other
robot's own move over the step (relative motion,
:func:`iapf_jax.potentials.swept_clearance`). A robot that reached its goal
stays there, a disc for the others. The team's status: REACHED when every
robot reached its goal, COLLIDED at the first contact (robot-robot or
robot-disc), TRAPPED at a deadlock (over ``Options.trap_window`` steps no
running robot got farther than ``trap_ratio * trap_window * c`` from where it
was) or when every robot left has stopped trapped, MAX_STEPS, INVALID.
docs/dynamic.md.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import potentials as pot
from .layout import check_env
from .planner import State, as_start, make_stepper
from .types import Array, Env, Options, Params, Result, Status, check_params

__all__ = [
    "Team",
    "TeamProblem",
    "TeamResult",
    "TeamStepper",
    "cast_team",
    "make_team",
    "plan_team",
    "team_axes",
    "team_stepper",
]


class Team(NamedTuple):
    """The robots of a team (a pytree).

    Attributes:
      starts: (R, 2) start points.
      goals: (R, 2) goals.
      radii: (R,) robot radii.
    """

    starts: Array
    goals: Array
    radii: Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TeamProblem:
    """A team config's problem (``[[robots]]`` tables; :func:`iapf_jax.io.config.load_team_or_config`), a
    pytree as :class:`~iapf_jax.types.Problem` is (``name`` and ``max_steps`` static).

    Attributes:
      team: the :class:`Team`.
      params: :class:`Params` (one gain set for every robot).
      env: the world (its ``goal`` is robot 0's; :func:`plan_team` gives each robot its own).
      name: a short name (the config file's stem).
      max_steps: the step limit.
    """

    team: Team
    params: Params
    env: Env
    name: str = dataclasses.field(default="team", metadata={"static": True})
    max_steps: int = dataclasses.field(default=5000, metadata={"static": True})


class TeamResult(NamedTuple):
    """A team run's outcome.

    Attributes:
      status: () int32 team :class:`Status` (see the module).
      robots: the per-robot :class:`Result` (leaves (R, ...)); a robot still on its way when the team
        stopped says RUNNING.
      steps: () int32 team steps taken.
      min_separation: () the least surface gap between two robots over the run (swept, exact; inf for
        one robot).
      trajectory: (max_steps + 1, R, 2) positions with ``options.record`` (padded with the last), else None.
    """

    status: Array
    robots: Result
    steps: Array
    min_separation: Array
    trajectory: Array | None = None


def make_team(starts, goals, radii=0.0, env: Env | None = None, dtype=None) -> Team:
    """A checked :class:`Team`: R >= 1 robots, finite, none overlapping another (or a disc of ``env`` at
    t = 0, if given); ``radii`` one for all or (R,). ValueError naming the argument."""
    dtype = dtype or jnp.zeros(()).dtype
    s, g = np.asarray(starts, float), np.asarray(goals, float)
    if s.ndim != 2 or s.shape[1] != 2 or s.shape[0] < 1:
        raise ValueError(f"make_team: starts must have shape (R, 2) with R >= 1 robots, got {s.shape}")
    if g.shape != s.shape:
        raise ValueError(f"make_team: goals must have the starts' shape {s.shape}, got {g.shape}")
    r = np.broadcast_to(np.asarray(radii, float), (s.shape[0],)) if np.ndim(radii) == 0 else np.asarray(radii, float)
    if r.shape != (s.shape[0],):
        raise ValueError(f"make_team: radii must be one number or ({s.shape[0]},), got {r.shape}")
    for name, x in (("starts", s), ("goals", g), ("radii", r)):
        if not np.all(np.isfinite(x)):
            raise ValueError(f"make_team: {name} must be finite, got {x.tolist()}")
    if np.any(r < 0):
        raise ValueError(f"make_team: radii must be >= 0, got {r.tolist()}")
    gap = np.hypot(*(s[:, None] - s[None]).transpose(2, 0, 1)) - r[:, None] - r[None]
    np.fill_diagonal(gap, np.inf)
    if np.any(gap <= 0):
        i, j = np.unravel_index(int(np.argmin(gap)), gap.shape)
        raise ValueError(f"make_team: robots {i} and {j} overlap at their starts ({s[i].tolist()}, {s[j].tolist()})")
    if env is not None and np.shape(env.obstacles)[0]:
        clear = np.hypot(*(s[:, None] - np.asarray(env.obstacles, float)[None]).transpose(2, 0, 1))
        clear = clear - np.asarray(env.obstacle_radius, float)[None] - r[:, None]
        if env.obstacle_mask is not None:
            clear = np.where(np.asarray(env.obstacle_mask)[None], clear, np.inf)
        if np.any(clear <= 0):
            i, k = np.unravel_index(int(np.argmin(clear)), clear.shape)
            raise ValueError(f"make_team: robot {i} starts inside obstacle {k} ({s[i].tolist()})")
    return Team(jnp.asarray(s, dtype), jnp.asarray(g, dtype), jnp.asarray(r, dtype))


def _world_of(env_t: Env, team: Team, positions: Array, r: Array, reach: Array) -> Env:
    """The static world robot ``r`` sees: ``env_t``'s discs grown by its own radius (its centre keeps off
    them as a point robot's keeps off the discs) and the other robots as discs of their radii plus
    ``reach`` (the robot's and the other's moves in one step: 2 c), not plus its own radius as well: on 16
    training worlds per family (seed 2026) adding it reached 12-13 of 16 8-robot swaps against 15, and
    0 of 16 corridor passes either way. Its robot radius is -inf: the one-robot clearance test is off, the
    team's swept test (true radii) decides."""
    n = env_t.obstacles.shape[0]
    radius = jnp.broadcast_to(jnp.asarray(env_t.obstacle_radius, positions.dtype), (n,)) + team.radii[r]
    mask = jnp.ones((n,), bool) if env_t.obstacle_mask is None else env_t.obstacle_mask
    others = jnp.arange(positions.shape[0], dtype=jnp.int32) != r
    return Env(
        goal=team.goals[r],
        obstacles=jnp.concatenate([jnp.asarray(env_t.obstacles, positions.dtype), positions]),
        obstacle_radius=jnp.concatenate([radius, team.radii + reach]),
        robot_radius=jnp.asarray(-jnp.inf, positions.dtype),
        obstacle_mask=jnp.concatenate([mask, others]),
    )


def _pair_gaps(p0: Array, p1: Array, radii: Array) -> Array:
    """(R, R) least surface gap of every two robots over their moves p0 -> p1 (inf on the diagonal)."""
    a = p0[:, None] - p0[None]
    d = (p1 - p0)[:, None] - (p1 - p0)[None]
    gap = pot.least_norm(a[..., 0], a[..., 1], d[..., 0], d[..., 1]) - radii[:, None] - radii[None]
    return jnp.where(jnp.eye(p0.shape[0], dtype=bool), jnp.inf, gap)


class _TeamState(NamedTuple):
    robots: State  # leaves (R, ...)
    steps: Array  # () int32
    status: Array  # () int32
    anchor: Array  # (R, 2) positions at the last deadlock check
    min_sep: Array  # ()
    traj: Array  # (max_steps + 1, R, 2) or (0, R, 2)


def plan_team(team: Team, params: Params, env: Env, options: Options = Options(), reach=None) -> TeamResult:
    """Plans a team in ``env`` (static or moving discs, :func:`~iapf_jax.layout.make_env`); one gain set
    ``params`` for every robot. ``options.record`` keeps the positions; the robots' own ``max_steps``,
    trap window and method are ``options``'. ``reach``: how much larger than its radius a robot looks to
    the others (None: 2 c, its move and theirs in one step). Compiled per (R, N, dtype, options); ``vmap``
    it over teams.
    """
    if not isinstance(team, Team):
        raise ValueError(f"plan_team: team must be a Team (make_team), got {type(team).__name__}")
    if pot.get_method(options.method).approach:
        raise ValueError(
            f"plan_team: method {options.method!r} is velocity-aware; a robot's world here is static at each "
            "step (plan teams with iapf or iapf_plus)"
        )
    check_params(params)
    check_env(env)
    as_start(team.starts[0])
    return _plan_team(team, params, env, options, 2.0 * params.c if reach is None else reach)


def team_axes(team: Team) -> Team:
    """``vmap`` in_axes of a batch of teams: 0 for a per-run field ((B, R, 2) starts or goals, (B, R)
    radii), None for a shared one."""
    return Team._make(0 if jnp.ndim(x) > k else None for x, k in zip(team, (2, 2, 1)))


def cast_team(team: Team, params: Params, env: Env, reach) -> tuple[Team, Params, Env, Array]:
    """The team's inputs in its starts' float dtype (the env's mask and counts as they are)."""
    dtype = team.starts.dtype
    params = Params(*(jnp.asarray(x, dtype) for x in params))
    env = jax.tree.map(
        lambda x: jnp.asarray(x, dtype) if jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating) else x, env
    )
    team = Team(*(jnp.asarray(x, dtype) for x in team))
    return team, params, env, jnp.asarray(reach, dtype)


class TeamStepper(NamedTuple):
    """The functions of one team run (:func:`team_stepper`), as :class:`~iapf_jax.planner.Stepper` is one
    robot's.

    Attributes:
      init: ``() -> state``, the state before the first step.
      step: ``state -> state``, one team step (every robot at once); a stopped team passes through.
      finish: ``state -> TeamResult``.
    """

    init: Callable[[], _TeamState]
    step: Callable[[_TeamState], _TeamState]
    finish: Callable[[_TeamState], TeamResult]


def team_stepper(team: Team, params: Params, env: Env, options: Options, reach) -> TeamStepper:
    """The :class:`TeamStepper` of one team (inputs of one dtype: :func:`cast_team`); ``plan_team`` runs
    it in a ``while_loop``, the lane pool (``plan_batch`` of a batch of teams) a segment at a time."""
    return _team_fns(team, params, env, options, reach)[0]


def _team_fns(team: Team, params: Params, env: Env, options: Options, reach):
    """(the :class:`TeamStepper`, its step without the select that passes a stopped team through)."""
    dtype = team.starts.dtype
    n_robots = team.starts.shape[0]
    robot_opts = dataclasses.replace(options, record=False, obstacle_loop="vectorized")
    dt = (jnp.asarray(1.0, dtype) if env.dt is None else env.dt) if env.moving else None
    window_dist = options.trap_ratio * options.trap_window * params.c
    ids = jnp.arange(n_robots, dtype=jnp.int32)
    n_traj = options.max_steps + 1 if options.record else 0

    def world_at(steps):
        return pot.at_time(env, steps.astype(dtype) * dt) if env.moving else env

    def stepper_of(env_t, positions, r):
        return make_stepper(params, _world_of(env_t, team, positions, r, reach), robot_opts)

    env0 = world_at(jnp.zeros((), jnp.int32))

    def init() -> _TeamState:
        robots0 = jax.vmap(lambda s, r: stepper_of(env0, team.starts, r).init(s))(team.starts, ids)
        return _TeamState(
            robots=robots0,
            steps=jnp.zeros((), jnp.int32),
            status=jnp.asarray(Status.RUNNING, jnp.int32),
            anchor=team.starts,
            min_sep=jnp.min(_pair_gaps(team.starts, team.starts, team.radii)),
            traj=jnp.zeros((n_traj, n_robots, 2), dtype).at[:1].set(team.starts[None])
            if n_traj
            else jnp.zeros((0, n_robots, 2), dtype),
        )

    def body(ts: _TeamState) -> _TeamState:
        p0 = jnp.stack([ts.robots.x, ts.robots.y], axis=-1)
        env_t = world_at(ts.steps)

        def one(st, r):
            stp = stepper_of(env_t, p0, r)
            return stp.move(stp.reforce(st))

        robots = jax.vmap(one)(ts.robots, ids)
        p1 = jnp.stack([robots.x, robots.y], axis=-1)

        def disc_gaps(q1):  # every move against the discs' own moves over the step
            if not (env.moving or env.obstacles.shape[0]):
                return jnp.full((n_robots,), jnp.inf, dtype)
            step = dt if dt is not None else jnp.zeros((), dtype)  # a static world: the discs stay at t = 0
            t0, t1 = ts.steps.astype(dtype) * step, (ts.steps + 1).astype(dtype) * step
            return jax.vmap(lambda a, b, rad: pot.swept_clearance(a[0], a[1], b[0], b[1], env, t0, t1) - rad)(
                p0, q1, team.radii
            )

        # a fixed-length step cannot slow down: a robot whose move would touch another robot's move or a
        # disc waits this step instead (its state as it was), once; the moves are then checked again, and
        # a contact left is one (a disc may still come at a robot that waits)
        wait = (jnp.min(_pair_gaps(p0, p1, team.radii), axis=1) <= 0) | (disc_gaps(p1) <= 0)
        robots = jax.tree.map(
            lambda new, old: jnp.where(wait.reshape((-1,) + (1,) * (new.ndim - 1)), old, new), robots, ts.robots
        )
        p1 = jnp.stack([robots.x, robots.y], axis=-1)
        gaps = _pair_gaps(p0, p1, team.radii)
        robot_gap = jnp.min(gaps, axis=1)
        disc_gap = disc_gaps(p1)
        hit = (robot_gap <= 0) | (disc_gap <= 0)
        status = jnp.where(hit, jnp.int32(Status.COLLIDED), robots.status)
        min_clear = jnp.minimum(robots.min_clear, jnp.minimum(robot_gap, disc_gap))
        robots = robots._replace(status=status, min_clear=min_clear)
        steps = ts.steps + 1
        check = steps % options.trap_window == 0
        running = status == Status.RUNNING
        far = pot.norm2(p1[:, 0] - ts.anchor[:, 0], p1[:, 1] - ts.anchor[:, 1]) >= window_dist
        deadlock = check & jnp.any(running) & ~jnp.any(running & far)
        team_status = jnp.int32(Status.RUNNING)
        stopped = ~jnp.any(running)
        trapped = jnp.any(status == Status.TRAPPED)
        for cond, code in (
            (steps >= options.max_steps, Status.MAX_STEPS),
            (stopped, jnp.where(trapped, jnp.int32(Status.TRAPPED), jnp.int32(Status.MAX_STEPS))),
            (deadlock, Status.TRAPPED),
            (jnp.all(status == Status.REACHED), Status.REACHED),
            (jnp.any(status == Status.COLLIDED), Status.COLLIDED),
            (jnp.any(status == Status.INVALID), Status.INVALID),
        ):
            team_status = jnp.where(cond, jnp.asarray(code, jnp.int32), team_status)
        traj = ts.traj
        if n_traj:
            traj = traj.at[steps].set(p1)
        return _TeamState(
            robots=robots,
            steps=steps,
            status=team_status,
            anchor=jnp.where(check, p1, ts.anchor),
            min_sep=jnp.minimum(ts.min_sep, jnp.min(gaps)),
            traj=traj,
        )

    def step(ts: _TeamState) -> _TeamState:
        new = body(ts)
        go = ts.status == Status.RUNNING
        return jax.tree.map(lambda a, b: jnp.where(go, a, b), new, ts)

    def finish(out: _TeamState) -> TeamResult:
        res = jax.vmap(lambda st, r: stepper_of(env0, team.starts, r).finish(st))(out.robots, ids)
        traj = None
        if n_traj:
            idx = jnp.arange(n_traj, dtype=jnp.int32)[:, None, None]
            last = jnp.stack([out.robots.x, out.robots.y], axis=-1)
            traj = jnp.where(idx <= out.steps, out.traj, last[None])
        return TeamResult(status=out.status, robots=res, steps=out.steps, min_separation=out.min_sep, trajectory=traj)

    # the while loop (plan_team) runs ``body`` only while the team runs: ``step``'s select is the pool's
    return TeamStepper(init=init, step=step, finish=finish), body


@functools.partial(jax.jit, static_argnames="options")
def _plan_team(team: Team, params: Params, env: Env, options: Options, reach) -> TeamResult:
    team, params, env, reach = cast_team(team, params, env, reach)
    stp, body = _team_fns(team, params, env, options, reach)
    out = jax.lax.while_loop(lambda ts: ts.status == Status.RUNNING, body, stp.init())
    return stp.finish(out)
