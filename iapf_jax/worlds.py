"""Seeded random worlds for benchmarking on maps nobody tuned the planner for.

A world is a start, a goal and discs (``[x, y, r]``; ``r = 0`` is the paper's
point obstacle) in a 10 x 10 field: start on x = 0, goal on x = 10. Each
family (:data:`FAMILIES`) is one kind of map; world ``i`` of family ``f`` with
seed ``S`` is drawn from ``SeedSequence([S, crc32(f), i])``, so it is
bit-identical whatever else is generated beside it, on any machine (NumPy's
PCG64 and its float methods are stable across versions).

Every world keeps its start and goal at least :data:`CLEARANCE` from every
obstacle surface (robot radius included); a drawn disc that would break this
is drawn again.
"""

from __future__ import annotations

import dataclasses
import zlib
from typing import Callable

import numpy as np

from .layout import make_env
from .types import Env

__all__ = [
    "CLEARANCE",
    "Draw",
    "FAMILIES",
    "FIELD",
    "Family",
    "MAX_SEED",
    "World",
    "generate",
    "generate_world",
    "register_family",
]

FIELD = 10.0  # the field is [0, FIELD] x [0, FIELD]
CLEARANCE = 0.3  # least gap between the start or goal and any obstacle surface (robot radius included)
_MAX_DRAWS = 1000  # tries per disc before a world is declared impossible (never reached by the families)

# Largest seed and index: a suite's index table stores them as int64.
MAX_SEED = 2**63 - 1


@dataclasses.dataclass(frozen=True)
class World:
    """One generated world (NumPy arrays; :meth:`env` turns it into an :class:`Env`).

    Attributes:
      name: ``"<family>-s<seed>-<index>"``.
      family: the family's name (a key of :data:`FAMILIES`).
      seed, index: what it was drawn from.
      start, goal: (2,) float64.
      obstacles: (N, 3) float64 ``[x, y, r]`` rows.
      robot_radius: the robot's radius (obstacles are inflated by it).
    """

    name: str
    family: str
    seed: int
    index: int
    start: np.ndarray
    goal: np.ndarray
    obstacles: np.ndarray
    robot_radius: float

    def env(self, dtype=None) -> Env:
        """The world as an :class:`Env` (``dtype``: JAX's default float if None)."""
        return make_env(self.goal, self.obstacles, robot_radius=self.robot_radius, dtype=dtype)

    @property
    def density(self) -> float:
        """Share of the field covered by the inflated discs (overlaps counted twice)."""
        rho = self.obstacles[:, 2] + self.robot_radius
        return float(np.sum(np.pi * rho * rho) / FIELD**2)

    def __eq__(self, other) -> bool:
        if not isinstance(other, World):
            return NotImplemented
        return all(
            np.array_equal(getattr(self, f.name), getattr(other, f.name))
            if isinstance(getattr(self, f.name), np.ndarray)
            else getattr(self, f.name) == getattr(other, f.name)
            for f in dataclasses.fields(self)
        )

    __hash__ = None  # type: ignore[assignment]  # arrays inside: compared by value, not hashable


# A family draws a world's discs: (rng, start, goal, robot radius) -> (N, 3) [x, y, r] rows.
Draw = Callable[[np.random.Generator, np.ndarray, np.ndarray, float], np.ndarray]


@dataclasses.dataclass(frozen=True)
class Family:
    """A kind of world.

    Attributes:
      name: its name (``iapf suite generate --family NAME``).
      doc: one line saying what it holds.
      draw: the disc generator (:data:`Draw`).
      robot_radius: default robot radius (``--robot-radius`` overrides).
    """

    name: str
    doc: str
    draw: Draw
    robot_radius: float = 0.0


FAMILIES: dict[str, Family] = {}


def register_family(family: Family) -> Family:
    """Adds ``family`` to :data:`FAMILIES` (a new name only)."""
    if family.name in FAMILIES:
        raise ValueError(f"a family named {family.name!r} exists already")
    FAMILIES[family.name] = family
    return family


def _clear_of(xy: np.ndarray, r: float, points, robot: float) -> bool:
    return all(np.hypot(*(xy - p)) - r - robot >= CLEARANCE for p in points)


