"""Parameter sweeps: axes -> one flat batch -> fixed-size chunks -> ``plan_batch`` -> NumPy columns.

A sweep is the cartesian product of its :class:`Grid` axes, times a block of
joint :class:`Random` samples, for each of one or more problems, run in
chunks of one compiled shape (:func:`run_sweep`, :func:`iter_chunks`), in this
process or through an :class:`Executor` (a Dask cluster:
:class:`iapf_jax.cluster.DaskExecutor`). By concept:

- :mod:`~iapf_jax.sweep.spec`: the axes, their grammar (``"xi=0.1:0.5:5"``),
  :class:`SweepSpec`, the run order and the chunks;
- :mod:`~iapf_jax.sweep.runner`: a chunk's inputs, its run, the chunks of a
  sweep in order or on an executor, and rows re-run with trajectories;
- :mod:`~iapf_jax.sweep.stats`: the table's summary, streamed in pieces, and
  a metric pooled by two axes.

Nothing here does I/O or prints. Tables on disk and the resumable store are
:mod:`iapf_jax.io`.
"""

from .runner import MAX_RECORD_ROWS as MAX_RECORD_ROWS
from .runner import Executor as Executor
from .runner import batch_inputs as batch_inputs
from .runner import check_team_sweep as check_team_sweep
from .runner import chunk_rows as chunk_rows
from .runner import iter_chunks as iter_chunks
from .runner import record_rows as record_rows
from .runner import run_chunk as run_chunk
from .runner import run_sweep as run_sweep
from .runner import status_labels as status_labels
from .runner import team_batch_inputs as team_batch_inputs
from .runner import team_columns as team_columns
from .spec import AXES as AXES
from .spec import MAX_GRID_VALUES as MAX_GRID_VALUES
from .spec import MAX_RUNS as MAX_RUNS
from .spec import METRICS as METRICS
from .spec import POINT_AXES as POINT_AXES
from .spec import RANDOM_BLOCK as RANDOM_BLOCK
from .spec import TEAM_METRICS as TEAM_METRICS
from .spec import Chunk as Chunk
from .spec import Columns as Columns
from .spec import Grid as Grid
from .spec import Random as Random
from .spec import SweepError as SweepError
from .spec import SweepSpec as SweepSpec
from .spec import SweepTooLarge as SweepTooLarge
from .spec import check_sweep as check_sweep
from .spec import chunks as chunks
from .spec import parse_random as parse_random
from .spec import parse_set as parse_set
from .stats import SUMMARY_IN_MEMORY as SUMMARY_IN_MEMORY
from .stats import aggregate as aggregate
from .stats import summarize as summarize
from .stats import summarize_pieces as summarize_pieces

__all__ = (
    "AXES",
    "MAX_GRID_VALUES",
    "MAX_RECORD_ROWS",
    "MAX_RUNS",
    "METRICS",
    "POINT_AXES",
    "RANDOM_BLOCK",
    "SUMMARY_IN_MEMORY",
    "Chunk",
    "Columns",
    "Executor",
    "Grid",
    "Random",
    "SweepError",
    "SweepSpec",
    "SweepTooLarge",
    "TEAM_METRICS",
    "aggregate",
    "batch_inputs",
    "check_team_sweep",
    "check_sweep",
    "chunk_rows",
    "chunks",
    "iter_chunks",
    "parse_random",
    "parse_set",
    "record_rows",
    "run_chunk",
    "run_sweep",
    "status_labels",
    "summarize",
    "summarize_pieces",
    "team_batch_inputs",
    "team_columns",
)
