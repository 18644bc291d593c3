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
    "ANY_MAP",
    "CLASSIC",
    "CLEARANCE",
    "Draw",
    "FAMILIES",
    "FIELD",
    "Family",
    "Layout",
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
      field: the side of the square field [0, field]^2 the world was drawn in (:data:`FIELD` for the
        families with the start on x = 0 and the goal on x = 10; the planner knows no field bounds).
    """

    name: str
    family: str
    seed: int
    index: int
    start: np.ndarray
    goal: np.ndarray
    obstacles: np.ndarray
    robot_radius: float
    field: float = FIELD

    def env(self, dtype=None) -> Env:
        """The world as an :class:`Env` (``dtype``: JAX's default float if None)."""
        return make_env(self.goal, self.obstacles, robot_radius=self.robot_radius, dtype=dtype)

    @property
    def density(self) -> float:
        """Share of the field covered by the inflated discs (overlaps counted twice)."""
        rho = self.obstacles[:, 2] + self.robot_radius
        return float(np.sum(np.pi * rho * rho) / self.field**2)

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
# Or its whole layout: (rng, robot radius) -> (start (2,), goal (2,), discs (N, 3), field side).
Layout = Callable[[np.random.Generator, float], tuple[np.ndarray, np.ndarray, np.ndarray, float]]


@dataclasses.dataclass(frozen=True)
class Family:
    """A kind of world.

    Attributes:
      name: its name (``iapf suite generate --family NAME``).
      doc: one line saying what it holds.
      draw: the disc generator (:data:`Draw`), for a world with its start on x = 0 and its goal on
        x = 10 (y in [2, 8]) in the 10 x 10 field; or None with a ``layout``.
      robot_radius: default robot radius (``--robot-radius`` overrides).
      layout: the whole world (:data:`Layout`): start and goal anywhere, a field of any size.
    """

    name: str
    doc: str
    draw: Draw | None
    robot_radius: float = 0.0
    layout: Layout | None = None


FAMILIES: dict[str, Family] = {}


def register_family(family: Family) -> Family:
    """Adds ``family`` to :data:`FAMILIES` (a new name only)."""
    if family.name in FAMILIES:
        raise ValueError(f"a family named {family.name!r} exists already")
    if (family.draw is None) == (family.layout is None):
        raise ValueError(f"family {family.name!r}: give one of draw and layout")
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


# ---------------------------------------------------------------------------------------------- any map
# Families whose layout is their own: start and goal anywhere, rooms, mazes, cups of any orientation,
# fields of other sizes (issue 30; docs/any-map.md, "Maps the classic families lack").

_WALL_R, _WALL_SPACING = 0.3, 0.5  # wall discs: radius and spacing (overlapping: a wall without holes)


def _box_wall(field: float, r: float = _WALL_R, spacing: float = _WALL_SPACING) -> np.ndarray:
    """Discs along the four sides of the field [0, field]^2."""
    f = field
    sides = [(0, 0, f, 0), (f, 0, f, f), (f, f, 0, f), (0, f, 0, 0)]
    return np.concatenate([_row(*side, r, spacing)[:-1] for side in sides])


def _wall_with_doors(a, b, doors, r: float = _WALL_R, spacing: float = _WALL_SPACING) -> np.ndarray:
    """A row of discs from ``a`` to ``b`` without the discs of each door: (position along the wall in
    [0, 1], width between the door's disc surfaces)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    discs = _row(a[0], a[1], b[0], b[1], r, spacing)
    length = float(np.hypot(*(b - a)))
    along = np.hypot(discs[:, 0] - a[0], discs[:, 1] - a[1])
    keep = np.ones(len(discs), bool)
    for at, width in doors:
        keep &= np.abs(along - at * length) >= width / 2 + r
    return discs[keep]


def _free_point(rng, lo, hi, discs: np.ndarray, robot: float, away=(), gap: float = 0.0) -> np.ndarray:
    """A point uniform in the box [lo, hi] (two (2,) corners), ``CLEARANCE`` clear of every disc (robot
    included) and ``gap`` from each point of ``away``."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    for _ in range(_MAX_DRAWS):
        p = rng.uniform(lo, hi)
        clear = not len(discs) or np.min(np.hypot(*(discs[:, :2] - p).T) - discs[:, 2]) - robot >= CLEARANCE
        if clear and all(np.hypot(*(p - q)) >= gap for q in away):
            return p
    raise RuntimeError("could not place a point clear of the discs")  # pragma: no cover


def _ends_anywhere(rng, field: float, least: float, margin: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A start and a goal uniform in the field less ``margin``, at least ``least`` apart: any direction."""
    for _ in range(_MAX_DRAWS):
        s, g = rng.uniform(margin, field - margin, 2), rng.uniform(margin, field - margin, 2)
        if np.hypot(*(g - s)) >= least:
            return s, g
    raise RuntimeError("could not place a start and a goal")  # pragma: no cover


def _cup(bottom, axis, half: float, depth: float, r: float, spacing: float = 0.5) -> np.ndarray:
    """A cup of discs: its bottom row centred at ``bottom`` across ``axis`` (a unit vector, the way it
    opens), ``half`` its half width, two arms of ``depth`` along ``axis``."""
    b, u = np.asarray(bottom, float), np.asarray(axis, float)
    v = np.array([-u[1], u[0]])
    left, right = b + half * v, b - half * v
    la, lb, ra, rb = left + spacing * u, left + depth * u, right + spacing * u, right + depth * u
    return np.concatenate(
        [
            _row(left[0], left[1], right[0], right[1], r, spacing),
            _row(la[0], la[1], lb[0], lb[1], r, spacing),
            _row(ra[0], ra[1], rb[0], rb[1], r, spacing),
        ]
    )


def _unit(angle: float) -> np.ndarray:
    return np.array([np.cos(angle), np.sin(angle)])


def _rooms(rng, robot):
    """2-9 rooms (a grid of nx x ny in a walled 10 x 10 field) joined by doorways: a door on every wall of
    a random spanning tree of the rooms and on a quarter of the other walls; start and goal in two rooms."""
    f = FIELD
    nx, ny = ((1, 2), (2, 1), (1, 3), (3, 1), (2, 2), (2, 3), (3, 2), (3, 3))[int(rng.integers(8))]
    walls = []  # (room a, room b, end 1, end 2)
    for i in range(1, nx):
        walls += [((i - 1, j), (i, j), (i * f / nx, j * f / ny), (i * f / nx, (j + 1) * f / ny)) for j in range(ny)]
    for j in range(1, ny):
        walls += [((i, j - 1), (i, j), (i * f / nx, j * f / ny), ((i + 1) * f / nx, j * f / ny)) for i in range(nx)]
    parent = {(i, j): (i, j) for i in range(nx) for j in range(ny)}

    def root(a):
        while parent[a] != a:
            a = parent[a]
        return a

    discs = [_box_wall(f)]
    for k in rng.permutation(len(walls)):
        a, b, p, q = walls[k]
        joins = root(a) != root(b)
        if joins:
            parent[root(a)] = root(b)
        doors = [(rng.uniform(0.3, 0.7), rng.uniform(0.8, 1.3) + 2 * robot)] if joins or rng.uniform() < 0.25 else []
        discs.append(_wall_with_doors(p, q, doors))
    discs_a = np.unique(np.round(np.concatenate(discs), 9), axis=0)
    cells = rng.permutation(nx * ny)[:2]
    pts = []
    for c in cells:
        i, j = divmod(int(c), ny)
        lo = np.array([i * f / nx, j * f / ny]) + 0.6
        hi = np.array([(i + 1) * f / nx, (j + 1) * f / ny]) - 0.6
        pts.append(_free_point(rng, lo, hi, discs_a, robot, away=pts, gap=1.0))
    return pts[0], pts[1], discs_a, f


def _maze(rng, robot):
    """A perfect maze of k x k cells (k 3-5; a random depth-first spanning tree) in a walled 10 x 10 field,
    start and goal in two cells whose way through the maze turns 3-10 times."""
    f = FIELD
    for _ in range(_MAX_DRAWS):
        k = int(rng.integers(3, 6))
        s = f / k
        seen, stack, edges = {(0, 0)}, [(0, 0)], set()
        while stack:
            i, j = stack[-1]
            nbrs = [(i + di, j + dj) for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1))]
            nbrs = [c for c in nbrs if 0 <= c[0] < k and 0 <= c[1] < k and c not in seen]
            if not nbrs:
                stack.pop()
                continue
            c = nbrs[int(rng.integers(len(nbrs)))]
            edges.add(frozenset(((i, j), c)))
            seen.add(c)
            stack.append(c)
        # the way between two cells in the tree, and its turns
        order = [(i, j) for i in range(k) for j in range(k)]
        a, b = order[int(rng.integers(len(order)))], order[int(rng.integers(len(order)))]
        prev = {a: None}
        queue = [a]
        while queue:
            c = queue.pop(0)
            for e in edges:
                if c in e:
                    (o,) = e - {c}
                    if o not in prev:
                        prev[o] = c
                        queue.append(o)
        way = [b]
        while prev[way[-1]] is not None:
            way.append(prev[way[-1]])
        steps = [(q[0] - p[0], q[1] - p[1]) for p, q in zip(way, way[1:])]
        turns = sum(u != v for u, v in zip(steps, steps[1:]))
        if not 3 <= turns <= 10:
            continue
        walls = [_box_wall(f)]
        for i in range(k):
            for j in range(k):
                if i + 1 < k and frozenset(((i, j), (i + 1, j))) not in edges:
                    walls.append(_row((i + 1) * s, j * s, (i + 1) * s, (j + 1) * s, _WALL_R, _WALL_SPACING))
                if j + 1 < k and frozenset(((i, j), (i, j + 1))) not in edges:
                    walls.append(_row(i * s, (j + 1) * s, (i + 1) * s, (j + 1) * s, _WALL_R, _WALL_SPACING))
        discs = np.unique(np.round(np.concatenate(walls), 9), axis=0)
        ca, cb = (np.asarray(a, float) + 0.5) * s, (np.asarray(b, float) + 0.5) * s
        start = _free_point(rng, ca - 0.2 * s, ca + 0.2 * s, discs, robot)
        goal = _free_point(rng, cb - 0.2 * s, cb + 0.2 * s, discs, robot)
        return start, goal, discs, f
    raise RuntimeError("could not draw a maze")  # pragma: no cover


def _cups_any(rng, robot):
    """Start and goal anywhere; a cup around the goal opening any way (towards, sideways or away from the
    start), 1-2 more cups of any orientation and depth near the way, and 4 discs."""
    f = FIELD
    start, goal = _ends_anywhere(rng, f, 4.0, margin=1.5)
    r = rng.uniform(0.2, 0.3)
    half = rng.uniform(0.7, 1.2) + robot
    opens = _unit(rng.uniform(-np.pi, np.pi))
    depth = rng.uniform(1.0, 2.0)
    # the bottom row far enough from the goal that none of its discs comes within CLEARANCE (else the
    # generator's clearance rule would drop them and hole the cup)
    cups = [_cup(goal - (CLEARANCE + r + robot + rng.uniform(0.05, 0.4)) * opens, opens, half, depth, r)]
    for _ in range(int(rng.integers(1, 3))):
        for _ in range(_MAX_DRAWS):  # drawn again where a disc would come near the start or the goal
            at = start + rng.uniform(0.3, 0.8) * (goal - start) + rng.uniform(-1.0, 1.0, 2)
            cup = _cup(at, _unit(rng.uniform(-np.pi, np.pi)), rng.uniform(0.6, 1.4), rng.uniform(1.0, 2.5), r)
            if all(_clear_of(c[:2], r, (start, goal), robot) for c in cup):
                cups.append(cup)
                break
    discs = np.concatenate(cups)
    box = ((0.5, f - 0.5), (0.5, f - 0.5))
    return start, goal, np.concatenate([discs, _clutter(rng, start, goal, robot, 4, box=box, avoid=discs)]), f


def _detour(rng, robot):
    """The start inside a long cup that opens away from the goal: the way out goes behind the start first;
    then 5 discs. Start and goal anywhere, 3-6 apart."""
    f = FIELD
    start, goal = _ends_anywhere(rng, f, 3.0, margin=2.5)
    ahead = (goal - start) / np.hypot(*(goal - start))
    half, depth = rng.uniform(0.8, 1.3) + robot, rng.uniform(2.0, 3.5)
    bottom = start + rng.uniform(0.7, 1.0) * ahead  # between the start and the goal
    cup = _cup(bottom, -ahead, half, depth, 0.3)
    box = ((0.5, f - 0.5), (0.5, f - 0.5))
    return start, goal, np.concatenate([cup, _clutter(rng, start, goal, robot, 5, box=box, avoid=cup)]), f


def _mixed(rng, robot):
    """Clutter, a wall with one gap across the way and a cup of any orientation; start and goal anywhere,
    at least 5 apart."""
    f = FIELD
    start, goal = _ends_anywhere(rng, f, 5.0)
    ahead = (goal - start) / np.hypot(*(goal - start))
    side = np.array([-ahead[1], ahead[0]])
    mid = start + rng.uniform(0.4, 0.6) * (goal - start)
    half = rng.uniform(3.0, 4.5)
    wall = _wall_with_doors(mid - half * side, mid + half * side, [(rng.uniform(0.15, 0.85), 1.0 + 2 * robot)])
    for _ in range(_MAX_DRAWS):  # drawn again where a disc would come near the start or the goal
        at = start + rng.uniform(0.2, 0.8) * (goal - start) + rng.uniform(-1.5, 1.5, 2)
        cup = _cup(at, _unit(rng.uniform(-np.pi, np.pi)), rng.uniform(0.6, 1.2), rng.uniform(1.0, 2.0), 0.25)
        if all(_clear_of(c[:2], 0.25, (start, goal), robot) for c in cup):
            break
    structures = np.concatenate([wall, cup])
    box = ((0.5, f - 0.5), (0.5, f - 0.5))
    return start, goal, np.concatenate([structures, _clutter(rng, start, goal, robot, 6, box=box, avoid=structures)]), f


def _scaled(rng, robot):
    """A field of side 5-40 (log-uniform), start and goal anywhere at least half a side apart, discs of radius
    0.15-0.5 and a wall with a gap, all scaled with the field; the disc count grows with its area (at most
    96)."""
    f = float(np.exp(rng.uniform(np.log(5.0), np.log(40.0))))
    k = f / FIELD
    start, goal = _ends_anywhere(rng, f, 0.5 * f, margin=0.1 * f)
    ahead = (goal - start) / np.hypot(*(goal - start))
    side = np.array([-ahead[1], ahead[0]])
    mid = start + rng.uniform(0.4, 0.6) * (goal - start)
    half = 0.3 * f
    gap = (rng.uniform(0.2, 0.8), (rng.uniform(0.9, 1.6) * k) + 2 * robot)
    wall = _wall_with_doors(mid - half * side, mid + half * side, [gap], 0.3 * k, 0.5 * k)
    n = int(min(96, round(10 * k * k)))
    box = ((0.05 * f, 0.95 * f), (0.05 * f, 0.95 * f))
    clutter = _clutter(rng, start, goal, robot, n, r_range=(0.15 * k, 0.5 * k), box=box, avoid=wall)
    return start, goal, np.concatenate([wall, clutter]), f


def _anywhere(rng, robot):
    """14 discs of radius 0.15-0.5 and a short wall across the way near the goal (the goal behind it);
    start and goal anywhere, at least 3 apart, in any direction."""
    f = FIELD
    start, goal = _ends_anywhere(rng, f, 3.0)
    ahead = (goal - start) / np.hypot(*(goal - start))
    side = np.array([-ahead[1], ahead[0]])
    at = goal - rng.uniform(0.8, 1.2) * ahead
    half = rng.uniform(1.0, 2.0)
    wall = _row(*(at - half * side), *(at + half * side), 0.25, 0.4)
    box = ((0.5, f - 0.5), (0.5, f - 0.5))
    return start, goal, np.concatenate([wall, _clutter(rng, start, goal, robot, 14, box=box, avoid=wall)]), f


for _family in (
    Family("clutter_low", "8 discs, radius 0.15-0.5, anywhere in the field", _clutter_family(8)),
    Family("clutter_mid", "14 discs, radius 0.15-0.5, anywhere in the field", _clutter_family(14)),
    Family("clutter_high", "22 discs, radius 0.15-0.5", _clutter_family(22)),
    Family("wall_gap", "a wall of discs across the field with 1-2 gaps of 0.9-1.6, plus 4 discs", _wall_gap),
    Family("narrow", "a thick wall with one passage 0.3-0.6 wider than the robot, plus 3 discs", _narrow),
    Family("u_trap", "a cup of discs opening towards the start (SSOD-like), plus 4 discs", _u_trap),
    Family("goal_cluster", "2-4 discs within 0.8-1.6 of the goal (GNRON-like), plus 8 discs", _goal_cluster),
    Family("points", "16 point obstacles (r = 0)", _points, robot_radius=0.25),
    Family("rooms", "2-9 walled rooms joined by doorways; start and goal in two of them", None, layout=_rooms),
    Family("maze", "a maze of 3 x 3 to 5 x 5 cells; the way turns 3-10 times", None, layout=_maze),
    Family("cups_any", "cups of any orientation and depth, one around the goal; ends anywhere", None, layout=_cups_any),
    Family("detour", "the start in a cup opening away from the goal: out behind the start first", None, layout=_detour),
    Family("mixed", "clutter, a wall with a gap and a cup; start and goal anywhere", None, layout=_mixed),
    Family(
        "scaled", "fields of side 5-40, discs and a gapped wall scaled with it; ends anywhere", None, layout=_scaled
    ),
    Family("anywhere", "14 discs and a short wall before the goal; start and goal anywhere", None, layout=_anywhere),
):
    register_family(_family)

# The families of the suites before issue 30 (start on x = 0, goal on x = 10): the evaluation suite of
# docs/any-map.md and the portfolio's training are drawn from these; ANY_MAP: the families added since.
CLASSIC = ("clutter_low", "clutter_mid", "clutter_high", "wall_gap", "narrow", "u_trap", "goal_cluster", "points")
ANY_MAP = ("rooms", "maze", "cups_any", "detour", "mixed", "scaled", "anywhere")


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
    if fam.layout is not None:
        start, goal, discs, field = fam.layout(rng, robot)
    else:
        assert fam.draw is not None  # a family has one of them (register_family)
        start = np.array([0.0, rng.uniform(2.0, 8.0)])
        goal = np.array([FIELD, rng.uniform(2.0, 8.0)])
        discs, field = fam.draw(rng, start, goal, robot), FIELD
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
        field=float(field),
    )


def generate(families, n: int, seed: int, robot_radius: float | None = None) -> list[World]:
    """``n`` worlds of each family in ``families`` (names), in order: family by family, index 0..n-1."""
    families = [families] if isinstance(families, str) else list(families)
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    return [generate_world(f, seed, i, robot_radius) for f in families for i in range(n)]
