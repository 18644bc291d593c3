"""Pytrees, codes and bounds shared by the whole package.

``Params`` and ``Env`` hold traced arrays (gains, goal, obstacles); ``Options``
holds static settings (loop bounds, method, what to record) and is hashable so it
can be a static argument of ``jax.jit``; ``Problem`` bundles one start, its
params and env (a pytree whose name and step limit are static).
"""

from __future__ import annotations

import dataclasses
import enum
import math
import numbers
from typing import Any, Literal, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "Array",
    "ArrayLike",
    "Engine",
    "Env",
    "ForceKind",
    "GAINS",
    "LoopKind",
    "MAX_STEPS_LIMIT",
    "ObstacleLoop",
    "Options",
    "POSITIVE",
    "Params",
    "Precision",
    "Problem",
    "Result",
    "Status",
    "as_dtype",
    "check_params",
    "finite_in",
    "literal_values",
    "param_bound_error",
    "precision_error",
    "run_dtype",
]

Array = jax.Array
# What a pytree leaf may hold where it enters: a JAX or NumPy array, or a Python number.
ArrayLike = jax.typing.ArrayLike

ForceKind = Literal["grad", "eq22"]
ObstacleLoop = Literal["auto", "unrolled", "vectorized", "culled"]
LoopKind = Literal["while", "scan", "checkpointed"]
Engine = Literal["pool", "vmap"]
Precision = Literal["float32", "float64"]


