"""A sweep's manifest: what defines a sweep, and whether a finished table is that sweep's.

The manifest (the spec, the configs with their sha256, the precision, the
chunk, the options and the run count) is what a resumed sweep must match. The
resumable store (:class:`~iapf_jax.io.store.SweepStore`) keeps it beside the
parts and tags each part with its digest; a finished table carries it as
metadata (Parquet's schema, a dataset folder's ``_iapf_sweep.json``), and
:func:`finished_table` checks a table against it without reading its rows.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Sequence
from pathlib import Path

from ..sweep import SweepSpec
from ..types import Options
from .store import config_digest
from .tables import FORMATS, TableError, check_dataset, format_for, read_metadata

__all__ = [
    "Finished",
    "finished_table",
    "sweep_manifest",
]


class Finished(enum.Enum):
    """What a written table at a sweep's output path is, as :func:`finished_table` finds it."""

    SAME = "same"  # this sweep's finished table (its manifest matches)
    OTHER = "other"  # another sweep's, no sweep's, or unreadable
    UNRECORDED = "unrecorded"  # a format that keeps no manifest (CSV): it cannot be checked
    DAMAGED = "damaged"  # this sweep's dataset, with a part missing, extra or cut short


def sweep_manifest(
    spec: SweepSpec, configs: Sequence, names: Sequence[str], precision: str, chunk: int, options: Sequence[Options]
) -> dict:
    """The JSON-ready manifest of a sweep (without the store's ``version``, which the store adds).

    Args:
      spec: the sweep's axes.
      configs: the config file paths, one per problem (recorded resolved, with their sha256).
      names: the problems' names, one per config (the ``config`` column).
      precision: ``"float32"`` or ``"float64"``.
      chunk: runs per compiled batch.
      options: the :class:`Options` of each problem.
    """
    return {
        "spec": spec.to_json(),
        "configs": [
            {"path": str(Path(path).resolve()), "name": n, "sha256": config_digest(path)}
            for path, n in zip(configs, names)
        ],
        "precision": precision,
        "chunk": chunk,
        "options": [dataclasses.asdict(o) for o in options],
        "runs": spec.runs * len(names),
    }


def finished_table(out, manifest: dict) -> Finished:
    """Whether the table (file or dataset folder) at ``out`` is the finished table of the sweep ``manifest``.

    Only the table's metadata is read: a finished table of 10^9 rows is
    checked at the cost of its manifest.
    """
    out = Path(out)
    try:
        meta, readable = read_metadata(out), True
    except TableError:
        meta, readable = None, False
    if readable and meta == manifest and out.is_dir():
        try:
            check_dataset(out)  # every part there, with its rows (the footers only)
        except TableError:
            return Finished.DAMAGED
    if readable and meta is None and not out.is_dir() and not FORMATS[format_for(out).name].metadata:
        return Finished.UNRECORDED
    if not readable or meta != manifest:
        return Finished.OTHER
    return Finished.SAME
