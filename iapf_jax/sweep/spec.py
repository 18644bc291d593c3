"""What a sweep varies: its axes (grid and random), their grammar, the run order and the chunks.

A sweep is the cartesian product of its :class:`Grid` axes, times a block of
joint :class:`Random` samples, for each of one or more problems. Run ``k`` of
a problem is row ``k`` of that product, with the last grid axis varying fastest
and the random samples innermost; the global run id is ``case * runs_per_case + k``.
The flat batch is cut into :class:`Chunk` pieces (:func:`chunks`) that the
runner (:mod:`iapf_jax.sweep.runner`) runs one compiled batch at a time.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import numpy as np

from ..types import GAINS, POSITIVE, param_bound_error, precision_error

__all__ = [
    "AXES",
    "Chunk",
    "Columns",
    "Grid",
    "MAX_GRID_VALUES",
    "MAX_RUNS",
    "METRICS",
    "POINT_AXES",
    "RANDOM_BLOCK",
    "Random",
    "SweepError",
    "SweepSpec",
    "SweepTooLarge",
    "TEAM_METRICS",
    "check_dtype",
    "check_sweep",
    "chunks",
    "parse_random",
    "parse_set",
]

Columns = dict[str, np.ndarray]

# Axis names a sweep may vary: the gains of Params, the start and the goal.
POINT_AXES = ("start_x", "start_y", "goal_x", "goal_y")
AXES = GAINS + POINT_AXES
# Metric columns, in table order, after "config", "run" and the axis columns.
METRICS = ("status", "steps", "e_rg", "d_trav", "min_clearance", "final_x", "final_y")
# A team sweep's columns after those (iapf_jax.sweep.runner.team_columns).
TEAM_METRICS = ("robots_reached", "min_separation")
# Random samples are drawn in blocks of this many, each from its own seed (see SweepSpec).
RANDOM_BLOCK = 65536
# Default limit of runs in one sweep (run_sweep(max_runs=...), iapf sweep --max-runs).
MAX_RUNS = 10**9
# Most values of one grid axis (a larger study samples: Random axes draw lazily).
MAX_GRID_VALUES = 10**6


class SweepError(ValueError):
    """An invalid sweep specification; ``str(err)`` is one line."""


class SweepTooLarge(SweepError):
    """A sweep with more runs than its limit (``max_runs``)."""


@dataclasses.dataclass(frozen=True)
class Grid:
    """One grid axis: a name from :data:`AXES` and its values (float64).

    ``Grid("xi", (0.1, 0.2))``; :func:`parse_set` reads ``"xi=0.1,0.2"`` or ``"xi=0.1:0.5:5"``.
    """

    name: str
    values: tuple[float, ...]

    def __post_init__(self):
        _check_name(self.name, self.name)
        object.__setattr__(self, "values", tuple(float(v) for v in self.values))
        if not self.values:
            raise SweepError(f"grid axis {self.name!r} has no values")
        for v in self.values:
            _check_value(self.name, v, self.name)


@dataclasses.dataclass(frozen=True)
class Random:
    """An axis drawn uniformly from [lo, hi) (jointly with the other random axes).

    ``Random("xi", 0.1, 0.5)``; :func:`parse_random` reads ``"xi=0.1:0.5"``.
    """

    name: str
    lo: float
    hi: float

    def __post_init__(self):
        _check_name(self.name, self.name)
        if not self.lo < self.hi:
            raise SweepError(f"random axis {self.name!r}: needs lo < hi, got [{self.lo}, {self.hi})")
        if not math.isfinite(self.hi - self.lo):
            raise SweepError(f"random axis {self.name!r}: the range [{self.lo:g}, {self.hi:g}) is too wide for a float")
        _check_value(self.name, self.lo, self.name)
        _check_value(self.name, self.hi, self.name)


def _check_name(name: str, text: str) -> str:
    if name not in AXES:
        raise SweepError(f"{text!r}: unknown axis {name!r} (axes: {', '.join(AXES)})")
    return name


def _float(s: str, text: str, what: str) -> float:
    try:
        v = float(s)
    except ValueError:
        raise SweepError(f"{text!r}: {what} is not a number: {s!r}") from None
    if not math.isfinite(v):
        raise SweepError(f"{text!r}: {what} must be finite, got {s!r}")
    return v


def _split(text: str) -> tuple[str, str]:
    name, eq, rest = text.partition("=")
    if not eq or not name.strip() or not rest.strip():
        raise SweepError(f"{text!r}: expected NAME=VALUES")
    return _check_name(name.strip(), text), rest.strip()


def _check_value(name: str, v: float, text: str) -> None:
    # The same bounds as a config's [params] (types.param_bound_error).
    why = param_bound_error(name, v)
    if why:
        raise SweepError(f"{text!r}: {why}")


def parse_set(text: str) -> Grid:
    """Parses a grid axis: ``"xi=0.1:0.5:5"`` (START:STOP:NUM, both ends included) or ``"m=1,2,6"``.

    Raises:
      SweepError: unknown axis, non-numeric value, NUM < 1, START > STOP, a
        range of several points with START == STOP, an empty list or a value
        out of the config bounds.
    """
    name, rest = _split(text)
    if ":" in rest:
        parts = rest.split(":")
        if len(parts) != 3:
            raise SweepError(f"{text!r}: a range is START:STOP:NUM")
        lo, hi = _float(parts[0], text, "START"), _float(parts[1], text, "STOP")
        try:
            num = int(parts[2])
        except ValueError:
            raise SweepError(f"{text!r}: NUM is not an integer: {parts[2]!r}") from None
        if num < 1:
            raise SweepError(f"{text!r}: NUM must be >= 1, got {num}")
        if num > MAX_GRID_VALUES:
            raise SweepError(f"{text!r}: NUM {num} is over {MAX_GRID_VALUES:,} values; use a random axis instead")
        if lo > hi:
            raise SweepError(f"{text!r}: reversed range (START {lo} > STOP {hi})")
        if lo == hi and num > 1:
            raise SweepError(f"{text!r}: empty range (START == STOP) with NUM {num} > 1")
        if math.isfinite(hi - lo):
            values = np.linspace(lo, hi, num).tolist()
        else:  # hi - lo overflows: blend the ends instead (np.linspace would give inf and NaN)
            t = np.linspace(0.0, 1.0, num)
            values = (lo * (1.0 - t) + hi * t).tolist()
    else:
        items = [s.strip() for s in rest.split(",")]
        if any(not s for s in items):
            raise SweepError(f"{text!r}: empty value in the list")
        values = [_float(s, text, "value") for s in items]
    for v in values:
        _check_value(name, v, text)
    return Grid(name, tuple(float(v) for v in values))


def parse_random(text: str) -> Random:
    """Parses a random axis ``"xi=0.1:0.5"`` (uniform on [LO, HI), LO < HI).

    Raises:
      SweepError: unknown axis, non-numeric bound, LO >= HI or bounds out of range.
    """
    name, rest = _split(text)
    parts = rest.split(":")
    if len(parts) != 2:
        raise SweepError(f"{text!r}: a random axis is NAME=LO:HI")
    lo, hi = _float(parts[0], text, "LO"), _float(parts[1], text, "HI")
    if lo >= hi:
        raise SweepError(f"{text!r}: {'reversed' if lo > hi else 'empty'} range (LO {lo}, HI {hi})")
    _check_value(name, lo, text)
    _check_value(name, hi, text)
    return Random(name, lo, hi)


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """What a sweep varies, independent of the problems it runs on.

    Attributes:
      axes: grid axes, crossed (the last varies fastest).
      random: random axes, drawn jointly ``samples`` times (innermost).
      samples: number of random draws (0 without random axes).
      seed: seed (an int >= 0) of the draws: sample k comes from
        ``numpy.random.default_rng([seed, k // 65536])``, so any rows can be
        drawn without drawing the ones before them.
    """

    axes: tuple[Grid, ...] = ()
    random: tuple[Random, ...] = ()
    samples: int = 0
    seed: int = 0

    def __post_init__(self):
        names = [a.name for a in self.axes] + [a.name for a in self.random]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise SweepError(f"axis {dup[0]!r} is given more than once")
        if self.random and self.samples < 1:
            raise SweepError(f"random axes need samples >= 1, got {self.samples}")
        if not self.random and self.samples:
            raise SweepError(f"samples ({self.samples}) given without a random axis")
        if not names:
            raise SweepError("a sweep needs at least one axis (a grid or a random axis)")
        for name in ("samples", "seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise SweepError(f"{name} must be an integer >= 0, got {v!r}")

    def check_precision(self, dtype) -> None:
        """SweepError if a grid value or a random bound is not finite in ``dtype`` (1e39 in float32),
        or a value that must be > 0 (``POSITIVE``) rounds to 0 there."""
        dtype = np.dtype(dtype)
        values = [(a.name, v) for a in self.axes for v in a.values]
        values += [(a.name, v) for a in self.random for v in (a.lo, a.hi)]
        for name, v in values:
            why = precision_error(v, dtype, positive=name in POSITIVE)
            if why:
                raise SweepError(f"{name}: {why}")

    def check_runs(self, n_problems: int, max_runs: int) -> None:
        """SweepError if the sweep has more than ``max_runs`` runs over ``n_problems`` problems."""
        total = self.runs * n_problems
        if total > max_runs:
            raise SweepTooLarge(f"the sweep has {total:,} runs, more than the limit of {max_runs:,}; raise the limit")

    @property
    def names(self) -> tuple[str, ...]:
        """Axis names in column order."""
        return tuple(a.name for a in self.axes) + tuple(a.name for a in self.random)

    @property
    def runs(self) -> int:
        """Runs per problem: the product of the grid sizes, times the samples."""
        return math.prod(len(a.values) for a in self.axes) * max(self.samples, 1)

    def to_json(self) -> dict:
        """A JSON-ready description (stored by resumable sweeps to check a resume)."""
        return {
            "axes": [{"name": a.name, "values": list(a.values)} for a in self.axes],
            "random": [{"name": a.name, "lo": a.lo, "hi": a.hi} for a in self.random],
            "samples": self.samples,
            "seed": self.seed,
        }

    def _random_block(self, block: int) -> np.ndarray:
        """(RANDOM_BLOCK, n_random) float64 draws of samples block * RANDOM_BLOCK onwards."""
        lo = np.array([a.lo for a in self.random])
        hi = np.array([a.hi for a in self.random])
        rng = np.random.default_rng([self.seed, block])
        return rng.uniform(lo, hi, size=(RANDOM_BLOCK, len(self.random)))

    def _random_values(self, samp_k: np.ndarray) -> np.ndarray:
        """(K, n_random) draws of the samples ``samp_k``: memory in the rows asked for, not in ``samples``."""
        out = np.empty((len(samp_k), len(self.random)))
        blocks = samp_k // RANDOM_BLOCK
        for b in np.unique(blocks):
            sel = blocks == b
            out[sel] = self._random_block(int(b))[samp_k[sel] % RANDOM_BLOCK]
        return out

    def rows(self, lo: int, hi: int) -> dict[str, np.ndarray]:
        """The axis values of runs ``lo:hi`` of one problem, as (hi - lo,) float64 columns."""
        k = np.arange(lo, hi, dtype=np.int64)
        n_samp = max(self.samples, 1)
        grid_k, samp_k = np.divmod(k, n_samp)
        out: Columns = {}
        if self.axes:
            shape = tuple(len(a.values) for a in self.axes)
            idx = np.unravel_index(grid_k, shape)
            for a, i in zip(self.axes, idx):
                out[a.name] = np.asarray(a.values, np.float64)[i]
        if self.random:
            draws = self._random_values(samp_k)
            for j, ra in enumerate(self.random):
                out[ra.name] = draws[:, j]
        return out


class Chunk(NamedTuple):
    """A piece of the flat batch: runs ``lo:hi`` of problem ``case``."""

    position: int  # in :func:`chunks` order
    case: int
    lo: int
    hi: int


def chunks(spec: SweepSpec, n_cases: int, chunk: int) -> list[Chunk]:
    """The chunks of a sweep, in run order; a chunk never spans two problems."""
    if chunk < 1:
        raise SweepError(f"chunk must be >= 1, got {chunk}")
    out: list[Chunk] = []
    for c in range(n_cases):
        for lo in range(0, spec.runs, chunk):
            out.append(Chunk(len(out), c, lo, min(lo + chunk, spec.runs)))
    return out


def check_dtype(dtype) -> None:
    """SweepError unless ``dtype`` is float32, or float64 with JAX's x64 on (else it would run in float32)."""
    try:
        name = np.dtype(dtype).name
    except TypeError:
        raise SweepError(f"dtype must be float32 or float64, got {dtype!r}") from None
    if name not in ("float32", "float64"):
        raise SweepError(f"dtype must be float32 or float64, got {name}")
    if name == "float64" and not jax.config.read("jax_enable_x64"):
        raise SweepError(
            "dtype float64 needs JAX's x64 mode (jax.config.update('jax_enable_x64', True) first); "
            "without it the runs would be float32"
        )


def check_sweep(spec: SweepSpec, n_problems: int, dtype, max_runs: int = MAX_RUNS) -> None:
    """Every check a sweep makes before its first run (the dtype, the size limit, values finite in ``dtype``)."""
    check_dtype(dtype)
    spec.check_runs(n_problems, max_runs)
    spec.check_precision(dtype)