class Status(enum.IntEnum):
    """Outcome of one planner run (the ``status`` field of :class:`Result`).

    ``Status.REACHED.label`` is the lowercase name used in tables and JSON;
    ``Status.from_label("reached")`` is its inverse.
    """

    RUNNING = 0  # only ever seen inside the loop
    REACHED = 1  # a visited point lies within ``tol`` of the goal
    TRAPPED = 2  # no net progress over a window (see ``Options.trap_window``)
    COLLIDED = 3  # a visited point lies on or inside an obstacle
    MAX_STEPS = 4  # ``Options.max_steps`` moves without any of the above
    INVALID = 5  # a non-finite position or force (NaN/inf input, or an overflow): never counts as reached

    @property
    def label(self) -> str:
        """The lowercase name (``"reached"``, ``"max_steps"``, ...)."""
        return self.name.lower()

    @classmethod
    def labels(cls) -> tuple[str, ...]:
        """Every label, indexed by code."""
        return tuple(s.label for s in cls)

    @classmethod
    def codes(cls, labels) -> np.ndarray:
        """(R,) labels -> (R,) int8 codes; -1 for a string that is no status."""
        labels = np.asarray(labels)
        codes = np.full(labels.shape, -1, np.int8)
        for s in cls:
            codes[labels == s.label] = s
        return codes

    @classmethod
    def from_label(cls, label: str) -> Status:
        """The status of a label; ValueError for an unknown one."""
        try:
            return cls[label.upper()]
        except KeyError:
            raise ValueError(f"unknown status {label!r} (statuses: {', '.join(cls.labels())})") from None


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

    The defaults are for a first own map in the paper's 10 x 10 field: I-APF with them reached the goal in
    95% of 180 random worlds of 8-14 discs and goal clusters (``benchmarks/defaults.py``; the former
    defaults, xi 0.15, eta 2, m 0.1, in 1%: a switch that soft leaves the repulsion on everywhere). The
    paper's environments keep their own gains (``configs/paper``); for arbitrary maps use
    :func:`~iapf_jax.portfolio.plan_portfolio` (``iapf run --planner best``).
    """

    xi: Array | float = 0.5
    eta: Array | float = 0.5
    r: Array | float = 4.0
    m: Array | float = 6.0
    n_aux: Array | float = 3.0
    n_adapt: Array | float = 1.0
    c: Array | float = 0.01
    tol: Array | float = 0.01


# The gains of Params (the fields that are not step length or tolerance): what a
# sweep may vary, tuning may tune and a config must keep non-negative.
GAINS = ("xi", "eta", "r", "m", "n_aux", "n_adapt")
# Fields that must be strictly positive (a zero step, tolerance or radius has no meaning).
POSITIVE = ("r", "c", "tol")


# Largest Options.max_steps: the step counter is int32 and a run visits max_steps + 1 points.
MAX_STEPS_LIMIT = 2**31 - 2


def finite_in(value: float, dtype) -> bool:
    """Whether ``value`` is finite once cast to the float ``dtype`` (1e39 is not, in float32)."""
    with np.errstate(over="ignore", invalid="ignore"):
        return bool(np.isfinite(np.asarray(value, np.float64).astype(np.dtype(dtype))))


def precision_error(value: float, dtype, positive: bool = False) -> str | None:
    """Why ``value`` cannot be used in the float ``dtype`` (None when it can).

    It overflows there (1e39 in float32), or, for a ``positive`` quantity, it
    rounds to 0 there. The one statement of this rule, for configs and sweep axes.
    """
    dtype = np.dtype(dtype)
    if not finite_in(value, dtype):
        return f"{value:g} overflows {dtype.name} (largest {float(np.finfo(dtype).max):.3g})"
    if positive and value > 0 and dtype.type(value) == 0:
        return f"{value:g} rounds to 0 in {dtype.name} (it must be > 0)"
    return None


def param_bound_error(name: str, value: float) -> str | None:
    """Why ``value`` is out of bounds for the :class:`Params` field ``name`` (None when it is fine).

    The one statement of the bounds, used by configs and sweep axes alike.
    """
    if not math.isfinite(value):
        return f"{name} must be finite, got {value!r}"
    if name in POSITIVE and value <= 0:
        return f"{name} must be > 0, got {value}"
    if name in GAINS and value < 0:
        return f"{name} must be >= 0, got {value}"
    return None


class Env(NamedTuple):
    """The world of one run (the start point is passed separately).

    Attributes:
      goal: (2,) goal position.
      obstacles: (N, 2) obstacle centres.
      obstacle_radius: (N,) obstacle radii; distances are measured to the
        surface. Zero is the paper's point obstacle.
      robot_radius: () robot radius, used for collision checks only.
      obstacle_mask: (N,) bool, True for a real obstacle; None (the default):
        all are real. A False entry contributes exactly nothing (no repulsion,
        no clearance), so worlds of different sizes can be padded to one N
        (:func:`~iapf_jax.layout.pad_env`) and batched (:func:`~iapf_jax.layout.stack_envs`).
      velocity, times, waypoints, dt: moving obstacles (docs/dynamic.md; all None: a static world, the
        program and bits of before). Disc i is at ``waypoints[i]`` (P, 2) at ``times[i]`` (P,), linear in
        between and held before the first and after the last, plus ``velocity[i] * t``; ``obstacles`` is
        where the discs are at t = 0. Time advances by ``dt`` per planner step (the robot's speed is c / dt).
        Build them with :func:`~iapf_jax.layout.make_env`.
    """

    goal: Array
    obstacles: Array
    obstacle_radius: Array
    robot_radius: Array
    obstacle_mask: Array | None = None
    velocity: Array | None = None  # (N, 2)
    times: Array | None = None  # (N, P)
    waypoints: Array | None = None  # (N, P, 2)
    dt: Array | None = None  # ()

    @property
    def moving(self) -> bool:
        """Whether any field of moving obstacles is set (static: the program of a static world)."""
        return self.velocity is not None or self.waypoints is not None


def check_params(params: Params, batch: int | None = None) -> None:
    """ValueError unless every leaf of ``params`` is a scalar (or, with ``batch``, a (batch,) array)."""
    if not isinstance(params, Params):
        raise ValueError(f"params must be a Params, got {type(params).__name__}")
    for name, x in zip(Params._fields, params):
        shape = jnp.shape(x)
        if shape == () or (batch is not None and shape == (batch,)):
            continue
        if batch is None:
            raise ValueError(
                f"params.{name} must be a scalar, got shape {shape}; for a batch of gains use plan_batch "
                "(or jax.vmap(plan))"
            )
        raise ValueError(f"params.{name} must be a scalar or have shape ({batch},), got {shape}")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Problem:
    """One planning problem: a pytree of ``start``, ``params`` and ``env``.

    ``name`` and ``max_steps`` are static (metadata of the pytree), so a
    ``Problem`` can be passed through ``jax.jit``/``jax.tree.map`` whole.

    Attributes:
      start: (2,) start.
      params: :class:`Params`.
      env: :class:`Env`.
      name: a short name (a config file's stem).
      max_steps: the step limit (a static setting, so kept apart from params).
    """

    start: Any
    params: Params
    env: Env
    name: str = dataclasses.field(default="problem", metadata={"static": True})
    max_steps: int = dataclasses.field(default=5000, metadata={"static": True})


@dataclasses.dataclass(frozen=True)
class Options:
    """Static settings of a run (hashable; pass as a static argument to jit).

    Attributes:
      method: a registered method (:data:`iapf_jax.potentials.METHODS`):
        ``"iapf"`` (sigmoid repulsion, adaptive r_i/eta_i, aux force v) or
        ``"tapf"`` (the traditional APF of eqs 1-11).
      aux: add the auxiliary force v of eq 18 (methods that have one).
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
        a speed trade-off only): ``"auto"`` (default) unrolls it up to
        :data:`iapf_jax.potentials.UNROLL_MAX` obstacles and is one op on the
        (N, 2) array above; ``"unrolled"``; ``"vectorized"``. ``"culled"`` is
        not the same function: each run sums over its ``cull_k`` obstacles
        nearest the point where it last chose them, every ``cull_every`` moves
        (a neighbour list; the farther ones' terms are dropped, an error
        measured in docs/any-map.md, "The obstacle cull"), and its clearance is
        the least of theirs and a bound on the others' (the (k+1)-th distance
        at the choice less the way since), so no collision is missed, but a
        run whose bound reaches 0 stops COLLIDED though no disc may be hit:
        keep ``cull_every * c`` below the (k+1)-th distance (the portfolio's
        c <= 0.2 and 8 moves: 1.6). With at most ``cull_k`` obstacles it is
        ``"auto"``. The paper's method keeps the full sum unless asked.
      cull_k, cull_every: the neighbour list of ``obstacle_loop="culled"``.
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
    force: ForceKind = "grad"
    max_steps: int = 5000
    trap_window: int = 100
    trap_ratio: float = 0.1
    record: bool = False
    obstacle_loop: ObstacleLoop = "auto"
    loop: LoopKind = "while"
    cull_k: int = 16
    cull_every: int = 8

    def __post_init__(self):
        _one_of("force", self.force, ForceKind)
        _one_of("obstacle_loop", self.obstacle_loop, ObstacleLoop)
        _one_of("loop", self.loop, LoopKind)
        if not isinstance(self.method, str):
            raise ValueError(f"method must be a method name, got {self.method!r}")
        for name in ("max_steps", "trap_window", "cull_k", "cull_every"):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral):
                raise ValueError(f"{name} must be an integer, got {type(v).__name__} {v!r}")
            object.__setattr__(self, name, int(v))  # a NumPy integer too, as a plain (hashable, equal) int
        if not 1 <= self.max_steps <= MAX_STEPS_LIMIT:
            raise ValueError(f"max_steps must be in 1..{MAX_STEPS_LIMIT} (an int32 step count), got {self.max_steps}")
        for name in ("trap_window", "cull_k", "cull_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        tr = self.trap_ratio
        if isinstance(tr, (bool, np.bool_)) or not isinstance(tr, numbers.Real) or not math.isfinite(tr) or tr < 0:
            raise ValueError(f"trap_ratio must be a finite number >= 0, got {tr!r}")
        object.__setattr__(self, "trap_ratio", float(tr))
        for name in ("aux", "record"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")


def literal_values(kind) -> tuple[str, ...]:
    """The strings a ``Literal`` type admits (``literal_values(LoopKind)``)."""
    return tuple(kind.__args__)


def _one_of(name: str, value, kind) -> None:
    allowed = literal_values(kind)
    if value not in allowed:
        raise ValueError(f"{name} must be one of {'|'.join(allowed)}, got {value!r}")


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


def run_dtype(start):
    """The float dtype a run from ``start`` runs in: ``start``'s own, else JAX's default float (no conversion)."""
    dtype = jnp.result_type(start)
    return dtype if jnp.issubdtype(dtype, jnp.floating) else jnp.zeros(()).dtype


def as_dtype(start, params: Params, env: Env) -> tuple[Array, Params, Env]:
    """Casts ``start``, ``params`` and ``env`` to one float dtype: ``start``'s, else JAX's default float.

    The dtype rule of every entry point (``plan``, ``plan_batch``, metrics).
    """
    start = jnp.asarray(start)
    dtype = run_dtype(start)

    def cast(x):
        return jnp.asarray(x, dtype)

    return cast(start), jax.tree.map(cast, params), jax.tree.map(cast, env)
