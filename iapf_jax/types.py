"""Pytrees and codes shared by the whole package.

``Params`` and ``Env`` hold traced arrays (gains, goal, obstacles); ``Options``
holds static settings (loop bounds, method, what to record) and is hashable so it
can be a ``static_argnames`` argument of ``jax.jit``.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import NamedTuple, Optional

import jax
import jax.numpy as jnp

Array = jax.Array


class Status(enum.IntEnum):
    """Outcome of one planner run (the ``status`` field of :class:`Result`)."""

    RUNNING = 0  # only ever seen inside the loop
    REACHED = 1  # a visited point lies within ``tol`` of the goal
    TRAPPED = 2  # no net progress over a window (see ``Options.trap_window``)
    COLLIDED = 3  # a visited point lies on or inside an obstacle
    MAX_STEPS = 4  # ``Options.max_steps`` moves without any of the above


class Params(NamedTuple):
    """Gains of one run; every field is a scalar array (or a float).

    Attributes:
      xi: attractive gain (eq 1 / eq 16).
      eta: repulsive gain (eqs 3, 14).
      r: influence radius of an obstacle (eqs 3, 14, 20).
      m: steepness of the sigmoid switch (eq 14); I-APF only.
      n_aux: the ``n`` of eq 18 (auxiliary force v); Table I's column n.
      n_adapt: the ``n`` of eq 20 (adaptive radius); 1 reproduces the paper.
      c: step length (eqs 10-11).
      tol: goal tolerance; the run stops at the first point closer than this.
    """

    xi: Array | float = 0.15
    eta: Array | float = 2.0
    r: Array | float = 4.0
    m: Array | float = 0.1
    n_aux: Array | float = 3.0
    n_adapt: Array | float = 1.0
    c: Array | float = 0.01
    tol: Array | float = 0.01


# The gains of Params (the fields that are not step length or tolerance): what a
# sweep may vary, tuning may tune and a config must keep non-negative.
GAINS = ("xi", "eta", "r", "m", "n_aux", "n_adapt")


class Env(NamedTuple):
    """The world of one run (the start point is passed separately).

    Attributes:
      goal: (2,) goal position.
      obstacles: (N, 2) obstacle centres.
      obstacle_radius: (N,) obstacle radii; distances are measured to the
        surface. Zero is the paper's point obstacle.
      robot_radius: () robot radius, used for collision checks only.
    """

    goal: Array
    obstacles: Array
    obstacle_radius: Array
    robot_radius: Array


def make_env(goal, obstacles, obstacle_radius=None, robot_radius=0.0, dtype=None) -> Env:
    """Builds an :class:`Env` from array-likes.

    Args:
      goal: (2,) goal position.
      obstacles: (N, 2) centres.
      obstacle_radius: (N,) radii, or None for point obstacles.
      robot_radius: scalar robot radius.
      dtype: float dtype; default: JAX's default float dtype.
    """
    dtype = dtype or jnp.zeros(()).dtype
    obstacles = jnp.asarray(obstacles, dtype).reshape(-1, 2)
    if obstacle_radius is None:
        obstacle_radius = jnp.zeros(obstacles.shape[0], dtype)
    return Env(
        goal=jnp.asarray(goal, dtype).reshape(2),
        obstacles=obstacles,
        obstacle_radius=jnp.asarray(obstacle_radius, dtype).reshape(obstacles.shape[0]),
        robot_radius=jnp.asarray(robot_radius, dtype),
    )


@dataclasses.dataclass(frozen=True)
class Options:
    """Static settings of a run (hashable; pass as a static argument to jit).

    Attributes:
      method: ``"iapf"`` (sigmoid repulsion, adaptive r_i/eta_i, aux force v) or
        ``"tapf"`` (the traditional APF of eqs 1-11).
      aux: add the auxiliary force v of eq 18 (I-APF only).
      force: ``"grad"`` (forces are ``-jax.grad`` of the potential, the reading
        that reproduces Table III) or ``"eq22"`` (the paper's printed closed
        form, kept for comparison; I-APF only).
      max_steps: most moves of one run.
      trap_window: the trapped test runs every ``trap_window`` moves ...
      trap_ratio: ... and fires when the robot's net displacement over that
        window is below ``trap_ratio * trap_window * c`` (a robot oscillating in
        place, or settled, nets ~0; one walking a smooth path nets ~window * c).
      record: also return the trajectory and the force trace.
      obstacle_loop: how the sum over obstacles is written (the same function;
        a speed trade-off only): ``"auto"`` (default), a Python loop over the
        obstacles up to 32 of them, one op on the (N, 2) array above (compile
        time grows with the unrolled count); ``"unrolled"``; ``"vectorized"``.
        Measured on a 2-core CPU (docs/performance.md): in ``plan_batch`` the
        unrolled form is about 2x faster for E6's 12 obstacles.
      loop: the loop kind (same status, steps and metrics; a transform trade-off):
        ``"while"``: ``lax.while_loop``, stops at the outcome; jit, vmap and
        forward mode (``jvp``/``jacfwd``) only.
        ``"scan"``: ``lax.scan`` over ``max_steps + 1`` iterations with a done
        mask; also reverse mode (``grad``/``vjp``/``jacrev``), storing every
        step's residuals (memory grows with ``max_steps``).
        ``"checkpointed"``: the same scan as sqrt(max_steps + 1) blocks of
        sqrt(max_steps + 1) checkpointed steps; reverse mode in memory that
        grows like sqrt(max_steps), for one extra forward pass.
        The scan kinds always run all ``max_steps + 1`` iterations, so set
        ``max_steps`` to the expected step count plus a margin.
    """

    method: str = "iapf"
    aux: bool = True
    force: str = "grad"
    max_steps: int = 5000
    trap_window: int = 100
    trap_ratio: float = 0.1
    record: bool = False
    obstacle_loop: str = "auto"
    loop: str = "while"

    def __post_init__(self):
        if self.method not in ("iapf", "tapf"):
            raise ValueError(f"method must be 'iapf' or 'tapf', got {self.method!r}")
        if self.force not in ("grad", "eq22"):
            raise ValueError(f"force must be 'grad' or 'eq22', got {self.force!r}")
        if self.obstacle_loop not in ("auto", "unrolled", "vectorized"):
            raise ValueError(f"obstacle_loop must be auto|unrolled|vectorized, got {self.obstacle_loop!r}")
        if self.loop not in ("while", "scan", "checkpointed"):
            raise ValueError(f"loop must be while|scan|checkpointed, got {self.loop!r}")
        if self.max_steps < 1 or self.trap_window < 1:
            raise ValueError("max_steps and trap_window must be positive")


class Result(NamedTuple):
    """Outcome and metrics of one run.

    Attributes:
      status: () int32 :class:`Status` code.
      steps: () int32 number of moves.
      e_rg: () distance from the final position to the goal (eq 24).
      d_trav: () sum of the move lengths (eq 23).
      min_clearance: () smallest distance from a visited point to an obstacle
        surface, less the robot radius (inf without obstacles).
      final: (2,) final position.
      trajectory: (max_steps + 1, 2) visited points, padded with the final
        position after ``steps``; None unless ``Options.record``.
      forces: (max_steps, 4) per move: F_x, F_y, v, F_ynew (eqs 16-19), zero
        after ``steps``; None unless ``Options.record``.
    """

    status: Array
    steps: Array
    e_rg: Array
    d_trav: Array
    min_clearance: Array
    final: Array
    trajectory: Optional[Array] = None
    forces: Optional[Array] = None
