"""A suite of generated worlds on disk: one TOML config per world plus an index table.

Layout of a suite folder::

    DIR/index.parquet          one row per world (see INDEX_COLUMNS)
    DIR/worlds/<name>.toml     the config ``iapf run`` reads, with a [world] table

The ``[world]`` table of a config holds what the planner does not read: the
family, the seed and index it was drawn from and the shortest-path bounds
(:mod:`iapf_jax.shortest`). A suite folder is written whole or not at all: it is
built in a temporary folder beside ``DIR`` and renamed onto it.
"""

from __future__ import annotations

import glob
import math
import os
import shutil
import time
import tomllib
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np

from ..shortest import DEFAULT_SIDES, ShortestPath, shortest_path
from ..types import Env, Params, Problem
from ..worlds import FIELD, World
from .atomic import process_alive
from .config import ConfigError, config_dir, dump_config, load_config
from .tables import read_table, write_table

__all__ = [
    "INDEX_COLUMNS",
    "INDEX_STEM",
    "WORLDS",
    "default_problem_settings",
    "index_path",
    "index_row",
    "load_world",
    "read_suite",
    "remove_stale_folders",
    "world_problem",
    "world_toml",
    "write_folder",
    "write_suite",
]

WORLDS = "worlds"
INDEX_STEM = "index"
# The columns of the index table, in order.
INDEX_COLUMNS = (
    "name", "family", "seed", "index", "file", "n_obstacles", "robot_radius", "density",
    "start_x", "start_y", "goal_x", "goal_y", "straight", "shortest_lower", "shortest_upper", "feasible",
)  # fmt: skip


def default_problem_settings() -> tuple[Params, int]:
    """The gains and step limit written into every suite config: the paper's E6 (``configs/paper/e6.toml``)."""
    path = config_dir("paper") / "e6.toml"
    load_config(path)  # validated
    raw = dict(tomllib.loads(path.read_text())["params"])
    max_steps = int(raw.pop("max_steps"))
    return Params(**{k: float(v) for k, v in raw.items()}), max_steps


def _f64(x) -> Any:
    # NumPy float64 leaves (exact whatever JAX's x64 setting; the Env annotations say jax.Array)
    return np.asarray(x, np.float64)


def world_problem(world: World, params: Params, max_steps: int) -> Problem:
    """A :class:`Problem` of ``world`` (float64 NumPy leaves) with ``params``."""
    return Problem(
        start=np.asarray(world.start, float),
        params=params,
        env=Env(
            goal=_f64(world.goal),
            obstacles=_f64(world.obstacles[:, :2]),
            obstacle_radius=_f64(world.obstacles[:, 2]),
            robot_radius=_f64(world.robot_radius),
        ),
        name=world.name,
        max_steps=max_steps,
    )


def world_toml(world: World, params: Params, max_steps: int, shortest: ShortestPath | None, sides: int) -> str:
    """The config text of ``world`` (``iapf run`` reads it), with its ``[world]`` table."""
    text = dump_config(world_problem(world, params, max_steps))
    meta = [
        "[world]",
        f'family = "{world.family}"',
        f"seed = {world.seed}",
        f"index = {world.index}",
    ]
    if world.field != FIELD:  # a field of another size (the `scaled` family); 10 when absent
        meta.append(f"field = {_toml_float(world.field)}")
    if shortest is not None:
        meta += [
            f"shortest_lower = {_toml_float(shortest.lower)}",
            f"shortest_upper = {_toml_float(shortest.upper)}",
            f'feasible = "{shortest.feasible}"',
            f"polygon_sides = {sides}",
        ]
    return text + "\n" + "\n".join(meta) + "\n"


def _toml_float(x: float) -> str:
    return repr(float(x)) if math.isfinite(x) else "inf"


def load_world(path) -> tuple[World, dict]:
    """The :class:`World` of a suite config and its ``[world]`` table (family, seed, bounds, ...)."""
    path = Path(path)
    load_config(path)  # validates everything the planner reads; the values below are the file's, in float64
    data = tomllib.loads(path.read_text())
    env = data["env"]
    meta = dict(data.get("world", {}))
    for key in ("family", "seed", "index"):
        if key not in meta:
            raise ConfigError(f"{path}: world.{key}: missing key (not a suite world)")
    obstacles = np.array([list(o) + [0.0] * (3 - len(o)) for o in env["obstacles"]], float).reshape(-1, 3)
    world = World(
        name=path.stem,
        family=str(meta["family"]),
        seed=int(meta["seed"]),
        index=int(meta["index"]),
        start=np.asarray(env["start"], float),
        goal=np.asarray(env["goal"], float),
        obstacles=obstacles,
        robot_radius=float(env.get("robot_radius", 0.0)),
        field=float(meta.get("field", FIELD)),
    )
    return world, meta