def _clutter(rng, start, goal, robot, n, r_range=(0.15, 0.5), box=((1.0, 9.0), (0.5, 9.5)), avoid=()) -> np.ndarray:
    """``n`` discs, radius uniform in ``r_range``, centres uniform in ``box``, none near start or goal."""
    out = []
    for _ in range(n):
        for _ in range(_MAX_DRAWS):
            r = rng.uniform(*r_range)
            xy = np.array([rng.uniform(*box[0]), rng.uniform(*box[1])])
            if _clear_of(xy, r, (start, goal), robot) and all(np.hypot(*(xy - a[:2])) > a[2] + r for a in avoid):
                out.append([xy[0], xy[1], r])
                break
        else:  # pragma: no cover - the boxes above leave plenty of room
            raise RuntimeError("could not place a disc clear of the start and goal")
    return np.array(out, float).reshape(-1, 3)


def _row(x0, y0, x1, y1, r, spacing) -> np.ndarray:
    """Discs of radius ``r`` every ``spacing`` from (x0, y0) to (x1, y1) (both ends included)."""
    n = max(int(np.ceil(np.hypot(x1 - x0, y1 - y0) / spacing)), 1)
    t = np.linspace(0.0, 1.0, n + 1)
    return np.stack([x0 + t * (x1 - x0), y0 + t * (y1 - y0), np.full_like(t, r)], axis=1)


def _clutter_family(n: int) -> Draw:
    def draw(rng, start, goal, robot):
        return _clutter(rng, start, goal, robot, n)

    return draw


def _wall(rng, x0, gaps, r, spacing, columns=1) -> np.ndarray:
    """A wall of discs at x = x0 from y = -2 to 12, with ``gaps`` [(y_centre, width between surfaces)]."""
    xs = x0 + spacing * np.arange(columns)
    discs = np.concatenate([_row(x, -2.0, x, FIELD + 2.0, r, spacing) for x in xs])
    keep = np.ones(len(discs), bool)
    for yc, w in gaps:
        keep &= np.abs(discs[:, 1] - yc) >= w / 2 + r
    return discs[keep]


def _wall_gap(rng, start, goal, robot):
    x0 = rng.uniform(3.5, 6.5)
    n_gaps = int(rng.integers(1, 3))
    gaps = [(rng.uniform(1.0, 9.0), rng.uniform(0.9, 1.6) + 2 * robot) for _ in range(n_gaps)]
    wall = _wall(rng, x0, gaps, 0.3, 0.45)
    return np.concatenate([wall, _clutter(rng, start, goal, robot, 4, avoid=wall)])


def _narrow(rng, start, goal, robot):
    x0 = rng.uniform(4.0, 6.0)
    gap = (rng.uniform(2.0, 8.0), rng.uniform(0.3, 0.6) + 2 * robot)  # the passage a robot centre fits through
    wall = _wall(rng, x0, [gap], 0.35, 0.5, columns=2)
    return np.concatenate([wall, _clutter(rng, start, goal, robot, 3, avoid=wall)])


def _u_trap(rng, start, goal, robot):
    """A cup of discs opening towards the start (E6's SSOD trap), at a random place near the start-goal line."""
    r, spacing = rng.uniform(0.2, 0.35), 0.5
    depth, half = rng.uniform(1.5, 2.5), rng.uniform(0.75, 1.5)
    xb = rng.uniform(4.5, 7.0)  # x of the cup's bottom
    t = (xb - start[0]) / (goal[0] - start[0])
    yc = start[1] + t * (goal[1] - start[1]) + rng.uniform(-0.5, 0.5)
    cup = np.concatenate(
        [
            _row(xb, yc - half, xb, yc + half, r, spacing),  # bottom, across the line
            _row(xb - depth, yc - half, xb - spacing, yc - half, r, spacing),  # the two arms, towards the start
            _row(xb - depth, yc + half, xb - spacing, yc + half, r, spacing),
        ]
    )
    return np.concatenate([cup, _clutter(rng, start, goal, robot, 4, avoid=cup)])


