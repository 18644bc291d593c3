"""The statistics of a sweep's table: counts, success rate and D_trav moments and median, streamed.

:func:`summarize` takes columns in memory; :func:`summarize_pieces` reads a
table of any size in pieces, in the memory of one piece: moments are combined
piece by piece (Chan et al.), and an exact median over more than
:data:`SUMMARY_IN_MEMORY` reached runs is a radix selection on the float bit
patterns, 16 bits a pass over the pieces. :func:`aggregate` pools runs by two
axes (what a sweep heatmap draws).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import Any

import numpy as np

from ..types import Status

__all__ = [
    "SUMMARY_IN_MEMORY",
    "aggregate",
    "summarize",
    "summarize_pieces",
]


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


def aggregate(x: np.ndarray, y: np.ndarray, status: np.ndarray, d_trav: np.ndarray, steps: np.ndarray, metric: str):
    """Aggregates a metric over every run with the same (x, y) (all other axes pooled).

    Args:
      x, y: (R,) axis values of R runs.
      status: (R,) status labels (or :class:`Status` codes).
      d_trav, steps: (R,) metrics of the runs.
      metric: ``"success"`` (fraction that reached the goal), ``"d_trav"`` (mean
        over the reached runs; NaN where none reached) or ``"steps"`` (mean over
        all runs).

    Returns:
      (ux (X,), uy (Y,), grid (Y, X) float64, count (Y, X) int64): NaN where no run.
    """
    ux, ix = np.unique(x, return_inverse=True)
    uy, iy = np.unique(y, return_inverse=True)
    flat = iy * len(ux) + ix
    size = len(ux) * len(uy)
    count = np.bincount(flat, minlength=size)
    status = np.asarray(status)
    reached = status == (Status.REACHED if status.dtype.kind in "iu" else Status.REACHED.label)
    if metric == "success":
        num, den = np.bincount(flat, reached.astype(np.float64), size), count
    elif metric == "d_trav":
        num = np.bincount(flat, np.where(reached, d_trav, 0.0).astype(np.float64), size)
        den = np.bincount(flat, reached.astype(np.float64), size)
    elif metric == "steps":
        num, den = np.bincount(flat, steps.astype(np.float64), size), count
    else:
        raise ValueError(f"unknown metric {metric!r}")
    with np.errstate(invalid="ignore", divide="ignore"):
        grid = np.where(den > 0, num / np.where(den > 0, den, 1), np.nan)
    return ux, uy, grid.reshape(len(uy), len(ux)), count.reshape(len(uy), len(ux))
