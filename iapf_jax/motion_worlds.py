"""Seeded random worlds that move: one robot among moving discs, and teams of robots.

The counterpart of :mod:`iapf_jax.worlds` for docs/dynamic.md. Each family of
:data:`MOTION_FAMILIES` is one kind of scene; world ``i`` of family ``f`` with
seed ``S`` is drawn from ``SeedSequence([S, crc32(f), i, R])`` (``R``: the
robot count), so it is bit-identical whatever else is generated beside it.
Every robot moves ``SPEED`` per unit of time (``c = SPEED * DT``).

One robot among moving discs (the static suite's field: start on x = 0, goal
on x = 10, 10 x 10):

* ``crossing``: 3-6 discs crossing the start-goal line about when a robot on
  the straight line would be there (across it at 0.2-0.6 times the robot's
  speed, drifting along it at up to 0.1 times), plus 2 static discs;
* ``oncoming``: a corridor of static discs along the line and 2-4 discs
  coming down it the other way (0.2-0.5 times the robot's speed), on
  alternate sides of its middle;
* ``gate``: a wall of discs across the field with one gap and a disc going to
  and fro across the gap (waypoints, a period of 60-120), plus 2 static
  discs.

Teams (R robots, 4-32; radius 0.15-0.2):

* ``swap_circle``: R robots on a circle of radius 4 about (5, 5), angles
  jittered, each going to the antipodal place;
* ``corridor_pass``: two groups of R / 2 passing each other in a corridor of
  discs (its width grows with R);
* ``team_clutter``: random starts and goals among 8 static discs.

Guarantees (checked at every step time up to :data:`HORIZON`, a drawn world
that breaks one is drawn again): every start clear of every disc surface by
:data:`~iapf_jax.worlds.CLEARANCE` (robot radius included) at t = 0, every
goal clear of every disc's track from its robot's straight-line time on (no
robot can be there sooner); robots clear of each other by 0.1 at their starts
and at their goals. Bounds per robot: the straight line
``|goal - start|`` (a lower bound on any path's length) and the straight-line
time ``|goal - start| / SPEED`` (a lower bound on the time to goal; no
tighter time-optimal bound is computed).
"""

from __future__ import annotations

import dataclasses
import zlib
from typing import Callable

import jax.numpy as jnp
import numpy as np

from .layout import make_env
from .team import Team, TeamProblem, make_team
from .types import Env, Params, Problem
from .worlds import CLEARANCE, FIELD

__all__ = [
    "DT",
    "HORIZON",
    "MOTION_FAMILIES",
    "MotionFamily",
    "MovingWorld",
    "SPEED",
    "generate_motion",
    "generate_motion_world",
]

SPEED = 0.1  # robot speed per unit of time
DT = 1.0  # time per planner step (c = SPEED * DT)
HORIZON = 1500  # steps over which the goals are kept clear of the discs' tracks
_ROBOT_GAP = 0.1  # least gap between two robots at their starts and at their goals
_MAX_DRAWS = 200
_GATE_PERIOD = 60.0  # the gate disc's shortest period (to and fro)


