"""Many teams at once: :func:`~iapf_jax.team.team_stepper` on the lane pool, a team to a lane.

A batch of teams (same robot count R and obstacle count N) over worlds,
starts and gains runs on the engine the one-robot batch runs on
(:func:`~.pool.run_lanes`, sharded over devices by :func:`~.shard.sharded_lanes`):
each lane holds one team and steps all its robots at once; a team that stops
hands its lane to the next. ``engine="vmap"`` is ``jax.vmap(plan_team)``, the
reference (and the one for ``Options.record``). Every team's result is the
one :func:`~iapf_jax.team.plan_team` gives it.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from .. import potentials as pot
from ..layout import check_env, env_axes
from ..loops import no_reverse_mode
from ..programs import stored_jit
from ..team import Team, TeamResult, cast_team, team_axes, team_stepper
from ..types import Engine, Env, Options, Params, Status, check_params, literal_values
from .pool import LaneProgram, auto_segment, checked_valid, run_lanes
from .shard import batch_devices, sharded_lanes

__all__ = ["auto_team_lanes", "plan_team_batch", "team_program"]

# Lanes of a team pool per device: 64. Measured (benchmarks/team_batch.py, docs/dynamic.md "Batches of
# teams"; 1 core, float64): of 16-256 lanes, 64 was the fastest or within noise of it for 8 and 16 robots
# with 0-40 discs, at 64 and at 512 teams.
_TEAM_LANES = 64


def auto_team_lanes(n_robots: int, n_obstacles: int) -> int:
    """The default team-pool width per device for teams of ``n_robots`` among ``n_obstacles`` discs: 64
    (measured; see above)."""
    del n_robots, n_obstacles  # the measured best did not move with them
    return _TEAM_LANES


def team_program(options: Options) -> LaneProgram:
    """One team run as a :class:`~.pool.LaneProgram`; its inputs are ``(team, params, env, reach)``, one
    dtype (:func:`~iapf_jax.team.cast_team`)."""

    def stepper(inp):
        team, p, e, reach = inp
        return team_stepper(team, p, e, options, 2.0 * p.c if reach is None else reach)

    def run(inp, st, length, trace):
        if trace:
            raise ValueError("a team pool keeps no trace (record teams with engine='vmap')")
        return jax.lax.fori_loop(0, length, lambda i, s: stepper(inp).step(s), st), None

    return LaneProgram(init=lambda inp: stepper(inp).init(), run=run, finish=lambda inp, st: stepper(inp).finish(st))


def _batch_size(team: Team, params: Params, env: Env) -> int:
    sizes = {int(jnp.shape(x)[0]) for x, ax in zip(team, team_axes(team)) if ax == 0}
    sizes |= {int(jnp.shape(x)[0]) for x in params if jnp.ndim(x) == 1}
    sizes |= {int(jnp.shape(x)[0]) for x, ax in zip(env, env_axes(env)) if ax == 0 and x is not None}
    if not sizes:
        raise ValueError(
            "plan_batch of teams: nothing is batched (teams (B, R, 2), gains (B,) or worlds); use plan_team"
        )
    if len(sizes) > 1:
        raise ValueError(f"plan_batch of teams: batched inputs disagree on the batch size: {sorted(sizes)}")
    return sizes.pop()


def plan_team_batch(
    teams: Team,
    params: Params,
    env: Env,
    options: Options = Options(),
    *,
    engine: Engine = "pool",
    lanes: int | None = None,
    segment: int | None = None,
    devices=None,
    valid=None,
    reach=None,
) -> TeamResult:
    """Plans B teams at once; team b's result is ``plan_team(teams[b], params[b], env[b], options)``.

    :func:`iapf_jax.batch.plan_batch` with a :class:`~iapf_jax.team.Team` for ``starts`` comes here.

    Args:
      teams: a :class:`~iapf_jax.team.Team` whose fields are shared ((R, 2), (R, 2), (R,)) or one per
        team ((B, R, 2), (B, R, 2), (B, R)).
      params: :class:`Params` of scalars (shared) or (B,) leaves.
      env: one world, or one per team (:func:`~iapf_jax.layout.stack_envs`, obstacles (B, N, 2)).
      options: static :class:`Options`; ``options.record`` (trajectories) runs ``engine="vmap"``.
      engine: ``"pool"`` (a team to a lane of the refilled pool; sharded over devices) or ``"vmap"``.
      lanes: teams per device in the pool (None: :func:`auto_team_lanes`); segment: steps between
        refills (None: as the one-robot pool); devices: as :func:`~iapf_jax.batch.plan_batch`.
      valid: the first ``valid`` teams are real, the rest padding (status RUNNING, 0 steps; the pool
        never starts them).
      reach: as :func:`~iapf_jax.team.plan_team` (one for all; None: 2 c of each team's gains).

    Returns:
      a :class:`~iapf_jax.team.TeamResult` with a leading axis B (``robots`` leaves (B, R, ...)).
    """
    if not isinstance(teams, Team):
        raise ValueError(f"plan_team_batch: teams must be a Team (make_team), got {type(teams).__name__}")
    if engine not in literal_values(Engine):
        raise ValueError(f"engine must be one of {'|'.join(literal_values(Engine))}, got {engine!r}")
    if pot.get_method(options.method).approach:
        raise ValueError(
            f"plan_batch of teams: method {options.method!r} is velocity-aware; a robot's world here is static "
            "at each step (plan teams with iapf or iapf_plus)"
        )
    r_shape = jnp.shape(teams.starts)
    if len(r_shape) not in (2, 3) or r_shape[-1] != 2 or jnp.shape(teams.goals) != r_shape:
        raise ValueError(f"plan_batch of teams: starts and goals must be (R, 2) or (B, R, 2), got {r_shape}")
    b = _batch_size(teams, params, env)
    check_params(params, batch=b)
    check_env(env, batch=b)
    devs = batch_devices(b, devices)
    n_robots, n_obs = int(r_shape[-2]), int(jnp.shape(env.obstacles)[-2])
    lanes = auto_team_lanes(n_robots, n_obs) if lanes is None else int(lanes)
    segment = auto_segment(options.max_steps) if segment is None else int(segment)
    if lanes < 1 or segment < 1:
        raise ValueError("lanes and segment must be positive")
    valid = checked_valid(valid, b)
    if options.record:
        engine = "vmap"
    return _plan_team_batch(teams, params, env, reach, valid, options, engine, lanes, segment, devs, b)


@stored_jit(static_argnums=(5, 6, 7, 8, 9, 10))
def _plan_team_batch(teams, params, env, reach, valid, options, engine, lanes, segment, devs, b):
    dtype = jnp.asarray(teams.starts).dtype
    team_ax = team_axes(teams)
    p_ax = Params._make(0 if jnp.ndim(x) == 1 else None for x in params)
    e_ax = env_axes(env)

    def cast(t, p, e, r):
        return cast_team(t, p, e, 2.0 * jnp.asarray(p.c, dtype) if r is None else r)

    valid = jnp.clip(valid, 0, b)
    if engine == "vmap":

        def one(t, p, e):
            t, p, e, r = cast(t, p, e, reach)
            stp = team_stepper(t, p, e, options, r)
            return stp.finish(jax.lax.while_loop(lambda s: s.status == Status.RUNNING, stp.step, stp.init()))

        res = jax.vmap(one, in_axes=(team_ax, p_ax, e_ax))(teams, params, env)
        return _unstarted(res, valid)
    # one dtype before the lanes: the per-lane cast is then a no-op
    teams, params, env, _ = cast_team(teams, params, env, 0.0)
    r = None if reach is None else jnp.asarray(reach, dtype)
    program = team_program(dataclasses.replace(options, record=False))
    inputs, axes = (teams, params, env, r), (team_ax, p_ax, e_ax, None)
    if len(devs) == 1:
        res, _, _, _ = run_lanes(program, inputs, axes, valid, options.max_steps, lanes, segment)
    else:
        res, _, _, _ = sharded_lanes(program, inputs, axes, valid, options.max_steps, lanes, segment, devs)
    return no_reverse_mode(_unstarted(res, valid))


def _unstarted(res: TeamResult, valid) -> TeamResult:
    """Teams from ``valid`` on, as padding: status RUNNING and 0 steps, whatever the engine left there."""
    pad = jnp.arange(res.status.shape[0], dtype=jnp.int32) >= valid
    return res._replace(
        status=jnp.where(pad, jnp.int32(Status.RUNNING), res.status), steps=jnp.where(pad, 0, res.steps)
    )
