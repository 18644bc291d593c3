"""Parameter sweeps: axes -> one flat batch -> fixed-size chunks -> ``plan_batch`` -> columns.

A sweep is the cartesian product of its grid axes (``--set``), times a block of
joint random samples (``--random``), for each of one or more problems
(configs). Run ``k`` of a problem is row ``k`` of that product, with the last
grid axis varying fastest and the random samples innermost; the global run id
is ``case * runs_per_case + k``.

Every chunk has exactly ``chunk`` rows (the last one is padded by repeating its
last row, and the padding is dropped), every parameter leaf is a (chunk,)
array and every goal a (chunk, 2) array, so one compilation per (obstacle
count, chunk, dtype, options) serves every chunk of every problem. Only the
metrics come back (memory linear in the chunk); trajectories are recorded on
request for a bounded set of rows (:func:`record_rows`).

Nothing here does I/O or prints; progress goes to an optional callback.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Iterator, Sequence
from typing import NamedTuple

import jax
import numpy as np

from .batch import plan_batch
from .config import ConfigError
from .types import GAINS, Env, Options, Params, Result

# Axis names a sweep may vary: the gains of Params, the start and the goal.
GAIN_AXES = GAINS
POINT_AXES = ("start_x", "start_y", "goal_x", "goal_y")
AXES = GAIN_AXES + POINT_AXES
# Metric columns, in table order, after "config", "run" and the axis columns.
METRICS = ("status", "steps", "e_rg", "d_trav", "min_clearance", "final_x", "final_y")
# Trajectories cost (max_steps + 1) * 2 floats a run: record at most this many.
MAX_RECORD_ROWS = 64


class SweepError(ConfigError):
    """An invalid sweep specification; ``str(err)`` is one line."""


@dataclasses.dataclass(frozen=True)
class Axis:
    """One grid axis: a name from :data:`AXES` and its values (float64)."""

    name: str
    values: tuple[float, ...]


@dataclasses.dataclass(frozen=True)
class RandomAxis:
    """An axis drawn uniformly from [lo, hi) (jointly with the other random axes)."""

    name: str
    lo: float
    hi: float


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
    # The same bounds as a config's [params] (config.problem_from_dict).
    if name == "r" and v <= 0:
        raise SweepError(f"{text!r}: r must be > 0, got {v}")
    if name in GAIN_AXES and v < 0:
        raise SweepError(f"{text!r}: {name} must be >= 0, got {v}")


def parse_set(text: str) -> Axis:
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
        if lo > hi:
            raise SweepError(f"{text!r}: reversed range (START {lo} > STOP {hi})")
        if lo == hi and num > 1:
            raise SweepError(f"{text!r}: empty range (START == STOP) with NUM {num} > 1")
        values = np.linspace(lo, hi, num).tolist()
    else:
        items = [s.strip() for s in rest.split(",")]
        if any(not s for s in items):
            raise SweepError(f"{text!r}: empty value in the list")
        values = [_float(s, text, "value") for s in items]
    for v in values:
        _check_value(name, v, text)
    return Axis(name, tuple(float(v) for v in values))


def parse_random(text: str) -> RandomAxis:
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
    return RandomAxis(name, lo, hi)


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """What a sweep varies, independent of the problems it runs on.

    Attributes:
      axes: grid axes, crossed (the last varies fastest).
      random: random axes, drawn jointly ``samples`` times (innermost).
      samples: number of random draws (0 without random axes).
      seed: seed of ``numpy.random.default_rng`` for the draws.
    """

    axes: tuple[Axis, ...] = ()
    random: tuple[RandomAxis, ...] = ()
    samples: int = 0
    seed: int = 0

    def __post_init__(self):
        names = [a.name for a in self.axes] + [a.name for a in self.random]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise SweepError(f"axis {dup[0]!r} is given more than once")
        if self.random and self.samples < 1:
            raise SweepError(f"random axes need --samples N >= 1, got {self.samples}")
        if not self.random and self.samples:
            raise SweepError("--samples needs at least one --random axis")
        if not names:
            raise SweepError("a sweep needs at least one axis (--set or --random)")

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

    @functools.cached_property
    def _random_values(self) -> np.ndarray:
        # (samples, n_random) float64, drawn once; deterministic in the seed.
        if not self.random:
            return np.zeros((1, 0))
        lo = np.array([a.lo for a in self.random])
        hi = np.array([a.hi for a in self.random])
        return np.random.default_rng(self.seed).uniform(lo, hi, size=(self.samples, len(self.random)))

    def rows(self, lo: int, hi: int) -> dict[str, np.ndarray]:
        """The axis values of runs ``lo:hi`` of one problem, as (hi - lo,) float64 columns."""
        k = np.arange(lo, hi, dtype=np.int64)
        n_samp = max(self.samples, 1)
        grid_k, samp_k = np.divmod(k, n_samp)
        out = {}
        if self.axes:
            shape = tuple(len(a.values) for a in self.axes)
            idx = np.unravel_index(grid_k, shape)
            for a, i in zip(self.axes, idx):
                out[a.name] = np.asarray(a.values, np.float64)[i]
        for j, a in enumerate(self.random):
            out[a.name] = self._random_values[samp_k, j]
        return out


class Case(NamedTuple):
    """One problem of a sweep (a :class:`config.Problem` fits): base start, params, env."""

    name: str
    start: object  # (2,)
    params: Params
    env: Env


class Chunk(NamedTuple):
    """A piece of the flat batch: runs ``lo:hi`` of problem ``case``."""

    index: int  # position in :func:`chunks` order
    case: int
    lo: int
    hi: int


def chunks(spec: SweepSpec, n_cases: int, chunk: int) -> list[Chunk]:
    """The chunks of a sweep, in run order; a chunk never spans two problems."""
    if chunk < 1:
        raise SweepError(f"chunk must be >= 1, got {chunk}")
    out = []
    for c in range(n_cases):
        for lo in range(0, spec.runs, chunk):
            out.append(Chunk(len(out), c, lo, min(lo + chunk, spec.runs)))
    return out


def batch_inputs(case: Case, values: dict[str, np.ndarray], dtype):
    """The (B, 2) starts, (B,)-leaf params and env with (B, 2) goal of rows ``values``.

    Args:
      case: the problem whose base start, params and goal the axes override.
      values: axis name -> (B,) values (every column the same length B).
      dtype: float dtype of the run (numpy arrays are built in it).
    """
    dtype = np.dtype(dtype)
    b = len(next(iter(values.values())))
    base_start = np.asarray(case.start, np.float64).reshape(2)
    base_goal = np.asarray(case.env.goal, np.float64).reshape(2)
    starts = np.empty((b, 2), dtype)
    goal = np.empty((b, 2), dtype)
    for j, xy in enumerate("xy"):
        starts[:, j] = values.get(f"start_{xy}", base_start[j])
        goal[:, j] = values.get(f"goal_{xy}", base_goal[j])
    leaves = {}
    for name in Params._fields:
        base = float(np.asarray(getattr(case.params, name)))
        leaves[name] = np.broadcast_to(np.asarray(values.get(name, base), dtype), (b,)).copy()
    env = Env(
        goal=goal,
        obstacles=np.asarray(case.env.obstacles, dtype),
        obstacle_radius=np.asarray(case.env.obstacle_radius, dtype),
        robot_radius=np.asarray(case.env.robot_radius, dtype),
    )
    return starts, Params(**leaves), env


@functools.partial(jax.jit, static_argnames="options")
def _run_batch(starts, params: Params, env: Env, options: Options) -> Result:
    # The one compiled program of a sweep: keyed by the shapes (chunk, obstacle
    # count), the dtype and the static options, reused by every chunk.
    return plan_batch(starts, params, env, options)


def run_chunk(case: Case, spec: SweepSpec, lo: int, hi: int, chunk: int, options: Options, dtype) -> dict:
    """Runs rows ``lo:hi`` (at most ``chunk``) of one problem, padded to ``chunk`` rows.

    Returns:
      column name -> (hi - lo,) numpy array: the axis values (float64) and the
      metrics of :data:`METRICS` (status and steps int32, floats in ``dtype``).
    """
    n = hi - lo
    if not 0 < n <= chunk:
        raise ValueError(f"rows {lo}:{hi} do not fit a chunk of {chunk}")
    values = spec.rows(lo, hi)
    # Pad by repeating the last row: a valid run, so the padding cannot fail.
    padded = {k: np.concatenate([v, np.repeat(v[-1:], chunk - n)]) for k, v in values.items()}
    starts, params, env = batch_inputs(case, padded, dtype)
    res = _run_batch(starts, params, env, dataclasses.replace(options, record=False))
    res = jax.tree.map(lambda x: np.asarray(x)[:n], res)
    cols = dict(values)
    cols.update(
        status=res.status.astype(np.int32),
        steps=res.steps.astype(np.int32),
        e_rg=res.e_rg,
        d_trav=res.d_trav,
        min_clearance=res.min_clearance,
        final_x=res.final[:, 0].copy(),
        final_y=res.final[:, 1].copy(),
    )
    return cols


def iter_chunks(
    cases: Sequence[Case],
    spec: SweepSpec,
    *,
    options: Options | Sequence[Options] | None = None,
    chunk: int = 4096,
    dtype=np.float32,
    skip: Callable[[Chunk], bool] | None = None,
) -> Iterator[tuple[Chunk, dict]]:
    """Yields ``(chunk, columns)`` for each chunk not skipped, in run order.

    ``options`` is one :class:`Options` for every case or one per case (e.g.
    each config's own ``max_steps``). Columns are those of :func:`run_chunk`
    plus ``config`` (the case name) and ``run`` (the global run id, int64), first.
    """
    options = Options() if options is None else options
    per_case = [options] * len(cases) if isinstance(options, Options) else list(options)
    if len(per_case) != len(cases):
        raise ValueError(f"got {len(per_case)} options for {len(cases)} cases")
    for ch in chunks(spec, len(cases), chunk):
        if skip is not None and skip(ch):
            continue
        cols = run_chunk(cases[ch.case], spec, ch.lo, ch.hi, chunk, per_case[ch.case], dtype)
        n = ch.hi - ch.lo
        head = {
            "config": np.full(n, cases[ch.case].name, dtype=object),
            "run": np.arange(ch.lo, ch.hi, dtype=np.int64) + ch.case * spec.runs,
        }
        yield ch, {**head, **cols}


def columns_to_table(cols: dict):
    """A ``pyarrow.Table`` of one chunk's columns (``config`` as a string column)."""
    import pyarrow as pa

    arrays = {k: pa.array(v.tolist() if k == "config" else v) for k, v in cols.items()}
    return pa.table(arrays)


def sweep(
    cases: Case | Sequence[Case],
    spec: SweepSpec,
    *,
    options: Options | Sequence[Options] | None = None,
    chunk: int = 4096,
    dtype=np.float32,
    progress: Callable[[int, int], None] | None = None,
):
    """Runs a whole sweep in memory and returns one ``pyarrow.Table``, a row per run.

    Args:
      cases: one :class:`Case` (or :class:`config.Problem`) or several; several
        problems with the same obstacle count share one compilation.
      spec: the :class:`SweepSpec`.
      options: static :class:`Options`, one for all cases or one per case
        (default ``Options()``; ``record`` is ignored: metrics only).
      chunk: runs per compiled batch; memory is linear in it.
      dtype: float dtype of the runs (``numpy.float32`` or ``numpy.float64``;
        float64 needs ``jax_enable_x64``).
      progress: called as ``progress(runs_done, runs_total)`` after each chunk.

    Returns:
      a table with columns ``config``, ``run``, the axes (``spec.names``) and
      :data:`METRICS`.
    """
    import pyarrow as pa

    cases = [cases] if isinstance(cases, Case) or hasattr(cases, "env") else list(cases)
    cases = [Case(c.name, c.start, c.params, c.env) for c in cases]
    total, done, tables = len(cases) * spec.runs, 0, []
    for ch, cols in iter_chunks(cases, spec, options=options, chunk=chunk, dtype=dtype):
        tables.append(columns_to_table(cols))
        done += ch.hi - ch.lo
        if progress is not None:
            progress(done, total)
    return pa.concat_tables(tables)


def row_values(row: dict, names: Sequence[str]) -> dict[str, np.ndarray]:
    """The axis values of one table row as (1,) columns (for :func:`batch_inputs`)."""
    return {k: np.asarray([float(row[k])], np.float64) for k in names}


def record_rows(case: Case, values: dict[str, np.ndarray], options: Options, dtype) -> Result:
    """Re-runs a few rows with ``record=True`` (trajectories and force traces).

    Args:
      case: the problem of the rows.
      values: axis name -> (K,) values of the K rows (K <= :data:`MAX_RECORD_ROWS`).
      options: the sweep's options (``record`` is switched on).
      dtype: the sweep's float dtype.

    Returns:
      a :class:`Result` with a leading K axis; ``trajectory`` is (K, max_steps + 1, 2).
    """
    k = len(next(iter(values.values()))) if values else 0
    if not 0 < k <= MAX_RECORD_ROWS:
        raise SweepError(f"record between 1 and {MAX_RECORD_ROWS} rows at once, got {k}")
    starts, params, env = batch_inputs(case, values, dtype)
    res = _run_batch(starts, params, env, dataclasses.replace(options, record=True))
    return jax.tree.map(np.asarray, res)