@dataclasses.dataclass(frozen=True, eq=False)
class MovingWorld:
    """One generated world that moves (NumPy arrays; :meth:`env`, :meth:`team`, :meth:`problem`).

    Attributes:
      name: ``"<family>-s<seed>-<index>"`` (a team's: ``"<family>-r<R>-s<seed>-<index>"``).
      family, seed, index: what it was drawn from.
      starts, goals: (R, 2) float64; radii: (R,).
      obstacles: (N, 3) ``[x, y, r]`` at t = 0 (static and moving discs).
      velocity: (N, 2) constant velocities (zeros: static), or None.
      times, waypoints: (N, P) and (N, P, 2) piecewise-linear tracks, or None.
      team: whether it is a team scene (False: one robot among moving discs).
    """

    name: str
    family: str
    seed: int
    index: int
    starts: np.ndarray
    goals: np.ndarray
    radii: np.ndarray
    obstacles: np.ndarray
    velocity: np.ndarray | None
    times: np.ndarray | None
    waypoints: np.ndarray | None
    team: bool

    def env(self, dtype=None) -> Env:
        """The world's :class:`Env` (robot 0's goal; with one robot its radius is the robot radius)."""
        robot = 0.0 if self.team else float(self.radii[0])
        moving = self.velocity is not None or self.times is not None
        return make_env(
            self.goals[0],
            self.obstacles[:, :2],
            self.obstacles[:, 2],
            robot,
            dtype=dtype,
            velocity=self.velocity,
            times=self.times,
            waypoints=self.waypoints,
            dt=DT if moving else None,
        )

    def make_team(self, dtype=None) -> Team:
        """The robots as a :class:`~iapf_jax.team.Team` (checked against the discs at t = 0)."""
        return make_team(self.starts, self.goals, self.radii, self.env(dtype), dtype=dtype)

    def problem(self, params: Params, max_steps: int, dtype=None) -> Problem | TeamProblem:
        """A :class:`~iapf_jax.team.TeamProblem` for a team scene, else a :class:`Problem`."""
        params = Params(*(jnp.asarray(v, dtype) for v in params))
        if self.team:
            return TeamProblem(self.make_team(dtype), params, self.env(dtype), self.name, max_steps)
        return Problem(jnp.asarray(self.starts[0], dtype), params, self.env(dtype), self.name, max_steps)

    @property
    def straight(self) -> np.ndarray:
        """(R,) straight-line lengths ``|goal - start|``: lower bounds on the paths' lengths."""
        return np.hypot(*(self.goals - self.starts).T)

    @property
    def time_lower(self) -> np.ndarray:
        """(R,) straight-line times ``straight / SPEED``: lower bounds on the times to goal."""
        return self.straight / SPEED


# A family draws (starts, goals, radii, discs, velocity, times, waypoints) from (rng, R).
Draw = Callable[[np.random.Generator, int], tuple]


@dataclasses.dataclass(frozen=True)
class MotionFamily:
    """A kind of moving scene: ``name``, a one-line ``doc``, its ``draw``, whether it is a ``team`` scene
    and its default robot count (1 for the one-robot families)."""

    name: str
    doc: str
    draw: Draw
    team: bool
    robots: int = 1


MOTION_FAMILIES: dict[str, MotionFamily] = {}


