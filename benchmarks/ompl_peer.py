"""OMPL (``pip install ompl``) as the sampling-planner peer of the suite benchmark.

The collision model is the suite's: a state is valid when it is outside every
disc inflated by the robot radius (clearance > 0), and a motion is valid when
the whole segment is (the exact segment-disc test, the same arithmetic as
``iapf_jax.collision``), not checked at sampled points along it. OMPL's Python
bindings (nanobind) take the state validity checker as a Python callable and
let a Python class override ``MotionValidator.checkMotion``; there is no
compiled checker for discs short of a C++ extension, so both run in Python
(:data:`CHECKER` says so in the results).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

try:
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou
except ImportError:  # the benchmark says how to install it
    ob = og = ou = None

CHECKER = (
    "Python StateValidityChecker + Python exact segment-disc MotionValidator (no compiled checker in ompl's bindings)"
)
TERMINATION = "timedPlannerTerminationCondition"  # what solve() gets (docs/suite.md)
# The state space: the field with room around it for a detour past a wall's end.
BOUNDS = ((-2.0, 12.0), (-4.0, 14.0))


@dataclasses.dataclass
class OmplResult:
    solved: bool  # an exact solution was found in the budget
    path: np.ndarray  # (K, 2), start first; (0, 2) if none
    seconds: float  # solve + simplify


def available() -> bool:
    return ob is not None


def _checkers(discs: np.ndarray):
    """(state validity, motion validity) Python callables for (N, 3) [x, y, inflated r] discs."""
    cx, cy, rr = discs[:, 0].tolist(), discs[:, 1].tolist(), (discs[:, 2] ** 2).tolist()
    obs = list(zip(cx, cy, rr))

    def valid(s) -> bool:
        x, y = s[0], s[1]
        for ox, oy, r2 in obs:
            dx, dy = x - ox, y - oy
            if dx * dx + dy * dy <= r2:
                return False
        return True

    def motion(ax, ay, bx, by) -> bool:
        dx, dy = bx - ax, by - ay
        dd = dx * dx + dy * dy
        for ox, oy, r2 in obs:
            wx, wy = ox - ax, oy - ay
            t = (wx * dx + wy * dy) / dd if dd > 0 else 0.0
            t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
            px, py = wx - t * dx, wy - t * dy
            if px * px + py * py <= r2:
                return False
        return True

    return valid, motion


def plan(
    start, goal, obstacles: np.ndarray, robot_radius: float, planner: str, budget_s: float, tol: float
) -> OmplResult:
    """One plan: ``planner`` "rrtconnect" (first solution, then simplifySolution) or "rrtstar" (the whole budget)."""
    discs = np.asarray(obstacles, float).reshape(-1, 3).copy()
    discs[:, 2] += robot_radius
    discs = discs[discs[:, 2] > 0]
    valid, motion = _checkers(discs)

    class SegmentValidator(ob.MotionValidator):
        def checkMotion(self, s1, s2, *rest):  # noqa: N802 (OMPL's name)
            return motion(s1[0], s1[1], s2[0], s2[1])

    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    for k, (lo, hi) in enumerate(BOUNDS):
        bounds.setLow(k, lo)
        bounds.setHigh(k, hi)
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    ss.setStateValidityChecker(valid)
    si = ss.getSpaceInformation()
    validator = SegmentValidator(si)
    si.setMotionValidator(validator)
    s, g = space.allocState(), space.allocState()
    s[0], s[1] = float(start[0]), float(start[1])
    g[0], g[1] = float(goal[0]), float(goal[1])
    ss.setStartAndGoalStates(s, g, tol)
    ss.setPlanner(og.RRTConnect(si) if planner == "rrtconnect" else og.RRTstar(si))
    t = time.perf_counter()
    # a timed termination condition, as the compiled peer: Planner::solve(double t) starts a watchdog
    # thread whenever t >= 1 s (the row then times the thread too)
    status = ss.solve(ob.timedPlannerTerminationCondition(budget_s))
    solved = ss.haveExactSolutionPath()
    if solved and planner == "rrtconnect":
        ss.simplifySolution()
    seconds = time.perf_counter() - t
    del status
    if not ss.haveSolutionPath():
        return OmplResult(False, np.empty((0, 2)), seconds)
    p = ss.getSolutionPath()
    pts = np.array([[p.getState(i)[0], p.getState(i)[1]] for i in range(p.getStateCount())], float)
    return OmplResult(bool(solved), pts, seconds)


def setup(seed: int) -> None:
    """Once per process, before any plan: OMPL's seed (it can be set only before its first sample), errors-only log."""
    ou.setLogLevel(ou.LOG_ERROR)
    ou.RNG.setSeed(seed)
