"""The portfolio's settings (:class:`PortfolioOptions`, :class:`PortfolioBatch`) and its result."""

from __future__ import annotations

import dataclasses
import math
import numbers
from typing import NamedTuple, get_args

import jax
import numpy as np

from ..layout import is_per_world
from ..shortcut import DEFAULT_PASSES, DEFAULT_SIZE
from ..types import GAINS, Env, ObstacleLoop, Options, Params, Status
from ..util import finite_or_none

__all__ = ["GUIDE", "LED", "PORTFOLIO_MARGIN", "PortfolioBatch", "PortfolioOptions", "PortfolioResult"]


class PortfolioResult(NamedTuple):
    """The winner of each of W worlds (NumPy arrays).

    Attributes:
      status: (W,) int32: REACHED when a collision-free path was found (a
        reached run's shortcut, or its own path checked segment by segment);
        COLLIDED when runs reached the goal but no collision-free path came of
        them; else the status of gain set 0's run.
      points: (W, size, 2) the winning polyline (shortcut, or the run's own
        path resampled when shortcutting could not improve it), start first,
        its last point within tol of the goal; the rest repeats the last point
        (zeros where no path was found).
      n_points: (W,) int32 vertices of the polyline.
      length: (W,) polyline length (inf when no path was found).
      d_trav: (W,) the winning run's own path length (D_trav).
      winner: (W,) int32 index of the winning gain set (-1: none reached; :data:`LED` / :data:`GUIDE`: the
        coarse guide's answer, ``PortfolioOptions(guide=True)``).
      reached: (W, K) bool: which gain sets reached the goal.
      steps: (W, K) int32 steps of every run.
      final: (W, K, 2) the final point of every run, in the world (a mirrored run's reflected back).
      clearance: (W,) float64 the least clearance of the polyline, every segment measured exactly
        (:func:`~iapf_jax.collision.host_clearance`): at least ``PortfolioOptions.margin`` wherever a
        path was found; inf with no obstacles, nan where no path was found.
    """

    status: np.ndarray
    points: np.ndarray
    n_points: np.ndarray
    length: np.ndarray
    d_trav: np.ndarray
    winner: np.ndarray
    reached: np.ndarray
    steps: np.ndarray
    final: np.ndarray
    clearance: np.ndarray

    def path(self, i: int) -> np.ndarray:
        """(n_points[i], 2) the polyline of world ``i`` (empty where no path was found)."""
        return np.asarray(self.points[i][: int(self.n_points[i])])

    def record(self, i: int, goal, gains: Params, mirror) -> dict:
        """A JSON-ready summary of world ``i``: status label, steps, E_rg, D_trav, length, the winning
        gain set and whether it ran mirrored, the final point (None where not finite or no set won).
        Without a path, steps and the final point are gain set 0's run's (whose status is reported); a
        path of the coarse guide (``guide``: ``"field"`` or ``"polyline"``) has no gain set and no steps.

        Args:
          goal: (2,) the world's goal.
          gains, mirror: the gain sets (a Params of (K,) arrays) and (K,) flags the portfolio ran.
        """
        poly = self.path(i)
        won = int(self.winner[i])
        final = poly[-1] if len(poly) else self.final[i, 0]  # no path: where gain set 0's run ended
        found = won >= 0 or len(poly) > 0  # a gain set's path, or the coarse guide's (winner LED or GUIDE)
        return {
            "status": Status(int(self.status[i])).label,
            "steps": int(self.steps[i, won]) if won >= 0 else None if found else int(self.steps[i, 0]),
            "e_rg": finite_or_none(np.hypot(*(final - np.asarray(goal)))) if found else None,
            "d_trav": finite_or_none(self.d_trav[i]),
            "length": finite_or_none(self.length[i]),
            "gains": {k: float(np.asarray(getattr(gains, k))[won]) for k in _RECORD_GAINS} if won >= 0 else None,
            "mirrored": bool(np.asarray(mirror)[won]) if won >= 0 else None,
            "guide": {LED: "field", GUIDE: "polyline"}.get(won),
            "final": [float(final[0]), float(final[1])],
            "min_clearance": finite_or_none(self.clearance[i]) if found else None,
        }


# ``PortfolioResult.winner`` of an answer of the coarse guide (:mod:`.guided`): the field led along the
# guide, the guide's own polyline.
LED, GUIDE = -2, -3