def _places(velocity, times, waypoints, obstacles: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(T, N, 2) disc centres at times ``t`` (NumPy, the same rule as ``potentials.positions_at``)."""
    p = np.broadcast_to(obstacles[:, :2], (len(t), *obstacles[:, :2].shape)).copy()
    if times is not None:
        for k in range(len(obstacles)):
            p[:, k, 0] = np.interp(t, times[k], waypoints[k, :, 0])
            p[:, k, 1] = np.interp(t, times[k], waypoints[k, :, 1])
    if velocity is not None:
        p = p + velocity[None] * t[:, None, None]
    return p


def _ok(starts, goals, radii, discs, velocity, times, waypoints) -> bool:
    """The module's guarantees (starts clear at t = 0, each goal clear of every track from its robot's
    straight-line time on, robots apart)."""
    rad = discs[:, 2]
    t = np.arange(HORIZON + 1, dtype=float) * DT
    places = _places(velocity, times, waypoints, discs, t)  # (T, N, 2)
    if len(discs):
        start_gap = np.hypot(*(starts[:, None] - discs[None, :, :2]).transpose(2, 0, 1)) - rad[None] - radii[:, None]
        if np.any(start_gap < CLEARANCE):
            return False
        goal_gap = np.linalg.norm(places[:, None] - goals[None, :, None], axis=-1) - rad - radii[:, None]  # (T, R, N)
        earliest = np.hypot(*(goals - starts).T) / SPEED  # (R,) no robot is at its goal before this time
        if np.any((goal_gap < CLEARANCE) & (t[:, None, None] >= np.floor(earliest)[None, :, None])):
            return False
    for pts in (starts, goals):
        gap = np.hypot(*(pts[:, None] - pts[None]).transpose(2, 0, 1)) - radii[:, None] - radii[None]
        np.fill_diagonal(gap, np.inf)
        if np.any(gap < _ROBOT_GAP):
            return False
    return True


def _row(x0, y0, x1, y1, r, spacing) -> np.ndarray:
    n = max(int(np.ceil(np.hypot(x1 - x0, y1 - y0) / spacing)), 1)
    s = np.linspace(0.0, 1.0, n + 1)
    return np.stack([x0 + s * (x1 - x0), y0 + s * (y1 - y0), np.full_like(s, r)], axis=1)


def _one_robot(rng) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.array([[0.0, rng.uniform(2.5, 7.5)]]), np.array([[FIELD, rng.uniform(2.5, 7.5)]]), np.array([0.1])


def _static(rng, n) -> np.ndarray:
    out = [[rng.uniform(1.5, 8.5), rng.uniform(0.5, 9.5), rng.uniform(0.2, 0.4)] for _ in range(n)]
    return np.array(out, float).reshape(-1, 3)


def _crossing(rng, n_robots):
    starts, goals, radii = _one_robot(rng)
    k = int(rng.integers(3, 7))
    xs = np.sort(rng.uniform(2.5, 8.0, k))
    discs, vel = [], []
    for x in xs:
        y_line = starts[0, 1] + (goals[0, 1] - starts[0, 1]) * x / FIELD
        v = rng.choice([-1.0, 1.0]) * rng.uniform(0.02, 0.06)  # at most 0.6 times the robot's speed
        t_cross = x / SPEED + rng.uniform(-15.0, 15.0)  # when a robot on the straight line is there
        discs.append([x, y_line - v * t_cross, rng.uniform(0.3, 0.6)])
        vel.append([rng.uniform(-0.01, 0.01), v])
    static = _static(rng, 2)
    discs = np.concatenate([np.array(discs), static])
    vel = np.concatenate([np.array(vel), np.zeros((len(static), 2))])
    return starts, goals, radii, discs, vel, None, None


def _oncoming(rng, n_robots):
    y = rng.uniform(3.5, 6.5)
    starts, goals, radii = np.array([[0.0, y]]), np.array([[FIELD, y]]), np.array([0.1])
    half = rng.uniform(1.3, 1.7)
    walls = np.concatenate([_row(1.5, y - half, 8.5, y - half, 0.3, 0.5), _row(1.5, y + half, 8.5, y + half, 0.3, 0.5)])
    k = int(rng.integers(2, 5))
    movers, vel = [], []
    for j in range(k):  # ahead in the corridor, on alternate sides of its middle, coming the other way
        side = 1.0 if j % 2 else -1.0
        movers.append([rng.uniform(7.0, 9.5), y + side * rng.uniform(0.2, 0.5), rng.uniform(0.25, 0.35)])
        vel.append([-rng.uniform(0.02, 0.05), 0.0])
    discs = np.concatenate([walls, np.array(movers)])
    velocity = np.concatenate([np.zeros((len(walls), 2)), np.array(vel)])
    return starts, goals, radii, discs, velocity, None, None


def _gate(rng, n_robots):
    starts, goals, radii = _one_robot(rng)
    x0, yc, width = rng.uniform(4.0, 6.0), rng.uniform(3.0, 7.0), rng.uniform(1.4, 2.0)
    wall = _row(x0, -1.0, x0, FIELD + 1.0, 0.3, 0.45)
    wall = wall[np.abs(wall[:, 1] - yc) >= width / 2 + 0.3]
    r = rng.uniform(0.3, 0.45)
    period = rng.uniform(_GATE_PERIOD, 2 * _GATE_PERIOD)  # 0.04-0.1 a unit of time across the gap
    lo, hi = yc - width / 2 - r, yc + width / 2 + r  # the disc sweeps the whole gap
    n_pts = int(np.ceil(HORIZON * DT / (_GATE_PERIOD / 2))) + 2  # one count for every gate world (stackable)
    t = np.arange(n_pts) * period / 2 + rng.uniform(1.0, period / 2)  # the first turn, then every half period
    ys = np.where(np.arange(n_pts) % 2 == 0, hi, lo)
    static = _static(rng, 2)
    y0 = hi - (hi - lo) * t[0] / (period / 2)  # on its way up at t = 0: every segment at one speed
    discs = np.concatenate([wall, [[x0, y0, r]], static])
    n = len(discs)
    times, waypoints = np.zeros((n, n_pts + 1)), np.zeros((n, n_pts + 1, 2))
    for i in range(n):
        times[i] = np.concatenate([[0.0], t])
        waypoints[i] = discs[i, :2]
    gate = len(wall)
    waypoints[gate, 1:, 0] = x0
    waypoints[gate, 1:, 1] = ys
    return starts, goals, radii, discs, None, times, waypoints


def _swap_circle(rng, n_robots):
    ang = np.linspace(0.0, 2 * np.pi, n_robots, endpoint=False)
    ang = ang + rng.uniform(-0.15, 0.15, n_robots) * (2 * np.pi / n_robots)
    ring = 4.0 if n_robots <= 16 else 4.5
    starts = np.stack([5 + ring * np.cos(ang), 5 + ring * np.sin(ang)], axis=1)
    radii = np.full(n_robots, 0.2 if n_robots <= 16 else 0.15)
    return starts, 10.0 - starts, radii, np.zeros((0, 3)), None, None, None


def _corridor_pass(rng, n_robots):
    a, b = n_robots // 2, n_robots - n_robots // 2
    r = 0.15
    lanes = max(2, int(np.ceil(max(a, b) / 4)))  # robots per column of a group
    half = 0.25 + lanes * 0.5 / 2 + 0.6  # the corridor's half width grows with the group
    yc = 5.0 + rng.uniform(-0.5, 0.5)
    walls = np.concatenate([_row(2.5, yc - half - 0.3, 7.5, yc - half - 0.3, 0.3, 0.5),
                            _row(2.5, yc + half + 0.3, 7.5, yc + half + 0.3, 0.3, 0.5)])  # fmt: skip

    def group(n, x_first, direction):
        ys = yc + (np.arange(lanes) - (lanes - 1) / 2) * 0.5
        cols = int(np.ceil(n / lanes))
        pts = [[x_first + direction * 0.5 * c, ys[k]] for c in range(cols) for k in range(lanes)][:n]
        return np.array(pts) + rng.uniform(-0.05, 0.05, (n, 2))

    sa, sb = group(a, 1.6, -1.0), group(b, 8.4, 1.0)
    ga, gb = group(a, 8.4, 1.0), group(b, 1.6, -1.0)
    starts, goals = np.concatenate([sa, sb]), np.concatenate([ga, gb])
    return starts, goals, np.full(n_robots, r), walls, None, None, None


def _team_clutter(rng, n_robots):
    r = 0.15
    starts, goals = [], []
    for _ in range(n_robots):
        for _ in range(_MAX_DRAWS):
            s, g = rng.uniform(0.5, 9.5, 2), rng.uniform(0.5, 9.5, 2)
            if np.hypot(*(g - s)) < 4.0:
                continue
            if all(np.hypot(*(s - p)) > 2 * r + 0.3 for p in starts) and all(
                np.hypot(*(g - q)) > 2 * r + 0.3 for q in goals
            ):
                starts.append(s)
                goals.append(g)
                break
    starts_a, goals_a = np.array(starts).reshape(-1, 2), np.array(goals).reshape(-1, 2)
    discs = []
    for _ in range(8):
        for _ in range(_MAX_DRAWS):
            d = [rng.uniform(1.0, 9.0), rng.uniform(1.0, 9.0), rng.uniform(0.2, 0.45)]
            pts = np.concatenate([starts_a, goals_a])
            if np.all(np.hypot(*(pts - d[:2]).T) - d[2] - r >= CLEARANCE + 0.1):
                discs.append(d)
                break
    return starts_a, goals_a, np.full(len(starts_a), r), np.array(discs).reshape(-1, 3), None, None, None


for _fam in (
    MotionFamily("crossing", "3-6 discs crossing the start-goal line as a robot would, 2 static", _crossing, False),
    MotionFamily("oncoming", "a corridor of discs and 2-4 discs coming down it the other way", _oncoming, False),
    MotionFamily("gate", "a wall with one gap and a disc going to and fro across it, 2 static discs", _gate, False),
    MotionFamily("swap_circle", "R robots on a circle, each to the antipodal place", _swap_circle, True, 8),
    MotionFamily("corridor_pass", "two groups of R/2 robots passing in a corridor of discs", _corridor_pass, True, 8),
    MotionFamily("team_clutter", "R robots, random starts and goals among 8 discs", _team_clutter, True, 8),
):  # fmt: skip
    MOTION_FAMILIES[_fam.name] = _fam


def generate_motion_world(family: str, seed: int, index: int, robots: int | None = None) -> MovingWorld:
    """World ``index`` of ``family`` for ``seed`` (bit-identical for the same four); ``robots``: the team
    size, 4-32 (default the family's; one-robot families take none)."""
    fam = MOTION_FAMILIES.get(family)
    if fam is None:
        raise ValueError(f"unknown family {family!r} (moving families: {', '.join(MOTION_FAMILIES)})")
    if not (0 <= seed < 2**63 and 0 <= index < 2**63):
        raise ValueError(f"seed and index must be in 0..2^63 - 1, got seed={seed}, index={index}")
    if robots is not None and not fam.team and robots != 1:
        raise ValueError(f"{family}: one robot among moving discs; robots={robots} is for the team families")
    n = fam.robots if robots is None else int(robots)
    if fam.team and not 4 <= n <= 32:
        raise ValueError(f"{family}: teams of 4-32 robots, got robots={robots}")
    rng = np.random.default_rng(np.random.SeedSequence([seed, zlib.crc32(family.encode()), index, n]))
    for _ in range(_MAX_DRAWS):
        starts, goals, radii, discs, vel, times, waypoints = fam.draw(rng, n)
        if len(starts) == n and _ok(starts, goals, radii, discs, vel, times, waypoints):
            break
    else:  # pragma: no cover - the families leave room; a guard against an endless loop
        raise RuntimeError(f"{family}: no world met the guarantees in {_MAX_DRAWS} draws")
    tag = f"r{n}-" if fam.team else ""
    return MovingWorld(
        name=f"{family}-{tag}s{seed}-{index:05d}",
        family=family,
        seed=int(seed),
        index=int(index),
        starts=np.asarray(starts, float),
        goals=np.asarray(goals, float),
        radii=np.asarray(radii, float),
        obstacles=np.ascontiguousarray(discs, float).reshape(-1, 3),
        velocity=None if vel is None else np.asarray(vel, float),
        times=None if times is None else np.asarray(times, float),
        waypoints=None if waypoints is None else np.asarray(waypoints, float),
        team=fam.team,
    )


def generate_motion(families, n: int, seed: int, robots: int | None = None) -> list[MovingWorld]:
    """``n`` worlds of each family in ``families`` (names), family by family, index 0..n-1."""
    families = [families] if isinstance(families, str) else list(families)
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    return [
        generate_motion_world(f, seed, i, robots if MOTION_FAMILIES.get(f, MOTION_FAMILIES["crossing"]).team else None)
        for f in families
        for i in range(n)
    ]
