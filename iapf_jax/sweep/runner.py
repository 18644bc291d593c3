"""Running a sweep: axes -> one flat batch -> fixed-size chunks -> ``plan_batch`` -> NumPy columns.

Every chunk has exactly ``chunk`` rows (the last one is padded by repeating its
last row, and the padding is dropped), every parameter leaf is a (chunk,)
array and every goal a (chunk, 2) array, so one compilation per (obstacle
count, chunk, dtype, options) serves every chunk of every problem. Only the
metrics come back (memory linear in the chunk); trajectories are recorded on
request for a bounded set of rows (:func:`record_rows`).

Chunks run in this process, in run order, or through an :class:`Executor`
(e.g. :class:`iapf_jax.cluster.DaskExecutor`, the chunks on a Dask cluster),
as they finish. Nothing here does I/O or prints; progress goes to an optional
callback. Tables on disk and the resumable store are :mod:`iapf_jax.io`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Hashable, Iterable, Iterator, Sequence
from typing import Any, Protocol, TypeVar

import jax
import numpy as np

from ..batch import plan_batch, plan_team_batch
from ..layout import host_env, pad_host
from ..team import Team, TeamProblem, TeamResult
from ..types import Options, Params, Problem, Result, Status
from .spec import MAX_RUNS, POINT_AXES, Chunk, Columns, SweepError, SweepSpec, check_sweep, chunks

__all__ = [
    "Executor",
    "K",
    "MAX_RECORD_ROWS",
    "batch_inputs",
    "check_team_sweep",
    "chunk_rows",
    "iter_chunks",
    "record_rows",
    "run_chunk",
    "run_sweep",
    "status_labels",
    "team_batch_inputs",
    "team_columns",
]

K = TypeVar("K", bound=Hashable)
# Trajectories cost (max_steps + 1) * 2 floats a run: record at most this many.
MAX_RECORD_ROWS = 64


class Executor(Protocol):
    """Runs calls away from this process and hands their results back as they finish.

    :class:`iapf_jax.cluster.DaskExecutor` runs them on a Dask cluster. The
    calls and their arguments are picklable (module-level functions, host
    arrays), so they may travel to other processes or machines.
    """

    def run(
        self, calls: Iterable[tuple[K, Callable, tuple]], *, precision: str, describe: Callable[[K], str]
    ) -> Iterator[tuple[K, Any, Any]]:
        """Runs ``fn(*args)`` of every ``(key, fn, args)``; yields ``(key, result, info)``, each once.

        Args:
          calls: the calls, taken lazily (an executor keeps a bounded number in flight).
          precision: ``"float32"`` or ``"float64"``, what the calls compute in
            (a worker process is set up for it before its first call).
          describe: ``describe(key)`` names a call in an error.

        Yields:
          ``(key, fn(*args), info)`` in the order the calls finish; ``info`` is
          what the call cost where it ran (given to ``iter_chunks(on_call=...)``).

        Raises (after every other call is back): an error naming
        ``describe(key)`` of the first call that failed.
        """
        ...


def batch_inputs(problem: Problem, values: Columns, dtype, n_obstacles: int | None = None):
    """The (B, 2) starts, (B,)-leaf params and env with (B, 2) goal of rows ``values``.

    Args:
      problem: the problem whose base start, params and goal the axes override.
      values: axis name -> (B,) values (every column the same length B).
      dtype: float dtype of the run (numpy arrays are built in it).
      n_obstacles: pad the world to this many obstacles, at least its own
        (:func:`iapf_jax.layout.pad_host`; ``Env.obstacle_mask``: the runs are the
        same, bit for bit), so problems of different sizes share one compiled
        program; None: as it is.

    Returns:
      NumPy arrays only (floats in ``dtype``, the mask bool): they go to the
      device as the arguments of the compiled call.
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
    # host (NumPy) arrays, padded in NumPy: jnp.asarray here would compile small
    # conversion programs of its own
    env = host_env(problem.env, dtype)._replace(goal=goal)
    if n_obstacles is not None:  # a mask even when full: one pytree shape
        env = pad_host(env, n_obstacles)
    return starts, Params(**leaves), env


