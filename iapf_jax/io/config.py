"""TOML configs in, validated ``Problem`` out; every error is one clear line.

The format (``configs/paper/e1.toml`` is an example)::

    [env]
    start = [0.0, 5.0]
    goal = [10.0, 5.0]
    obstacles = [[5.0, 5.0]]   # each [x, y] or [x, y, radius]
    # robot_radius = 0.0

    [params]
    xi = 0.15
    eta = 2.0
    r = 4.0
    m = 0.1
    n_aux = 3.0
    n_adapt = 1.0      # optional, default 1
    c = 0.01
    tol = 0.01
    max_steps = 5000

    [[env.moving]]     # optional, any number: a moving disc (docs/dynamic.md)
    position = [5.0, 0.0]
    radius = 0.5
    velocity = [0.0, 0.1]   # or times = [...] and waypoints = [[x, y], ...]

    [params]           # with moving discs: dt = 1.0, the time of one step

    [[robots]]         # optional, instead of env.start and env.goal: a team
    start = [0.0, 4.0] # (one table per robot; io.config.load_team_or_config,
    goal = [10.0, 6.0] #  iapf run; docs/dynamic.md)
    radius = 0.2

    [world]            # optional, not read by the planner: what a generated
    family = "u_trap"  # world was drawn from and its shortest path
                       # (see iapf_jax.io.suite)
"""

from __future__ import annotations

import importlib.resources
import math
import tomllib
from pathlib import Path
from typing import Any, Mapping

import jax.numpy as jnp
import numpy as np

from ..layout import make_env
from ..paper import PAPER_TABLE3
from ..team import TeamProblem, make_team
from ..types import GAINS, MAX_STEPS_LIMIT, POSITIVE, Env, Params, Problem, param_bound_error, precision_error

__all__ = [
    "BEST_DEFAULTS",
    "ConfigError",
    "check_goal",
    "check_start",
    "config_dir",
    "config_dir_default",
    "dump_config",
    "given_gains",
    "load_config",
    "load_paper_problems",
    "load_team_or_config",
    "problem_from_dict",
    "team_or_problem_from_dict",
]


class ConfigError(ValueError):
    """A config is unreadable or invalid; ``str(err)`` is one line naming file and key."""


_ENV_REQUIRED = ("start", "goal", "obstacles")
_ENV_OPTIONAL = ("robot_radius", "moving")
_PARAMS_REQUIRED = ("xi", "eta", "r", "m", "n_aux", "c", "tol", "max_steps")
_PARAMS_OPTIONAL = {"n_adapt": 1.0}
# [params] keys that are not gains: the time step of moving discs (docs/dynamic.md)
_PARAMS_WORLD = ("dt",)
_MOVING_KEYS = ("position", "radius", "velocity", "times", "waypoints")
_ROBOT_KEYS = ("start", "goal", "radius")


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else f"{text[:20]}...{text[-8:]} ({len(text)} characters)"