# The gain-set fields a record names: the gains and the step length.
_RECORD_GAINS = (*GAINS, "c")


# The portfolio's default clearance margin (PortfolioOptions.margin).
PORTFOLIO_MARGIN = 0.1


@dataclasses.dataclass(frozen=True)
class PortfolioOptions:
    """Settings of :func:`~iapf_jax.portfolio.plan_portfolio` (static).

    Attributes:
      top: reached runs per world shortcut (the shortest by D_trav);
        the default, 4, is at least the 3 sets of the default portfolio, so
        every reached run is, as it was trained.
      size, passes: the shortcut's (:func:`iapf_jax.shortcut.shortcut`); every
        candidate gets the first pass, and only each world's shortest after it
        the further ``passes - 1`` (:func:`iapf_jax.shortcut.refine`).
      margin: the least clearance of the answer: every segment of the path keeps more than this from
        every disc's surface plus the robot radius (a shortcut's segments are tested with it, a run's
        own path is checked with it; ``PortfolioResult.clearance`` measures it). The default,
        :data:`PORTFOLIO_MARGIN` = 0.1, is 1% of the 10 x 10 field of the paper and of the suite:
        on 280 suite worlds it cost 0.6% of path length on average (14% at most) and no world its path
        (docs/any-map.md, "The clearance margin"). A world of another scale wants its own.
        It is an argument of the compiled programs, not part of them: another margin compiles nothing.
      shortcut: False keeps the runs' own paths (resampled to ``size`` points).
      guide: True: where the portfolio found no path, or one longer than ``guide_long`` times the
        straight line, the coarse guide is tried (:func:`iapf_jax.portfolio.guided.guide_pass`: the field
        led along a grid path among the inflated discs, and that path itself, both shortcut at the
        margin); the shortest collision-free answer is kept. ``iapf run --planner best`` sets it.
      guide_long: the length / straight-line ratio above which a found path is tried against the guide.
    """

    top: int = 4
    size: int = DEFAULT_SIZE
    passes: int = DEFAULT_PASSES
    margin: float = PORTFOLIO_MARGIN
    shortcut: bool = True
    guide: bool = False
    guide_long: float = 1.25

    def __post_init__(self):
        for name in ("top", "size", "passes"):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral):
                raise ValueError(f"PortfolioOptions: {name} must be an integer, got {type(v).__name__} {v!r}")
            object.__setattr__(self, name, int(v))  # a NumPy integer too, as a plain (hashable) int
        if self.top < 1 or self.passes < 1 or self.size < 2:
            raise ValueError(
                f"PortfolioOptions: top and passes must be >= 1 and size >= 2, got top={self.top}, "
                f"passes={self.passes}, size={self.size}"
            )
        m = self.margin
        if isinstance(m, (bool, np.bool_)) or not isinstance(m, numbers.Real) or not math.isfinite(m) or m < 0:
            raise ValueError(f"PortfolioOptions: margin must be a finite number >= 0, got {m!r}")
        if not isinstance(self.guide, (bool, np.bool_)):
            raise ValueError(f"PortfolioOptions: guide must be True or False, got {self.guide!r}")
        g = self.guide_long
        if isinstance(g, (bool, np.bool_)) or not isinstance(g, numbers.Real) or not math.isfinite(g) or g < 1:
            raise ValueError(f"PortfolioOptions: guide_long must be a finite number >= 1, got {g!r}")
        object.__setattr__(self, "margin", float(m))
        if not isinstance(self.shortcut, bool):
            raise ValueError(f"PortfolioOptions: shortcut must be True or False, got {self.shortcut!r}")