def _goal_cluster(rng, start, goal, robot):
    """Discs close around the goal (GNRON's case), one of them between the start and the goal."""
    k = int(rng.integers(2, 5))
    ahead = np.arctan2(start[1] - goal[1], start[0] - goal[0])
    angles = ahead + np.concatenate([[rng.uniform(-0.3, 0.3)], rng.uniform(-np.pi, np.pi, k - 1)])
    out = []
    for a in angles:
        for _ in range(_MAX_DRAWS):
            r = rng.uniform(0.15, 0.35)
            d = rng.uniform(0.8, 1.6)
            xy = goal + d * np.array([np.cos(a), np.sin(a)])
            if _clear_of(xy, r, (start, goal), robot) and all(np.hypot(*(xy - o[:2])) > o[2] + r for o in out):
                out.append([xy[0], xy[1], r])
                break
            a = a + rng.uniform(-0.5, 0.5)
    cluster = np.array(out, float).reshape(-1, 3)
    return np.concatenate([cluster, _clutter(rng, start, goal, robot, 8, avoid=cluster)])


def _points(rng, start, goal, robot):
    return _clutter(rng, start, goal, robot, 16, r_range=(0.0, 0.0))


for _family in (
    Family("clutter_low", "8 discs, radius 0.15-0.5, anywhere in the field", _clutter_family(8)),
    Family("clutter_mid", "14 discs, radius 0.15-0.5, anywhere in the field", _clutter_family(14)),
    Family("clutter_high", "22 discs, radius 0.15-0.5", _clutter_family(22)),
    Family("wall_gap", "a wall of discs across the field with 1-2 gaps of 0.9-1.6, plus 4 discs", _wall_gap),
    Family("narrow", "a thick wall with one passage 0.3-0.6 wider than the robot, plus 3 discs", _narrow),
    Family("u_trap", "a cup of discs opening towards the start (SSOD-like), plus 4 discs", _u_trap),
    Family("goal_cluster", "2-4 discs within 0.8-1.6 of the goal (GNRON-like), plus 8 discs", _goal_cluster),
    Family("points", "16 point obstacles (r = 0)", _points, robot_radius=0.25),
):
    register_family(_family)


def generate_world(family: str, seed: int, index: int, robot_radius: float | None = None) -> World:
    """World ``index`` of ``family`` for ``seed`` (bit-identical for the same three).

    Args:
      family: a key of :data:`FAMILIES`.
      seed, index: non-negative integers.
      robot_radius: overrides the family's robot radius (>= 0).
    """
    fam = FAMILIES.get(family)
    if fam is None:
        raise ValueError(f"unknown family {family!r} (families: {', '.join(FAMILIES)})")
    if not (0 <= seed <= MAX_SEED and 0 <= index <= MAX_SEED):
        raise ValueError(f"seed and index must be in 0..2^63 - 1, got seed={seed}, index={index}")
    robot = fam.robot_radius if robot_radius is None else float(robot_radius)
    if not (np.isfinite(robot) and robot >= 0):
        raise ValueError(f"robot_radius must be finite and >= 0, got {robot_radius}")
    rng = np.random.default_rng(np.random.SeedSequence([seed, zlib.crc32(family.encode()), index]))
    start = np.array([0.0, rng.uniform(2.0, 8.0)])
    goal = np.array([FIELD, rng.uniform(2.0, 8.0)])
    discs = fam.draw(rng, start, goal, robot)
    # structures are placed away from the ends, but a wider robot could still reach them: drop such discs
    clear = np.hypot(*(discs[:, None, :2] - np.stack([start, goal])[None]).transpose(2, 0, 1)).min(1)
    discs = discs[clear - discs[:, 2] - robot >= CLEARANCE]
    return World(
        name=f"{family}-s{seed}-{index:05d}",
        family=family,
        seed=int(seed),
        index=int(index),
        start=start,
        goal=goal,
        obstacles=np.ascontiguousarray(discs, float),
        robot_radius=robot,
    )


def generate(families, n: int, seed: int, robot_radius: float | None = None) -> list[World]:
    """``n`` worlds of each family in ``families`` (names), in order: family by family, index 0..n-1."""
    families = [families] if isinstance(families, str) else list(families)
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    return [generate_world(f, seed, i, robot_radius) for f in families for i in range(n)]