def _number(src: str, key: str, value: Any, dtype=np.float64) -> float:
    """``value`` as a float that is finite in ``dtype`` (the run's precision), else ConfigError."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{src}: {key}: expected a number, got {type(value).__name__} {_short(value)}")
    try:
        v = float(value)
    except OverflowError:
        raise ConfigError(f"{src}: {key}: too large for a float: {_short(value)}") from None
    if not math.isfinite(v):
        raise ConfigError(f"{src}: {key}: must be finite, got {value!r}")
    why = precision_error(v, dtype)
    if why:
        raise ConfigError(f"{src}: {key}: {why}")
    return v


def _vector(src: str, key: str, value: Any, sizes: tuple[int, ...], dtype=np.float64) -> list[float]:
    if not isinstance(value, list) or len(value) not in sizes:
        want = " or ".join(str(s) for s in sizes)
        raise ConfigError(f"{src}: {key}: expected a list of {want} numbers, got {_short(value)}")
    return [_number(src, f"{key}[{i}]", v, dtype) for i, v in enumerate(value)]


def _check_keys(src: str, table: str, got: Mapping, required, optional) -> None:
    def where(k):
        return f"{table}.{k}" if table else k

    for k in got:
        if k not in required and k not in optional:
            allowed = ", ".join(list(required) + list(optional))
            raise ConfigError(f"{src}: {where(k)}: unknown key (allowed: {allowed})")
    for k in required:
        if k not in got:
            raise ConfigError(f"{src}: {where(k)}: missing key")


def _obstacle_containing(point, env: Env) -> tuple[int, list[float]] | None:
    """(index, [x, y] or [x, y, r]) of an obstacle that ``point`` (x, y) is on or inside, robot radius included."""
    centres = np.asarray(env.obstacles, float).reshape(-1, 2)
    if not len(centres):
        return None
    radii = np.asarray(env.obstacle_radius, float)
    clear = np.hypot(*(np.asarray(point, float) - centres).T) - radii - float(env.robot_radius)
    i = int(np.argmin(clear))
    if clear[i] > 0:
        return None
    return i, centres[i].tolist() + ([float(radii[i])] if radii[i] else [])


def check_start(start, env: Env, source: str, key: str = "env.start") -> None:
    """Raises ConfigError if ``start`` (x, y) equals the goal or lies inside an obstacle."""
    start = [float(v) for v in start]
    goal = np.asarray(env.goal, float)
    if start == goal.tolist():
        raise ConfigError(f"{source}: {key}: equals env.goal {goal.tolist()}")
    hit = _obstacle_containing(start, env)
    if hit:
        raise ConfigError(f"{source}: {key}: {start} is inside obstacle {hit[0]} ({hit[1]})")


def check_goal(env: Env, source: str, key: str = "env.goal") -> None:
    """Raises ConfigError if the goal lies on or inside an obstacle (no run could reach it without colliding)."""
    goal = np.asarray(env.goal, float).tolist()
    hit = _obstacle_containing(goal, env)
    if hit:
        raise ConfigError(f"{source}: {key}: {goal} is inside obstacle {hit[0]} ({hit[1]})")


# What a config for ``--planner best`` (the portfolio: its own gains) may leave out: the whole [params]
# table, or any key of it (these defaults then).
BEST_DEFAULTS = {"c": 0.01, "tol": 0.01, "max_steps": 5000}


def problem_from_dict(data: Mapping, source: str = "<config>", dtype=None, gains: bool = True) -> Problem:
    """Validates a parsed config (the TOML's dict) and builds a :class:`Problem`.

    Args:
      data: mapping with tables ``env`` and ``params``.
      source: name used in error messages (usually the file path).
      dtype: float dtype of the arrays (default: JAX's default float).
      gains: whether the config must give its gains; False (a config for the gain portfolio,
        ``--planner best``): ``[params]`` and each of its keys may be left out (``Params()``'s gains
        and :data:`BEST_DEFAULTS` then).

    Raises:
      ConfigError: with a one-line message naming ``source`` and the key (a team config, with
        ``[[robots]]`` tables, is one: :func:`team_or_problem_from_dict` reads those).
    """
    out = team_or_problem_from_dict(data, source, dtype, gains, team=False)
    assert isinstance(out, Problem)
    return out


def team_or_problem_from_dict(
    data: Mapping, source: str = "<config>", dtype=None, gains: bool = True, team: bool = True
) -> Problem | TeamProblem:
    """:func:`problem_from_dict`, and a :class:`~iapf_jax.team.TeamProblem` for a config with
    ``[[robots]]`` tables (each ``start``, ``goal``, ``radius``; no ``env.start``/``env.goal`` then) when
    ``team``. ConfigError as there: no robots, a robot inside a disc or another robot at the start, goals
    inside discs or each other.
    """
    src = source
    dtype = np.dtype(dtype or jnp.zeros(()).dtype)
    if not isinstance(data, Mapping):
        raise ConfigError(f"{src}: expected a table with [env] and [params]")
    top = ("world", "robots") if gains else ("world", "params", "robots")
    _check_keys(src, "", data, ("env", "params") if gains else ("env",), top)
    env_t, par_t = data["env"], data.get("params", {})
    for name, t in (("env", env_t), ("params", par_t), ("world", data.get("world", {}))):
        if not isinstance(t, Mapping):
            raise ConfigError(f"{src}: {name}: expected a table, got {type(t).__name__}")
    if "robots" in data:
        if not team:
            raise ConfigError(
                f"{src}: robots: a team of robots ([[robots]] tables), which this command does not plan "
                "(teams: `iapf run` with the paper's planner, or io.config.load_team_or_config)"
            )
        for k in ("start", "goal", "robot_radius"):
            if k in env_t:
                raise ConfigError(
                    f"{src}: env.{k}: a team config gives each robot's start, goal and radius in [[robots]]"
                )
        _check_keys(src, "env", env_t, ("obstacles",), ("moving",))
    else:
        _check_keys(src, "env", env_t, _ENV_REQUIRED, _ENV_OPTIONAL)
    if gains:
        _check_keys(src, "params", par_t, _PARAMS_REQUIRED, tuple(_PARAMS_OPTIONAL) + _PARAMS_WORLD)
    else:
        _check_keys(src, "params", par_t, (), _PARAMS_REQUIRED + tuple(_PARAMS_OPTIONAL) + _PARAMS_WORLD)
        par_t = {**Params()._asdict(), **BEST_DEFAULTS, **par_t}
    par_t = dict(par_t)
    dt = par_t.pop("dt", None)
    if dt is not None and "moving" not in env_t:
        raise ConfigError(f"{src}: params.dt: the time step of moving discs; this world has no [[env.moving]]")

    robots = _robots(src, data["robots"], dtype) if "robots" in data else None
    start = robots[0][0] if robots else _vector(src, "env.start", env_t["start"], (2,), dtype)
    goal = robots[0][1] if robots else _vector(src, "env.goal", env_t["goal"], (2,), dtype)
    obs_raw = env_t["obstacles"]
    if not isinstance(obs_raw, list):
        raise ConfigError(f"{src}: env.obstacles: expected a list of [x, y] or [x, y, radius], got {obs_raw!r}")
    obstacles = [_vector(src, f"env.obstacles[{i}]", o, (2, 3), dtype) for i, o in enumerate(obs_raw)]
    centres = np.array([o[:2] for o in obstacles], float).reshape(-1, 2)
    radii = np.array([o[2] if len(o) == 3 else 0.0 for o in obstacles], float)
    for i, rad in enumerate(radii):
        if rad < 0:
            raise ConfigError(f"{src}: env.obstacles[{i}]: radius must be >= 0, got {rad}")
    robot_radius = 0.0 if robots else _number(src, "env.robot_radius", env_t.get("robot_radius", 0.0), dtype)
    if robot_radius < 0:
        raise ConfigError(f"{src}: env.robot_radius: must be >= 0, got {robot_radius}")

    p = {k: par_t.get(k, _PARAMS_OPTIONAL.get(k)) for k in _PARAMS_REQUIRED + tuple(_PARAMS_OPTIONAL)}
    max_steps = p.pop("max_steps")
    if isinstance(max_steps, bool) or not isinstance(max_steps, int):
        raise ConfigError(f"{src}: params.max_steps: expected an integer, got {max_steps!r}")
    if not 0 < max_steps <= MAX_STEPS_LIMIT:
        raise ConfigError(f"{src}: params.max_steps: must be in 1..{MAX_STEPS_LIMIT}, got {_short(max_steps)}")
    vals = {k: _number(src, f"params.{k}", v, dtype) for k, v in p.items()}
    for k in POSITIVE:
        why = precision_error(vals[k], dtype, positive=True)
        if why:
            raise ConfigError(f"{src}: params.{k}: {why}")
    for k in POSITIVE + GAINS:
        why = param_bound_error(k, vals[k])
        if why:
            raise ConfigError(f"{src}: params.{k}: {why.removeprefix(k + ' ')}")

    params = Params(**{k: jnp.asarray(v, dtype) for k, v in vals.items()})
    if "moving" in env_t:
        env = _moving_env(src, env_t["moving"], goal, centres, radii, robot_radius, dt, dtype)
    else:
        env = make_env(goal, centres, radii, robot_radius, dtype=dtype)
    name = Path(source).stem if source != "<config>" else "config"
    if robots:
        return TeamProblem(_team(src, robots, env, dtype), params, env, name, max_steps)
    check_start(start, env, src)
    check_goal(env, src)
    return Problem(start=jnp.asarray(start, dtype), params=params, env=env, name=name, max_steps=max_steps)


def _robots(src, robots, dtype) -> list[tuple[list[float], list[float], float]]:
    """The (start, goal, radius) of each ``[[robots]]`` table, checked one by one."""
    if not isinstance(robots, list) or not all(isinstance(r, Mapping) for r in robots):
        raise ConfigError(f"{src}: robots: expected [[robots]] tables (start, goal, radius), got {_short(robots)}")
    if not robots:
        raise ConfigError(f"{src}: robots: a team needs at least one robot ([[robots]] with start, goal, radius)")
    out = []
    for i, r in enumerate(robots):
        key = f"robots[{i}]"
        _check_keys(src, key, r, _ROBOT_KEYS[:2], _ROBOT_KEYS[2:])
        start = _vector(src, f"{key}.start", r["start"], (2,), dtype)
        goal = _vector(src, f"{key}.goal", r["goal"], (2,), dtype)
        radius = _number(src, f"{key}.radius", r.get("radius", 0.0), dtype)
        if radius < 0:
            raise ConfigError(f"{src}: {key}.radius: must be >= 0, got {radius}")
        if start == goal:
            raise ConfigError(f"{src}: {key}.start: equals its goal {goal}")
        out.append((start, goal, radius))
    return out


def _team(src, robots, env: Env, dtype):
    """The checked :class:`~iapf_jax.team.Team` of ``robots`` in ``env``: no robot inside a disc (at
    t = 0) or another robot at the starts, no goal inside a disc's place at t = 0 or another robot's goal."""
    for i, (start, goal, radius) in enumerate(robots):
        own = env._replace(
            goal=jnp.asarray(goal, env.obstacles.dtype), robot_radius=jnp.asarray(radius, env.obstacles.dtype)
        )
        check_start(start, own, src, f"robots[{i}].start")
        check_goal(own, src, f"robots[{i}].goal")
    for which in (0, 1):
        pts = np.asarray([r[which] for r in robots], float).reshape(-1, 2)
        rad = np.asarray([r[2] for r in robots], float)
        for j in range(1, len(robots)):
            gap = np.hypot(*(pts[:j] - pts[j]).T) - rad[:j] - rad[j]
            if np.any(gap <= 0):
                i = int(np.argmin(gap))
                what = ("start", "starts") if which == 0 else ("goal", "goals")
                raise ConfigError(
                    f"{src}: robots[{j}].{what[0]}: robot {j} and robot {i} overlap at their {what[1]} "
                    f"({pts[j].tolist()} and {pts[i].tolist()}, radii {rad[j]} and {rad[i]})"
                )
    try:
        starts, goals, radii = (np.asarray([r[k] for r in robots], float) for k in range(3))
        return make_team(starts, goals, radii, env=env, dtype=dtype)
    except ValueError as err:
        raise ConfigError(f"{src}: robots: {err}") from None


def _moving_env(src, moving, goal, centres, radii, robot_radius, dt, dtype) -> Env:
    """The Env of a config with ``[[env.moving]]`` discs (after the static ``obstacles``), checked."""
    if not isinstance(moving, list) or not all(isinstance(m, Mapping) for m in moving):
        raise ConfigError(f"{src}: env.moving: expected [[env.moving]] tables, got {_short(moving)}")
    step = 1.0 if dt is None else _number(src, "params.dt", dt, dtype)
    if not step > 0:
        raise ConfigError(f"{src}: params.dt: must be > 0, got {step}")
    n_static = len(centres)
    pos, rad, vel, paths = [], [], [], []
    for i, m in enumerate(moving):
        key = f"env.moving[{i}]"
        _check_keys(src, key, m, ("position",), _MOVING_KEYS[1:])
        p = _vector(src, f"{key}.position", m["position"], (2,), dtype)
        r = _number(src, f"{key}.radius", m.get("radius", 0.0), dtype)
        if r < 0:
            raise ConfigError(f"{src}: {key}.radius: must be >= 0, got {r}")
        has_v, has_w = "velocity" in m, "times" in m or "waypoints" in m
        if has_v == has_w:
            raise ConfigError(f"{src}: {key}: give either velocity or times and waypoints")
        v, path = [0.0, 0.0], [(0.0, p)]
        if has_v:
            v = _vector(src, f"{key}.velocity", m["velocity"], (2,), dtype)
        else:
            if "times" not in m or "waypoints" not in m:
                raise ConfigError(f"{src}: {key}: times and waypoints go together")
            ts, ws = m["times"], m["waypoints"]
            if not isinstance(ts, list) or not ts:
                raise ConfigError(f"{src}: {key}.times: expected a list of times, got {_short(ts)}")
            if not isinstance(ws, list) or len(ws) != len(ts):
                raise ConfigError(f"{src}: {key}.waypoints: expected {len(ts)} [x, y] points (one per time)")
            ts = [_number(src, f"{key}.times[{j}]", t, dtype) for j, t in enumerate(ts)]
            ws = [_vector(src, f"{key}.waypoints[{j}]", w, (2,), dtype) for j, w in enumerate(ws)]
            if ts[0] < 0:
                raise ConfigError(f"{src}: {key}.times[0]: must be >= 0 (the disc is at position at t = 0)")
            for j in range(1, len(ts)):
                if not ts[j] > ts[j - 1]:
                    raise ConfigError(f"{src}: {key}.times[{j}]: times must increase, got {ts[j - 1]} then {ts[j]}")
            if ts[0] == 0 and ws[0] != p:
                raise ConfigError(f"{src}: {key}.waypoints[0]: at t = 0 the disc is at position {p}, got {ws[0]}")
            path = ([] if ts[0] == 0 else [(0.0, p)]) + list(zip(ts, ws))
        pos.append(p)
        rad.append(r)
        vel.append(v)
        paths.append(path)
    n = n_static + len(moving)
    all_pos = np.concatenate([np.asarray(centres, float).reshape(-1, 2), np.asarray(pos, float).reshape(-1, 2)])
    all_rad = np.concatenate([np.asarray(radii, float), np.asarray(rad, float)])
    velocity = np.concatenate([np.zeros((n_static, 2)), np.asarray(vel, float).reshape(-1, 2)])
    times = waypoints = None
    n_pts = max((len(pth) for pth in paths), default=1)
    if n_pts > 1:  # piecewise-linear discs: every disc gets P points (the last held, later times)
        times, waypoints = np.zeros((n, n_pts)), np.zeros((n, n_pts, 2))
        for i in range(n):
            pth = paths[i - n_static] if i >= n_static else [(0.0, all_pos[i].tolist())]
            t = [q[0] for q in pth]
            times[i] = t + [t[-1] + 1.0 + j for j in range(n_pts - len(pth))]
            waypoints[i] = [q[1] for q in pth] + [pth[-1][1]] * (n_pts - len(pth))
    try:
        return make_env(
            goal,
            all_pos,
            all_rad,
            robot_radius,
            dtype=dtype,
            velocity=velocity if (np.any(velocity) or times is None) else None,
            times=times,
            waypoints=waypoints,
            dt=step,
        )
    except ValueError as err:
        raise ConfigError(f"{src}: env.moving: {err}") from None


def _read_toml(path: Path) -> Mapping:
    try:
        text = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except OSError as err:
        raise ConfigError(f"{path}: cannot read: {err.strerror or err}") from None
    try:
        return tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: malformed TOML: {str(err).splitlines()[0]}") from None


def load_config(path: str | Path, dtype=None, gains: bool = True) -> Problem:
    """Reads and validates one TOML config (``gains``: as :func:`problem_from_dict`).

    Raises:
      ConfigError: missing file, malformed TOML or any invalid value; the message
        is one line naming the file and the key.
    """
    return problem_from_dict(_read_toml(Path(path)), str(path), dtype, gains)


def load_team_or_config(path: str | Path, dtype=None, gains: bool = True) -> Problem | TeamProblem:
    """:func:`load_config`, and a :class:`~iapf_jax.team.TeamProblem` for a team config (``[[robots]]``
    tables; :func:`team_or_problem_from_dict`)."""
    return team_or_problem_from_dict(_read_toml(Path(path)), str(path), dtype, gains)


def given_gains(path: str | Path) -> list[str]:
    """The gain keys (``types.GAINS``) a config's ``[params]`` gives (read again: call after :func:`load_config`)."""
    data = tomllib.loads(Path(path).read_bytes().decode("utf-8"))
    par = data.get("params", {})
    return [k for k in GAINS if isinstance(par, Mapping) and k in par]


def dump_config(problem: Problem | TeamProblem) -> str:
    """The TOML text of a :class:`Problem` (inverse of :func:`load_config`) or of a
    :class:`~iapf_jax.team.TeamProblem` (its ``[[robots]]``; inverse of :func:`load_team_or_config`)."""
    env = problem.env
    team = problem.team if isinstance(problem, TeamProblem) else None
    fl = lambda v: repr(float(v))  # noqa: E731
    pair = lambda p: f"[{fl(p[0])}, {fl(p[1])}]"  # noqa: E731
    centres, radii = np.asarray(env.obstacles, float), np.asarray(env.obstacle_radius, float)
    moving_lines: list[str] = []
    static = np.ones(len(centres), bool)
    if env.moving:  # each moving disc as an [[env.moving]] table, the static ones in obstacles
        vel = np.zeros_like(centres) if env.velocity is None else np.asarray(env.velocity, float)
        ts = None if env.times is None else np.asarray(env.times, float)
        ws = None if env.waypoints is None else np.asarray(env.waypoints, float)
        for i in range(len(centres)):
            path = ws is not None and bool(np.any(ws[i] != ws[i, :1]))
            if path and np.any(vel[i]):
                raise ConfigError(f"disc {i} has both a velocity and waypoints: a config gives one of them")
            if not path and not np.any(vel[i]):
                continue
            static[i] = False
            table = ["", "[[env.moving]]", f"position = {pair(centres[i])}", f"radius = {fl(radii[i])}"]
            if path:
                assert ts is not None and ws is not None
                if ts[i, 0] < 0:
                    raise ConfigError(f"disc {i} has waypoint times before 0 ({ts[i, 0]}): a config starts at 0")
                first = 1 if ts[i, 0] == 0 else 0  # the point at t = 0 is the position
                table.append(f"times = [{', '.join(fl(t) for t in ts[i, first:])}]")
                table.append(f"waypoints = [{', '.join(pair(w) for w in ws[i, first:])}]")
            else:
                table.append(f"velocity = {pair(vel[i])}")
            moving_lines += table
    obs = []
    for (x, y), rad in zip(centres[static].tolist(), radii[static].tolist()):
        obs.append(f"[{x!r}, {y!r}]" if rad == 0 else f"[{x!r}, {y!r}, {rad!r}]")
    if team is None:
        assert isinstance(problem, Problem)
        ends = [
            f"start = [{fl(problem.start[0])}, {fl(problem.start[1])}]",
            f"goal = [{fl(env.goal[0])}, {fl(env.goal[1])}]",
        ]
        robots: list[str] = []
    else:
        ends, robots = [], []
        for s, g, r in zip(*(np.asarray(x, float) for x in team)):
            robots += ["", "[[robots]]", f"start = {pair(s)}", f"goal = {pair(g)}", f"radius = {fl(r)}"]
    lines = [
        "[env]",
        *ends,
        f"obstacles = [{', '.join(obs)}]",
        *([f"robot_radius = {fl(env.robot_radius)}"] if team is None else []),
        *moving_lines,
        "",
        "[params]",
        *(f"{k} = {fl(getattr(problem.params, k))}" for k in Params._fields),
        f"max_steps = {problem.max_steps}",
        *([f"dt = {fl(1.0 if env.dt is None else env.dt)}"] if moving_lines else []),
        *robots,
        "",
    ]
    return "\n".join(lines)


def config_dir(name: str = "paper"):
    """The folder of the configs shipped with the package (``configs/<name>`` in the repository).

    Returns a :class:`pathlib.Path` in an installed wheel or an editable
    install (``importlib.resources``; ``configs/`` is package data of
    ``iapf_jax.configs``).
    """
    try:
        root = Path(str(importlib.resources.files("iapf_jax.configs")))
    except ModuleNotFoundError:  # a plain checkout on PYTHONPATH, not installed: the repository's folder
        root = Path(__file__).resolve().parents[2] / "configs"
    return root / name


def load_paper_problems(config_dir=None, dtype=None) -> list[Problem]:
    """Loads E1-E6 (``e1.toml`` ... ``e6.toml``) from ``config_dir`` (default: the shipped ``configs/paper``)."""
    d = Path(config_dir) if config_dir else config_dir_default()
    if not d.is_dir():
        raise ConfigError(f"{d}: no such folder (pass a folder with e1.toml ... e6.toml)")
    return [load_config(d / f"{name}.toml", dtype) for name in PAPER_TABLE3]


def config_dir_default() -> Path:
    """The shipped ``configs/paper`` folder."""
    return config_dir("paper")