def index_row(world: World, file: str, shortest: ShortestPath | None) -> dict:
    """The index-table row of one world."""
    nan = float("nan")
    return {
        "name": world.name,
        "family": world.family,
        "seed": world.seed,
        "index": world.index,
        "file": file,
        "n_obstacles": len(world.obstacles),
        "robot_radius": world.robot_radius,
        "density": world.density,
        "start_x": float(world.start[0]),
        "start_y": float(world.start[1]),
        "goal_x": float(world.goal[0]),
        "goal_y": float(world.goal[1]),
        "straight": float(np.hypot(*(world.goal - world.start))),
        "shortest_lower": shortest.lower if shortest else nan,
        "shortest_upper": shortest.upper if shortest else nan,
        "feasible": shortest.feasible if shortest else "not computed",
    }


def write_suite(
    worlds: Iterable[World],
    out,
    shortest: bool = True,
    sides: int = DEFAULT_SIDES,
    fmt: str | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> Path:
    """Writes a suite folder ``out`` (must not exist, or be empty); returns the index table's path.

    Args:
      worlds: the worlds (:func:`iapf_jax.worlds.generate`).
      out: the suite folder.
      shortest: compute the shortest-path bounds (needs the geometry extra).
      sides: polygon sides of the bounds.
      fmt: index format (``"parquet"`` or ``"csv"``; default parquet).
      progress: called as ``progress(worlds_done, seconds)`` after each world.
    """
    params, max_steps = default_problem_settings()

    def entries():
        for world in worlds:
            sp = (
                shortest_path(world.start, world.goal, world.obstacles, world.robot_radius, sides) if shortest else None
            )
            rel = f"{WORLDS}/{world.name}.toml"
            yield rel, world_toml(world, params, max_steps, sp, sides), index_row(world, rel, sp)

    return write_folder(out, entries(), INDEX_COLUMNS, fmt, progress)


def write_folder(
    out,
    entries: Iterable[tuple[str, str, dict]],
    columns,
    fmt: str | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> Path:
    """Writes a suite folder ``out`` (new or empty) whole or not at all: each entry's text at its relative
    path and its row in the index table (``columns``, in order); returns the index table's path."""
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise FileExistsError(f"{out}: exists and is not an empty folder (pick a new --out)")
    ext = ".csv" if fmt == "csv" else ".parquet"
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    remove_stale_folders(out)
    (tmp / WORLDS).mkdir(parents=True)
    t0 = time.perf_counter()
    try:
        rows = []
        for k, (rel, text, row) in enumerate(entries):
            (tmp / rel).write_text(text)
            rows.append(row)
            if progress:
                progress(k + 1, time.perf_counter() - t0)
        if not rows:
            raise ValueError("no worlds to write")
        write_table({c: np.array([r[c] for r in rows]) for c in columns}, tmp / f"{INDEX_STEM}{ext}", fmt)
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    except OSError as err:  # a full disk or a lost folder: say where (the write itself names no file)
        if err.filename:
            raise
        raise OSError(err.errno or 0, f"{err.strerror or err} (writing the suite; nothing kept)", str(out)) from err
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out / f"{INDEX_STEM}{ext}"


def remove_stale_folders(out) -> list[Path]:
    """Removes the temporary folders ``.<out>.tmp-PID`` beside ``out`` that a killed run left (its process is
    gone: Ctrl-C and SIGTERM end the command at once); returns them. A live process's folder is kept."""
    out = Path(out)
    removed = []
    for tmp in out.parent.glob(f".{glob.escape(out.name)}.tmp-*"):
        pid = tmp.name.rpartition("-")[2]
        if not pid.isdigit() or process_alive(int(pid)):
            continue
        shutil.rmtree(tmp, ignore_errors=True)
        removed.append(tmp)
    return removed


def index_path(suite) -> Path:
    """The index table of a suite folder (``index.parquet`` or ``index.csv``)."""
    suite = Path(suite)
    for ext in (".parquet", ".csv"):
        p = suite / f"{INDEX_STEM}{ext}"
        if p.is_file():
            return p
    raise ConfigError(f"{suite}: no index.parquet or index.csv (not a suite folder; see `iapf suite generate`)")


def read_suite(suite) -> tuple[list[World], dict[str, np.ndarray]]:
    """The worlds of a suite folder (in index order) and its index columns."""
    suite = Path(suite)
    path = index_path(suite)
    table, _ = read_table(path)
    cols = {k: np.asarray(table.column(k).to_pylist()) for k in table.column_names}
    worlds = [load_world(suite / f)[0] for f in cols["file"]]
    return worlds, cols
