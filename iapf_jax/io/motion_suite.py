"""A suite of moving and team worlds (:mod:`iapf_jax.motion_worlds`) on disk, laid out as a static suite
(:mod:`iapf_jax.io.suite`): ``DIR/index.parquet`` and ``DIR/worlds/<name>.toml``.

Each config is what ``iapf run`` reads (``[[env.moving]]`` discs, ``[[robots]]`` for a team) with a
``[world]`` table: family, seed, index, robots, and per robot the straight-line length and time bounds
(``straight``, ``time_lower``, lists). The index has one row per world (:data:`MOTION_INDEX_COLUMNS`).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from ..motion_worlds import DT, SPEED, MovingWorld
from ..team import Team, TeamProblem
from ..types import Env, Params, Problem
from .config import ConfigError, dump_config, load_team_or_config
from .suite import WORLDS, index_path, write_folder
from .tables import read_table

__all__ = [
    "MOTION_INDEX_COLUMNS",
    "host_problem",
    "motion_params",
    "motion_world_toml",
    "read_motion_suite",
    "write_motion_suite",
]

MOTION_INDEX_COLUMNS = (
    "name", "family", "seed", "index", "file", "team", "robots", "n_obstacles", "n_moving",
    "straight_max", "straight_sum", "time_lower",
)  # fmt: skip


def motion_params() -> tuple[Params, int]:
    """The gains and step limit written into every moving config: ``Params()`` with ``c = SPEED * DT`` and
    ``tol = c / 2``, 1,500 steps."""
    c = SPEED * DT
    return Params(c=c, tol=c / 2), 1500


def _floats(x) -> str:
    return "[" + ", ".join(repr(float(v)) for v in np.asarray(x, float).reshape(-1)) + "]"


def f64(x) -> Any:
    # NumPy float64 leaves (or None; the Env annotations say jax.Array)
    return None if x is None else np.asarray(x, np.float64)


def host_problem(world: MovingWorld, params: Params, max_steps: int) -> Problem | TeamProblem:
    """``world.problem`` with float64 NumPy leaves (exact whatever JAX's x64 setting), for writing."""
    moving = world.velocity is not None or world.times is not None
    env = Env(
        goal=f64(world.goals[0]),
        obstacles=f64(world.obstacles[:, :2]),
        obstacle_radius=f64(world.obstacles[:, 2]),
        robot_radius=f64(0.0 if world.team else world.radii[0]),
        velocity=f64(world.velocity),
        times=f64(world.times),
        waypoints=f64(world.waypoints),
        dt=f64(DT) if moving else None,
    )
    if world.team:
        return TeamProblem(
            Team(f64(world.starts), f64(world.goals), f64(world.radii)), params, env, world.name, max_steps
        )
    return Problem(start=f64(world.starts[0]), params=params, env=env, name=world.name, max_steps=max_steps)


def motion_world_toml(world: MovingWorld, params: Params, max_steps: int) -> str:
    """The config text of ``world`` with its ``[world]`` table."""
    text = dump_config(host_problem(world, params, max_steps))
    meta = [
        "[world]",
        f'family = "{world.family}"',
        f"seed = {world.seed}",
        f"index = {world.index}",
        f"robots = {len(world.starts)}",
        f"straight = {_floats(world.straight)}",
        f"time_lower = {_floats(world.time_lower)}",
    ]
    return text + "\n" + "\n".join(meta) + "\n"


def _row(world: MovingWorld, rel: str) -> dict:
    moving = np.zeros(len(world.obstacles), bool)
    if world.velocity is not None:
        moving |= np.any(world.velocity != 0, axis=1)
    if world.waypoints is not None:
        moving |= np.any(world.waypoints != world.waypoints[:, :1], axis=(1, 2))
    return {
        "name": world.name,
        "family": world.family,
        "seed": world.seed,
        "index": world.index,
        "file": rel,
        "team": world.team,
        "robots": len(world.starts),
        "n_obstacles": len(world.obstacles),
        "n_moving": int(moving.sum()),
        "straight_max": float(world.straight.max()),
        "straight_sum": float(world.straight.sum()),
        "time_lower": float(world.time_lower.max()),
    }


def write_motion_suite(
    worlds: Iterable[MovingWorld],
    out,
    fmt: str | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> Path:
    """Writes the suite folder ``out`` (new or empty) whole or not at all; returns the index's path."""
    params, max_steps = motion_params()

    def entries():
        for w in worlds:
            rel = f"{WORLDS}/{w.name}.toml"
            yield rel, motion_world_toml(w, params, max_steps), _row(w, rel)

    return write_folder(out, entries(), MOTION_INDEX_COLUMNS, fmt, progress)


def read_motion_suite(suite, dtype=None) -> tuple[list[Problem | TeamProblem], dict[str, np.ndarray]]:
    """The problems of a moving suite folder (in index order; ``TeamProblem`` for team worlds) and its
    index columns; each config's ``[world]`` bounds are in ``index["straight"]`` (a list per world)."""
    suite = Path(suite)
    table, _ = read_table(index_path(suite))
    cols = {k: np.asarray(table.column(k).to_pylist()) for k in table.column_names}
    if "time_lower" not in cols:
        raise ConfigError(f"{suite}: not a suite of moving worlds (no time_lower column; see read_suite)")
    problems, straight = [], np.empty(len(cols["file"]), object)
    for k, f in enumerate(cols["file"]):
        path = suite / f
        problems.append(load_team_or_config(path, dtype))
        world = tomllib.loads(path.read_text()).get("world", {})
        if "straight" not in world:
            raise ConfigError(f"{path}: world.straight: missing key (not a world of a moving suite)")
        straight[k] = world["straight"]
    cols["straight"] = straight
    return problems, cols
