"""Parameter sweeps: axes -> one flat batch -> fixed-size chunks -> ``plan_batch`` -> NumPy columns.

A sweep is the cartesian product of its :class:`Grid` axes, times a block of
joint :class:`Random` samples, for each of one or more problems. Run ``k`` of
a problem is row ``k`` of that product, with the last grid axis varying fastest
and the random samples innermost; the global run id is ``case * runs_per_case + k``.

Every chunk has exactly ``chunk`` rows (the last one is padded by repeating its
last row, and the padding is dropped), every parameter leaf is a (chunk,)
array and every goal a (chunk, 2) array, so one compilation per (obstacle
count, chunk, dtype, options) serves every chunk of every problem. Only the
metrics come back (memory linear in the chunk); trajectories are recorded on
request for a bounded set of rows (:func:`record_rows`).

Nothing here does I/O or prints; progress goes to an optional callback. Tables
on disk and the resumable store are :mod:`iapf_jax.io`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any, NamedTuple

import jax
import numpy as np

from .batch import plan_batch
from .cluster import CallInfo, WorkerConfig, submit_all
from .types import GAINS, POSITIVE, Options, Params, Problem, Result, Status, param_bound_error, precision_error

Columns = dict[str, np.ndarray]

# Axis names a sweep may vary: the gains of Params, the start and the goal.
POINT_AXES = ("start_x", "start_y", "goal_x", "goal_y")
AXES = GAINS + POINT_AXES
# Metric columns, in table order, after "config", "run" and the axis columns.
METRICS = ("status", "steps", "e_rg", "d_trav", "min_clearance", "final_x", "final_y")
# Trajectories cost (max_steps + 1) * 2 floats a run: record at most this many.
MAX_RECORD_ROWS = 64
# Random samples are drawn in blocks of this many, each from its own seed (see SweepSpec).
RANDOM_BLOCK = 65536
# Default limit of runs in one sweep (run_sweep(max_runs=...), iapf sweep --max-runs).
MAX_RUNS = 10**9
# Most values of one grid axis (a larger study samples: Random axes draw lazily).
MAX_GRID_VALUES = 10**6


class SweepError(ValueError):
    """An invalid sweep specification; ``str(err)`` is one line."""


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
            raise SweepError(f"the sweep has {total:,} runs, more than the limit of {max_runs:,}; raise the limit")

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


def batch_inputs(problem: Problem, values: Columns, dtype, n_obstacles: int | None = None):
    """The (B, 2) starts, (B,)-leaf params and env with (B, 2) goal of rows ``values``.

    Args:
      problem: the problem whose base start, params and goal the axes override.
      values: axis name -> (B,) values (every column the same length B).
      dtype: float dtype of the run (numpy arrays are built in it).
      n_obstacles: pad the world to this many obstacles (``Env.obstacle_mask``:
        the runs are the same, bit for bit), so problems of different sizes
        share one compiled program; None: as it is.
    """
    dtype = np.dtype(dtype)
    b = len(next(iter(values.values())))
    base_start = np.asarray(problem.start, np.float64).reshape(2)
    base_goal = np.asarray(problem.env.goal, np.float64).reshape(2)
    starts = np.empty((b, 2), dtype)
    goal = np.empty((b, 2), dtype)
    for j, xy in enumerate("xy"):
        starts[:, j] = values.get(f"start_{xy}", base_start[j])
        goal[:, j] = values.get(f"goal_{xy}", base_goal[j])
    leaves: dict[str, Any] = {}
    for name in Params._fields:
        base = float(np.asarray(getattr(problem.params, name)))
        leaves[name] = np.broadcast_to(np.asarray(values.get(name, base), dtype), (b,)).copy()
    # host (NumPy) arrays: they go to the device as the arguments of the compiled call
    # (jnp.asarray here would compile small conversion programs of its own)
    host: dict[str, Any] = {
        "goal": goal,
        "obstacles": np.asarray(problem.env.obstacles, dtype),
        "obstacle_radius": np.asarray(problem.env.obstacle_radius, dtype),
        "robot_radius": np.asarray(problem.env.robot_radius, dtype),
    }
    env = problem.env._replace(**host)
    n = host["obstacles"].shape[0]
    if n_obstacles is not None and n_obstacles >= n:  # a mask even when full: one pytree shape
        mask = np.ones(n, bool) if env.obstacle_mask is None else np.asarray(env.obstacle_mask, bool)
        extra = n_obstacles - n
        padded: dict[str, Any] = {
            "obstacles": np.concatenate([host["obstacles"], np.zeros((extra, 2), dtype)]),
            "obstacle_radius": np.concatenate([host["obstacle_radius"], np.zeros(extra, dtype)]),
            "obstacle_mask": np.concatenate([mask, np.zeros(extra, bool)]),
        }
        env = env._replace(**padded)
    return starts, Params(**leaves), env


def status_labels(codes: np.ndarray) -> np.ndarray:
    """(R,) :class:`Status` codes -> (R,) labels (``"reached"``, ...), the ``status`` column."""
    return np.asarray(Status.labels())[np.asarray(codes)]


def run_chunk(
    problem: Problem,
    spec: SweepSpec,
    lo: int,
    hi: int,
    chunk: int,
    options: Options,
    dtype,
    n_obstacles: int | None = None,
) -> Columns:
    """Runs rows ``lo:hi`` (at most ``chunk``) of one problem, padded to ``chunk`` rows.

    Returns:
      column name -> (hi - lo,) numpy array: the axis values (float64) and the
      metrics of :data:`METRICS` (status labels, steps int32, floats in ``dtype``).
    """
    n = hi - lo
    if not 0 < n <= chunk:
        raise ValueError(f"rows {lo}:{hi} do not fit a chunk of {chunk}")
    values = spec.rows(lo, hi)
    # Pad to the chunk (one compiled shape) by repeating the last row; the padding is
    # never run by the pool engine (plan_batch's ``valid``): a short chunk costs its own runs only.
    padded = {k: np.concatenate([v, np.repeat(v[-1:], chunk - n)]) for k, v in values.items()}
    starts, params, env = batch_inputs(problem, padded, dtype, n_obstacles)
    res = plan_batch(starts, params, env, dataclasses.replace(options, record=False), valid=n)
    res = jax.tree.map(lambda x: np.asarray(x)[:n], res)
    cols = dict(values)
    cols.update(
        status=status_labels(res.status),
        steps=res.steps.astype(np.int32),
        e_rg=res.e_rg,
        d_trav=res.d_trav,
        min_clearance=res.min_clearance,
        final_x=res.final[:, 0].copy(),
        final_y=res.final[:, 1].copy(),
    )
    return cols


def chunk_rows(
    problem: Problem,
    spec: SweepSpec,
    ch: Chunk,
    chunk: int,
    options: Options,
    dtype,
    n_obstacles: int | None = None,
    encode: Callable[[Columns], Any] | None = None,
):
    """The table rows of chunk ``ch``: ``config``, ``run`` (global id), the axes and the metrics.

    ``encode``, when given, is applied to the columns and its result returned
    instead (on a cluster: the part's Parquet bytes, made on the worker).
    """
    cols = run_chunk(problem, spec, ch.lo, ch.hi, chunk, options, dtype, n_obstacles)
    n = ch.hi - ch.lo
    rows = {
        "config": np.full(n, problem.name, dtype=object),
        "run": np.arange(ch.lo, ch.hi, dtype=np.int64) + ch.case * spec.runs,
        **cols,
    }
    return rows if encode is None else encode(rows)


def _options_per_problem(problems: Sequence[Problem], options) -> list[Options]:
    if options is None:
        return [Options(max_steps=p.max_steps) for p in problems]
    per = [options] * len(problems) if isinstance(options, Options) else list(options)
    if len(per) != len(problems):
        raise ValueError(f"got {len(per)} options for {len(problems)} problems")
    return per


def check_sweep(spec: SweepSpec, n_problems: int, dtype, max_runs: int = MAX_RUNS) -> None:
    """Every check a sweep makes before its first run (size limit, values finite in ``dtype``)."""
    spec.check_runs(n_problems, max_runs)
    spec.check_precision(dtype)


def iter_chunks(
    problems: Sequence[Problem],
    spec: SweepSpec,
    *,
    options: Options | Sequence[Options] | None = None,
    chunk: int = 4096,
    dtype=np.float32,
    skip: Callable[[Chunk], bool] | None = None,
    max_runs: int = MAX_RUNS,
    client=None,
    cache_dir=None,
    on_call: Callable[[Chunk, CallInfo], None] | None = None,
    encode: Callable[[Columns], Any] | None = None,
) -> Iterator[tuple[Chunk, Any]]:
    """Yields ``(chunk, columns)`` for each chunk not skipped: in run order, or as they finish on a cluster.

    ``options`` is one :class:`Options` for every problem or one per problem
    (default: ``Options(max_steps=problem.max_steps)``). Columns are those of
    :func:`run_chunk` plus ``config`` (the problem's name) and ``run`` (the
    global run id, int64), first.

    With a Dask ``client`` (``dask.distributed.Client``) the chunks run on its
    workers, a bounded window at a time (:func:`iapf_jax.cluster.submit_all`),
    and come back in the order they finish; each worker compiles once per
    (obstacle count, chunk, dtype, options), or reads the program from the
    persistent compilation cache ``cache_dir`` (a folder every worker can
    reach) when another worker put it there. ``on_call(chunk, info)`` gets
    what each chunk cost on its worker (:class:`iapf_jax.cluster.CallInfo`).
    ``encode(columns)``, when given, runs where the chunk ran (a picklable
    function, e.g. ``functools.partial`` of a module-level one) and its result
    is yielded in place of the columns: ``iapf sweep`` makes each part's
    Parquet bytes on the worker, so the driver only writes them.

    Raises (before any run): SweepError if the sweep has more than ``max_runs``
    runs or a value overflows ``dtype``. On a cluster, after every other chunk
    is back: :class:`iapf_jax.cluster.CallFailed` naming the first chunk that
    failed (a deterministic error is not retried; a killed worker's chunks are
    run again elsewhere).
    """
    check_sweep(spec, len(problems), dtype, max_runs)
    per_problem = _options_per_problem(problems, options)
    # worlds of different sizes padded to the largest: one compiled program for all
    counts = {int(np.shape(p.env.obstacles)[0]) for p in problems}
    n_obstacles = max(counts) if len(counts) > 1 else None
    todo = (ch for ch in chunks(spec, len(problems), chunk) if skip is None or not skip(ch))
    if client is None:
        for ch in todo:
            yield ch, chunk_rows(problems[ch.case], spec, ch, chunk, per_problem[ch.case], dtype, n_obstacles, encode)
        return
    # host arrays travel to the workers (a jax.Array would pickle through the device)
    shipped = [jax.tree.map(np.asarray, p) for p in problems]
    dtype_name = np.dtype(dtype).name
    config = WorkerConfig(precision=dtype_name, cache_dir=None if cache_dir is None else str(cache_dir))
    calls = (
        (ch, chunk_rows, (shipped[ch.case], spec, ch, chunk, per_problem[ch.case], dtype_name, n_obstacles, encode))
        for ch in todo
    )

    def describe(ch) -> str:
        return f"chunk {ch.position} (config {problems[ch.case].name!r}, runs {ch.lo}:{ch.hi})"

    for ch, rows, info in submit_all(client, calls, config, describe=describe):
        if on_call is not None:
            on_call(ch, info)
        yield ch, rows


def run_sweep(
    problems: Problem | Sequence[Problem],
    spec: SweepSpec,
    *,
    options: Options | Sequence[Options] | None = None,
    chunk: int = 4096,
    dtype=np.float32,
    progress: Callable[[int, int], None] | None = None,
    max_runs: int = MAX_RUNS,
    client=None,
    cache_dir=None,
) -> Columns:
    """Runs a whole sweep in memory and returns its NumPy columns, a row per run.

    Args:
      problems: one :class:`Problem` or several; several problems with the same
        obstacle count share one compilation.
      spec: the :class:`SweepSpec`.
      options: static :class:`Options`, one for all problems or one per problem
        (default: each problem's ``max_steps``; ``record`` is ignored: metrics only).
      chunk: runs per compiled batch; memory is linear in it.
      dtype: float dtype of the runs (``numpy.float32`` or ``numpy.float64``;
        float64 needs ``jax_enable_x64``).
      progress: called as ``progress(runs_done, runs_total)`` after each chunk.
      max_runs: refuse (SweepError) a sweep of more runs than this.
      client: a ``dask.distributed.Client``: the chunks run on its cluster
        (see :func:`iter_chunks`); the table is the same, row for row.
      cache_dir: with ``client``, a persistent compilation cache folder the workers share.

    Returns:
      column name -> (R,) array: ``config`` (str), ``run`` (int64), the axes
      (``spec.names``, float64) and :data:`METRICS` (``status`` as labels).
      ``iapf_jax.io.tables.write_table`` writes it as Parquet or CSV.
    """
    problems = [problems] if isinstance(problems, Problem) else list(problems)
    total, done, parts = len(problems) * spec.runs, 0, []
    for ch, cols in iter_chunks(
        problems,
        spec,
        options=options,
        chunk=chunk,
        dtype=dtype,
        max_runs=max_runs,
        client=client,
        cache_dir=cache_dir,
    ):
        parts.append((ch.position, cols))
        done += ch.hi - ch.lo
        if progress is not None:
            progress(done, total)
    if not parts:
        return {}
    parts.sort(key=lambda p: p[0])  # a cluster returns chunks as they finish
    return {k: np.concatenate([p[k] for _, p in parts]) for k in parts[0][1]}


def summarize(status: np.ndarray, d_trav: np.ndarray) -> dict:
    """Counts per status, success rate and D_trav statistics of the reached runs.

    Args:
      status: (R,) status labels (or :class:`Status` codes).
      d_trav: (R,) path lengths.

    Returns:
      ``{"runs", "counts": {label: n}, "success_rate", "d_trav": {mean, std,
      min, median, max} or None}`` (``d_trav`` None when no run reached).
    """
    return summarize_pieces(lambda: [(status, d_trav)])


# Summaries keep the reached D_trav values in memory up to this many; beyond, the median is
# selected exactly in passes over the pieces (memory of one piece).
SUMMARY_IN_MEMORY = 2**22
_RADIX_BITS = 16


_UINT = {32: np.uint32, 64: np.uint64}
_FLOAT = {32: np.float32, 64: np.float64}


def _ordered_bits(x: np.ndarray, width: int = 64) -> np.ndarray:
    """float32 (``width`` 32) or float64 -> unsigned ints whose integer order is the float order."""
    u: Any = _UINT[width]
    b = np.ascontiguousarray(x, _FLOAT[width]).view(u)
    top = u(1 << (width - 1))
    return np.where(b & top, ~b, b | top)


def _from_ordered_bits(v: int, width: int = 64) -> float:
    top, full = 1 << (width - 1), (1 << width) - 1
    b = (v & ~top) if v & top else (~v & full)
    return float(np.array([b], _UINT[width]).view(_FLOAT[width])[0])


def _top_digits(x: np.ndarray, width: int) -> np.ndarray:
    """(K,) histogram of the top :data:`_RADIX_BITS` of the ordered bits of ``x``: a selection's first pass."""
    u = _ordered_bits(x, width)
    shift: Any = _UINT[width](width - _RADIX_BITS)
    return np.bincount((u >> shift).astype(np.intp), minlength=2**_RADIX_BITS)


def _select(
    values: Callable[[], Iterator[np.ndarray]], ranks: Sequence[int], width: int = 64, first: np.ndarray | None = None
) -> list[float]:
    """The ``ranks``-th smallest (0-based) of every value ``values()`` yields: exact.

    A radix selection on the ordered bit patterns, 16 bits a pass: ``width`` / 16
    passes over ``values()`` (float32: 2, float64: 4), one less when ``first``,
    the histogram of the top digits (:func:`_top_digits`), is given.
    """
    u: Any = _UINT[width]
    prefix = dict.fromkeys(ranks, 0)
    rem = {k: k for k in ranks}
    for level in range(width // _RADIX_BITS):
        shift = u(width - _RADIX_BITS * (level + 1))
        hist = {p: np.zeros(2**_RADIX_BITS, np.int64) for p in set(prefix.values())}
        if level == 0 and first is not None:
            hist[0] = first
        else:
            for x in values():
                b = _ordered_bits(x, width)
                high = b >> (shift + u(_RADIX_BITS)) if level else np.zeros_like(b)
                digit = ((b >> shift) & u(2**_RADIX_BITS - 1)).astype(np.intp)
                for p, h in hist.items():
                    h += np.bincount(digit[high == u(p)], minlength=2**_RADIX_BITS)
        for k in ranks:
            cum = np.cumsum(hist[prefix[k]])
            d = int(np.searchsorted(cum, rem[k], side="right"))
            rem[k] -= int(cum[d - 1]) if d else 0
            prefix[k] = (prefix[k] << _RADIX_BITS) | d
    return [_from_ordered_bits(prefix[k], width) for k in ranks]


def summarize_pieces(
    pieces: Callable[[], Iterable[tuple[np.ndarray, np.ndarray]]], in_memory: int = SUMMARY_IN_MEMORY
) -> dict:
    """:func:`summarize` of a table read in pieces, in memory of one piece whatever its size.

    Args:
      pieces: ``pieces()`` yields ``(status, d_trav)`` pieces of the table; it
        is called again for each pass of an exact median over more than
        ``in_memory`` reached runs (1 more pass for float32 D_trav, 3 for float64).
      in_memory: up to this many reached runs the median is taken in memory.

    Returns:
      the dict of :func:`summarize` (the same counts and median; mean and std
      to rounding).
    """
    counts = np.zeros(len(Status), np.int64)
    runs, n, mean, m2 = 0, 0, 0.0, 0.0
    lo, hi = math.inf, -math.inf
    kept: list[np.ndarray] | None = []
    width: int | None = None  # 32 while every reached value is float32 (2 radix passes), else 64
    first: np.ndarray | None = np.zeros(2**_RADIX_BITS, np.int64)  # the selection's first pass, made in this one

    def reached(status, d_trav) -> tuple[np.ndarray, np.ndarray]:
        status = np.asarray(status)
        if status.dtype.kind not in "iu":  # labels -> codes
            status = Status.codes(status)
        return status, np.asarray(d_trav)[status == Status.REACHED]

    for status, d_trav in pieces():
        codes, raw = reached(status, d_trav)
        runs += len(codes)  # every row is a run, whatever its code (as summarize always counted)
        counts += np.bincount(codes[(codes >= 0) & (codes < len(Status))], minlength=len(Status))
        if not len(raw):
            continue
        piece_width = 32 if raw.dtype == np.float32 else 64
        if width is None:
            width = piece_width
        elif piece_width != width:
            width = 64
            first = None  # mixed precisions: the first pass of a float64 selection is made later
        if first is not None:
            first += _top_digits(raw, width)
        d = raw.astype(np.float64)
        # Chan et al.: the moments of two parts combined
        k, mk = len(d), float(d.mean())
        m2k = float(((d - mk) ** 2).sum())
        delta, total = mk - mean, n + k
        mean += delta * k / total
        m2 += m2k + delta**2 * n * k / total
        n = total
        lo, hi = min(lo, float(d.min())), max(hi, float(d.max()))
        if kept is not None:
            kept.append(d)
            if n > in_memory:
                kept = None
    out: dict = {
        "runs": runs,
        "counts": {s.label: int(counts[s]) for s in Status},
        "success_rate": float(counts[Status.REACHED] / runs) if runs else 0.0,
        "d_trav": None,
    }
    if n:
        if kept is not None:
            median = float(np.median(np.concatenate(kept)))
        else:
            w = width or 64

            def values() -> Iterator[np.ndarray]:
                for status, d_trav in pieces():
                    yield reached(status, d_trav)[1]

            median = float(np.mean(_select(values, sorted({(n - 1) // 2, n // 2}), w, first)))
        out["d_trav"] = {"mean": mean, "std": math.sqrt(m2 / n), "min": lo, "median": median, "max": hi}
    return out


def row_values(row: dict, names: Sequence[str]) -> Columns:
    """The axis values of one table row as (1,) columns (for :func:`batch_inputs`)."""
    return {k: np.asarray([float(row[k])], np.float64) for k in names}


def record_rows(problem: Problem, values: Columns, options: Options, dtype) -> Result:
    """Re-runs a few rows with ``record=True`` (trajectories and force traces).

    Args:
      problem: the problem of the rows.
      values: axis name -> (K,) values of the K rows (K <= :data:`MAX_RECORD_ROWS`).
      options: the sweep's options (``record`` is switched on).
      dtype: the sweep's float dtype.

    Returns:
      a :class:`Result` with a leading K axis; ``trajectory`` is (K, max_steps + 1, 2).
    """
    k = len(next(iter(values.values()))) if values else 0
    if not 0 < k <= MAX_RECORD_ROWS:
        raise SweepError(f"record between 1 and {MAX_RECORD_ROWS} rows at once, got {k}")
    starts, params, env = batch_inputs(problem, values, dtype)
    # buffers sized to the longest of these runs, not to max_steps (see planner.plan_path)
    first = plan_batch(starts, params, env, dataclasses.replace(options, record=False))
    longest = max(int(np.max(np.asarray(first.steps))), 1)
    res = plan_batch(starts, params, env, dataclasses.replace(options, record=True, max_steps=longest))
    return jax.tree.map(np.asarray, res)