def team_batch_inputs(problem: TeamProblem, values: Columns, dtype, n_obstacles: int | None = None):
    """:func:`batch_inputs` of a team problem: the shared :class:`~iapf_jax.team.Team`, (B,)-leaf params
    and the env, NumPy arrays in ``dtype``. Gain axes only (a team has no one start or goal to sweep)."""
    dtype = np.dtype(dtype)
    b = len(next(iter(values.values())))
    points = [k for k in POINT_AXES if k in values]
    if points:
        raise SweepError(f"a team config sweeps gains only, not {', '.join(points)} (its robots' places are its own)")
    team = Team._make(np.asarray(x, dtype) for x in problem.team)
    leaves: dict[str, Any] = {}
    for name in Params._fields:
        base = float(np.asarray(getattr(problem.params, name)))
        leaves[name] = np.broadcast_to(np.asarray(values.get(name, base), dtype), (b,)).copy()
    env = host_env(problem.env, dtype)
    if n_obstacles is not None:
        env = pad_host(env, n_obstacles)
    return team, Params(**leaves), env


def team_columns(res: TeamResult, n: int) -> Columns:
    """The metric columns of ``n`` team runs: :data:`~iapf_jax.sweep.spec.METRICS` read for a team (status
    and steps the team's; ``e_rg`` the largest goal distance left, ``d_trav`` the robots' paths summed,
    ``min_clearance`` the least of any robot to a disc or another robot, ``final_x``/``final_y`` robot
    0's) and :data:`~iapf_jax.sweep.spec.TEAM_METRICS` (robots reached, the least robot-robot gap)."""
    res = jax.tree.map(lambda x: np.asarray(x)[:n], res)
    robots = res.robots
    return dict(
        status=status_labels(res.status),
        steps=res.steps.astype(np.int32),
        e_rg=robots.e_rg.max(axis=1),
        d_trav=robots.d_trav.sum(axis=1),
        min_clearance=robots.min_clearance.min(axis=1),
        final_x=robots.final[:, 0, 0].copy(),
        final_y=robots.final[:, 0, 1].copy(),
        robots_reached=(robots.status == Status.REACHED).sum(axis=1).astype(np.int32),
        min_separation=res.min_separation,
    )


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
      metrics of :data:`~iapf_jax.sweep.spec.METRICS` (status labels, steps int32, floats in ``dtype``).
    """
    n = hi - lo
    if not 0 < n <= chunk:
        raise ValueError(f"rows {lo}:{hi} do not fit a chunk of {chunk}")
    values = spec.rows(lo, hi)
    # Pad to the chunk (one compiled shape) by repeating the last row; the padding is
    # never run by the pool engine (plan_batch's ``valid``): a short chunk costs its own runs only.
    padded = {k: np.concatenate([v, np.repeat(v[-1:], chunk - n)]) for k, v in values.items()}
    if isinstance(problem, TeamProblem):  # a team to a lane of the same pool
        team, params, env = team_batch_inputs(problem, padded, dtype, n_obstacles)
        teams = plan_team_batch(team, params, env, dataclasses.replace(options, record=False), valid=n)
        return {**values, **team_columns(teams, n)}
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


def check_team_sweep(problems: Sequence[Problem | TeamProblem], spec: SweepSpec) -> None:
    """SweepError unless the problems are all teams or all one robot, and a team sweep sweeps gains only."""
    teams = [isinstance(p, TeamProblem) for p in problems]
    if any(teams) and not all(teams):
        raise SweepError("a sweep's configs are all teams or all one robot (their tables have other columns)")
    points = [k for k in POINT_AXES if k in spec.names]
    if any(teams) and points:
        raise SweepError(f"a team config sweeps gains only, not {', '.join(points)} (its robots' places are its own)")


def _options_per_problem(problems: Sequence[Problem], options) -> list[Options]:
    if options is None:
        return [Options(max_steps=p.max_steps) for p in problems]
    per = [options] * len(problems) if isinstance(options, Options) else list(options)
    if len(per) != len(problems):
        raise ValueError(f"got {len(per)} options for {len(problems)} problems")
    return per


def iter_chunks(
    problems: Sequence[Problem],
    spec: SweepSpec,
    *,
    options: Options | Sequence[Options] | None = None,
    chunk: int = 4096,
    dtype=np.float32,
    skip: Callable[[Chunk], bool] | None = None,
    max_runs: int = MAX_RUNS,
    executor: Executor | None = None,
    on_call: Callable[[Chunk, Any], None] | None = None,
    encode: Callable[[Columns], Any] | None = None,
) -> Iterator[tuple[Chunk, Any]]:
    """Yields ``(chunk, columns)`` for each chunk not skipped: in run order, or as they finish on an executor.

    ``options`` is one :class:`Options` for every problem or one per problem
    (default: ``Options(max_steps=problem.max_steps)``). Columns are those of
    :func:`run_chunk` plus ``config`` (the problem's name) and ``run`` (the
    global run id, int64), first.

    With an ``executor`` (:class:`Executor`; e.g.
    ``iapf_jax.cluster.DaskExecutor(client, cache_dir=...)``, the workers of a
    Dask cluster, a bounded window at a time) the chunks run there and come
    back in the order they finish; each worker compiles once per (obstacle
    count, chunk, dtype, options), or reads the program from the executor's
    persistent compilation cache when another worker put it there.
    ``on_call(chunk, info)`` gets what each chunk cost where it ran (for Dask:
    :class:`iapf_jax.cluster.CallInfo`). ``encode(columns)``, when given, runs
    where the chunk ran (a picklable function, e.g. ``functools.partial`` of a
    module-level one) and its result is yielded in place of the columns:
    ``iapf sweep`` makes each part's Parquet bytes on the worker, so the driver
    only writes them.

    Raises (before any run): SweepError if the sweep has more than ``max_runs``
    runs or a value overflows ``dtype``. On an executor, after every other
    chunk is back: the executor's error naming the first chunk that failed
    (Dask: :class:`iapf_jax.cluster.CallFailed`; a deterministic error is not
    retried, a killed worker's chunks are run again elsewhere).
    """
    check_sweep(spec, len(problems), dtype, max_runs)
    check_team_sweep(problems, spec)
    per_problem = _options_per_problem(problems, options)
    # worlds of different sizes padded to the largest: one compiled program for all
    counts = {int(np.shape(p.env.obstacles)[0]) for p in problems}
    n_obstacles = max(counts) if len(counts) > 1 else None
    todo = (ch for ch in chunks(spec, len(problems), chunk) if skip is None or not skip(ch))
    if executor is None:
        for ch in todo:
            yield ch, chunk_rows(problems[ch.case], spec, ch, chunk, per_problem[ch.case], dtype, n_obstacles, encode)
        return
    # host arrays travel to the workers (a jax.Array would pickle through the device)
    shipped = [jax.tree.map(np.asarray, p) for p in problems]
    dtype_name = np.dtype(dtype).name
    calls = (
        (ch, chunk_rows, (shipped[ch.case], spec, ch, chunk, per_problem[ch.case], dtype_name, n_obstacles, encode))
        for ch in todo
    )

    def describe(ch) -> str:
        return f"chunk {ch.position} (config {problems[ch.case].name!r}, runs {ch.lo}:{ch.hi})"

    for ch, rows, info in executor.run(calls, precision=dtype_name, describe=describe):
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
    executor: Executor | None = None,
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
      executor: where the chunks run (see :func:`iter_chunks`), e.g.
        ``iapf_jax.cluster.DaskExecutor(client, cache_dir=...)`` for a Dask
        cluster; None: in this process. The table is the same, row for row.

    Returns:
      column name -> (R,) array: ``config`` (str), ``run`` (int64), the axes
      (``spec.names``, float64) and :data:`~iapf_jax.sweep.spec.METRICS` (``status`` as labels).
      ``iapf_jax.io.tables.write_table`` writes it as Parquet or CSV.
    """
    problems = [problems] if isinstance(problems, (Problem, TeamProblem)) else list(problems)
    total, done, parts = len(problems) * spec.runs, 0, []
    for ch, cols in iter_chunks(
        problems,
        spec,
        options=options,
        chunk=chunk,
        dtype=dtype,
        max_runs=max_runs,
        executor=executor,
    ):
        parts.append((ch.position, cols))
        done += ch.hi - ch.lo
        if progress is not None:
            progress(done, total)
    if not parts:
        return {}
    parts.sort(key=lambda p: p[0])  # an executor returns chunks as they finish
    return {k: np.concatenate([p[k] for _, p in parts]) for k in parts[0][1]}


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