@dataclasses.dataclass(frozen=True)
class PortfolioBatch:
    """How the portfolio lays its runs out over pools, devices and calls (the same result whatever they
    are, but for ``few_loop``'s rounding; speed and memory trade-offs, measured in docs/any-map.md, "The
    gain portfolio").

    Attributes:
      runs_per_device: on CPU host devices a batch is split over the devices from this many runs per
        device (``plan_batch``'s own rule, 256, is for short runs; a portfolio's are long).
      lanes, wide_from: pool width per device: ``lanes[0]``, or ``lanes[1]`` from ``wide_from`` runs
        per device (narrow pools refill; a wide pool waits for its slowest run).
      trace_segment: steps per block of the batch's trace (:func:`~iapf_jax.batch.plan_batch_traced`).
      trace_blocks_per_run: trace blocks per run on average ...
      trace_max_blocks: ... and at most this many per device; a run whose blocks did not fit is
        recorded again (:func:`~iapf_jax.batch.record.record`).
      max_worlds: most worlds per batch (each batch's paths fit its trace); more are planned in pieces.
      buckets: obstacle counts worlds are padded to, each bucket planned apart (a padded obstacle
        costs as much as a real one).
      few: a call of at most this many worlds is laid out in one shape per obstacle bucket, so that
        a new map of another obstacle count or path length runs the programs compiled for the last
        one (what ``iapf run --planner best`` and ``iapf serve`` meet): its obstacles padded to their
        bucket, its paths read from the trace in one chunk of at least ``few_points`` positions,
        its shortcuts with every obstacle slot (the same result as without, in one obstacle loop; larger
        batches pay for no padding).
      few_points: see ``few``.
      few_loop: the obstacle loop (:attr:`~iapf_jax.Options.obstacle_loop`) of such a call's runs where
        the options say ``"auto"``: a few worlds run in milliseconds either way, and the unrolled loop
        of up to 32 obstacles costs seconds of tracing and compiling in a fresh process (30 discs, empty
        cache: 13.4 s -> 8.3 s, ``benchmarks/latency.py``). The same function; sums in another order.
    """

    runs_per_device: int = 32
    lanes: tuple[int, int] = (16, 32)
    wide_from: int = 256
    trace_segment: int = 16
    trace_blocks_per_run: int = 16
    trace_max_blocks: int = 1 << 18
    max_worlds: int = 8192
    buckets: tuple[int, ...] = (8, 16, 32, 64, 128, 256)
    few: int = 16
    few_points: int = 1024
    few_loop: ObstacleLoop = "vectorized"

    def __post_init__(self):
        if self.few_loop not in get_args(ObstacleLoop):
            raise ValueError(f"PortfolioBatch: few_loop must be one of {get_args(ObstacleLoop)}, got {self.few_loop!r}")

    def run_options(self, options: Options, w: int) -> Options:
        """The runs' options for a call of ``w`` worlds (``few_loop`` for a few, where ``options`` say auto)."""
        if w <= self.few and options.obstacle_loop == "auto":
            return dataclasses.replace(options, obstacle_loop=self.few_loop)
        return options

    def bucket(self, n: int) -> int:
        """The obstacle count ``n`` obstacles are padded to: the first bucket that holds them, else ``n``."""
        return next((b for b in self.buckets if b >= n), n)

    def devices(self, runs: int):
        """The devices a batch of ``runs`` runs is split over (None: ``plan_batch``'s own choice)."""
        devs = jax.devices()
        split = len(devs) > 1 and devs[0].platform == "cpu" and runs >= self.runs_per_device * len(devs)
        return tuple(devs) if split else None

    def pool_lanes(self, runs_per_device: int) -> int:
        """Pool width per device of a batch of ``runs_per_device`` runs per device."""
        return self.lanes[runs_per_device >= self.wide_from]

    def capacity(self, runs_per_device: int) -> int:
        """Trace blocks per device of a batch of ``runs_per_device`` runs per device."""
        return min(runs_per_device * self.trace_blocks_per_run, self.trace_max_blocks)

    def split(self, env: Env, w: int) -> list[tuple[np.ndarray, int]]:
        """(world indices, obstacle count) per bucket of the W worlds of ``env`` (real obstacles first in
        every world), each bucket cut in pieces of at most ``max_worlds``."""
        return [
            (rows[lo : lo + self.max_worlds], n)
            for rows, n in self.group(env, w)
            for lo in range(0, len(rows), self.max_worlds)
        ]

    def group(self, env: Env, w: int) -> list[tuple[np.ndarray, int]]:
        """(world indices, obstacle count) per bucket of worlds (real obstacles first in every world)."""
        if not is_per_world(env, w) or env.obstacle_mask is None:
            return [(np.arange(w), int(np.shape(env.obstacles)[-2]))]
        mask = np.asarray(env.obstacle_mask)
        n_max = mask.shape[1]
        if not np.all(np.sort(~mask, axis=1, kind="stable") == ~mask):  # padding not last: keep one group
            return [(np.arange(w), n_max)]
        real = mask.sum(axis=1)
        size = np.array([min(next((b for b in self.buckets if b >= r), n_max), n_max) for r in real])
        return [(np.flatnonzero(size == s), int(s)) for s in np.unique(size)]
