"""The positions a lane pool's runs visited, kept while they run, and their paths back on the host.

The pool (:func:`~.pool.run_pool` with a ``capacity``) writes each running lane's
positions of a segment to the next free block of a fixed buffer; a run's path
is then its start followed by its blocks in order. A batch records its paths
at the cost of one scatter per segment, instead of a second, recording pass.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..types import Array

__all__ = [
    "HostTrace",
    "Trace",
    "blocks_needed",
    "host_trace",
    "trace_paths",
]


class Trace(NamedTuple):
    """The positions a pool's runs visited, in blocks of one segment.

    Attributes:
      blocks: (C, segment, 2) the position after each step call of one segment
        of one run (a stopped run stays put).
      run: (C,) int32 the run (row of the batch) each block belongs to; the
        batch size or more when unused.
      seq: (C,) int32 the block's segment index within its run (0: its first).
      used: () int32 blocks asked for ((D,) one per device of a split batch);
        above the capacity, the later ones were dropped.
    """

    blocks: Array
    run: Array
    seq: Array
    used: Array


def blocks_needed(steps, segment: int) -> np.ndarray:
    """Blocks a run of ``steps`` moves writes: one per segment it is running at the start of.

    A run of ``steps`` moves makes steps + 1 step calls (the last one decides
    its status and does not move), from the start of a segment.
    """
    return -(-(np.asarray(steps, np.int64) + 1) // segment)


class HostTrace(NamedTuple):
    """A :class:`Trace` on the host, its blocks ordered by run and segment once (see :func:`host_trace`)."""

    blocks: np.ndarray  # (C, segment, 2)
    order: np.ndarray  # (C,) block indices by run, then by segment
    by_run: np.ndarray  # (C,) the run of each block in that order


def host_trace(trace: Trace | HostTrace) -> HostTrace:
    """``trace`` copied to the host and indexed, for several :func:`trace_paths` calls."""
    if isinstance(trace, HostTrace):
        return trace
    run, seq = np.asarray(trace.run), np.asarray(trace.seq)
    order = np.lexsort((seq, run))
    return HostTrace(blocks=np.asarray(trace.blocks), order=order, by_run=run[order])


def trace_paths(trace: Trace | HostTrace, rows, starts, steps, n_blocks: int) -> tuple[np.ndarray, np.ndarray]:
    """The paths of runs ``rows`` from a pool's :class:`Trace` (NumPy, on the host).

    Args:
      trace: the batch's trace, or its :func:`host_trace` (which indexes it once).
      rows: (L,) int runs wanted.
      starts: (L, 2) their start points.
      steps: (L,) their moves (the batch's ``Result.steps``).
      n_blocks: blocks per path in the output (static shape, >= 1); at least
        :func:`blocks_needed` of a run for its path to be whole.

    Returns:
      (paths (L, n_blocks segment, 2): the start, then the position after each
      move, padded with the final position (a whole path has steps + 1 points,
      at most n_blocks segment; a run with no block is its start repeated);
      complete (L,) bool: whether every block of the run is there and fits in
      ``n_blocks``).
    """
    if n_blocks < 1:
        raise ValueError(f"n_blocks must be >= 1, got {n_blocks}")
    tr = host_trace(trace)
    rows = np.asarray(rows, np.int64)
    starts = np.asarray(starts)
    seg = tr.blocks.shape[1]
    first = np.searchsorted(tr.by_run, rows, "left")
    have = np.searchsorted(tr.by_run, rows, "right") - first
    need = blocks_needed(steps, seg)
    complete = (have == need) & (need <= n_blocks)
    paths = np.empty((len(rows), n_blocks * seg, 2), starts.dtype)
    paths[:] = starts[:, None]
    some = np.flatnonzero(have > 0)
    if len(some):
        j = np.arange(n_blocks)
        last = np.minimum(have[some], n_blocks) - 1
        got = tr.blocks[tr.order[first[some, None] + np.minimum(j, last[:, None])]]  # (l, n_blocks, segment, 2)
        got = got.astype(starts.dtype, copy=False)
        final = got[np.arange(len(some)), last, -1]  # a stopped run's blocks end at its final position
        got = np.where((j[None, :] > last[:, None])[:, :, None, None], final[:, None, None], got)
        # the position after the last step call is the final one, which a whole path has before it (at steps)
        paths[some, 1:] = got.reshape(len(some), n_blocks * seg, 2)[:, :-1]
    return paths, complete
