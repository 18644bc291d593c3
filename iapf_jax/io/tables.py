"""Result tables on disk: a registry of formats (Parquet, CSV), NumPy columns <-> Arrow tables.

A sweep's columns (:func:`iapf_jax.sweep.run_sweep`) become an Arrow table with
``config`` as strings and ``status`` dictionary-encoded over
:meth:`Status.labels`; Parquet files also keep the sweep's metadata (what
produced them), CSV files cannot.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path
from typing import Any, Callable, Iterable

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from ..types import Status
from .atomic import atomic_path

__all__ = [
    "DATASET",
    "DATASET_META",
    "DATASET_PARTS",
    "FORMATS",
    "META_KEY",
    "STATUS_TYPE",
    "TableError",
    "TableFormat",
    "check_dataset",
    "column",
    "columns_to_table",
    "format_for",
    "is_dataset",
    "read_metadata",
    "read_table",
    "register_format",
    "status_array",
    "status_codes",
    "write_table",
    "write_tables",
]

# The Parquet schema-metadata key under which a sweep stores its manifest.
META_KEY = b"iapf_sweep"
# A sweep's table as a folder of Parquet parts (``iapf sweep --format dataset``): the parts folder
# renamed into place, so a table of 10^9 rows is assembled in no time; its manifest is this file
# (pyarrow's dataset reader skips names that start with "_").
DATASET = "dataset"
DATASET_META = "_iapf_sweep.json"
# A dataset's part list: {part file: rows}, so a missing, extra or truncated part is caught.
DATASET_PARTS = "_iapf_parts.json"
STATUS_TYPE = pa.dictionary(pa.int8(), pa.string())


class TableError(ValueError):
    """A table that cannot be named, read or written; ``str(err)`` is one line."""


@dataclasses.dataclass(frozen=True)
class TableFormat:
    """One file format of result tables.

    Attributes:
      name: the format's name (``iapf sweep --format NAME``).
      suffixes: file name suffixes that select it (lowercase, with the dot).
      write: ``write(table, path)``.
      read: ``read(path) -> table``.
      metadata: whether the format keeps a table's schema metadata.
      writer: ``writer(path, schema)`` -> an object with ``write_table(table)``
        and ``close()``, to write a table piece by piece (memory of one piece).
    """

    name: str
    suffixes: tuple[str, ...]
    write: Callable[[pa.Table, Path], None]
    read: Callable[[Path], pa.Table]
    metadata: bool
    writer: Callable[[str, pa.Schema], Any]


FORMATS: dict[str, TableFormat] = {}


def register_format(fmt: TableFormat) -> TableFormat:
    """Adds ``fmt`` to :data:`FORMATS`."""
    FORMATS[fmt.name] = fmt
    return fmt


register_format(
    TableFormat(
        "parquet",
        (".parquet", ".pq"),
        lambda t, p: pq.write_table(t, p, write_page_checksum=True),  # a flipped byte is caught on reading
        pq.read_table,
        True,
        functools.partial(pq.ParquetWriter, write_page_checksum=True),
    )
)
register_format(
    TableFormat("csv", (".csv",), lambda t, p: pacsv.write_csv(t, p), pacsv.read_csv, False, pacsv.CSVWriter)
)


def format_for(path, name: str | None = None) -> TableFormat:
    """The format of ``path``: ``name`` if given (it must agree with a known suffix), else by suffix."""
    suffix = Path(path).suffix.lower()
    by_suffix = next((f for f in FORMATS.values() if suffix in f.suffixes), None)
    if name is not None:
        if name not in FORMATS:
            raise TableError(f"unknown table format {name!r} (formats: {', '.join(FORMATS)})")
        if by_suffix is not None and by_suffix.name != name:
            raise TableError(f"format {name} does not match {path} (a {by_suffix.name} name)")
        return FORMATS[name]
    if by_suffix is None:
        known = ", ".join(s for f in FORMATS.values() for s in f.suffixes)
        raise TableError(f"{path}: name it with one of {known}, or give the format")
    return by_suffix


def status_array(status) -> pa.DictionaryArray:
    """(R,) status labels or codes -> a dictionary array over every :class:`Status` label."""
    labels = pa.array(Status.labels())
    status = np.asarray(status)
    if status.dtype.kind in "iu":
        codes = status.astype(np.int8)
    else:
        codes = Status.codes(status)
        if np.any(codes < 0):
            raise TableError(f"unknown status in {sorted(set(status.tolist()) - set(Status.labels()))}")
    return pa.DictionaryArray.from_arrays(pa.array(codes, pa.int8()), labels)


def status_codes(col) -> np.ndarray:
    """(R,) int8 :class:`Status` codes of a ``status`` column (dictionary-encoded, strings or ints)."""
    if pa.types.is_integer(col.type):
        return col.to_numpy().astype(np.int8)
    chunks = col.chunks if isinstance(col, pa.ChunkedArray) else [col]
    if pa.types.is_dictionary(col.type):  # map the (few) dictionary values, then index: no per-row strings
        parts = [
            Status.codes(np.asarray(c.dictionary.to_pylist(), str))[c.indices.to_numpy(zero_copy_only=False)]
            for c in chunks
        ]
        return np.concatenate(parts) if parts else np.zeros(0, np.int8)
    return Status.codes(np.asarray(col.to_pylist(), dtype=str))


def columns_to_table(cols: dict[str, np.ndarray]) -> pa.Table:
    """An Arrow table of a sweep's columns (``config`` as strings, ``status`` dictionary-encoded)."""
    arrays = {}
    for k, v in cols.items():
        if k == "status":
            arrays[k] = status_array(v)
        elif k == "config":
            arrays[k] = pa.array(np.asarray(v).tolist(), pa.string())
        else:
            arrays[k] = pa.array(v)
    return pa.table(arrays)


def write_table(table: pa.Table | dict, path, fmt: str | None = None, metadata: dict | None = None) -> Path:
    """Writes ``table`` (or NumPy columns) to ``path`` atomically; ``metadata`` kept where the format can.

    Returns:
      ``path`` as a :class:`pathlib.Path`.
    """
    if isinstance(table, dict):
        table = columns_to_table(table)
    f = format_for(path, fmt)
    if metadata is not None and f.metadata:
        meta = dict(table.schema.metadata or {})
        meta[META_KEY] = json.dumps(metadata).encode()
        table = table.replace_schema_metadata(meta)
    with atomic_path(path) as tmp:
        f.write(table, tmp)
    return Path(path)


def write_tables(tables: Iterable[pa.Table], path, fmt: str | None = None, metadata: dict | None = None) -> int:
    """Writes ``tables`` (one schema) one after another into one file at ``path``, atomically.

    Memory stays that of one table; returns the number of rows written.
    """
    f = format_for(path, fmt)
    rows, writer = 0, None
    with atomic_path(path) as tmp:
        try:
            for t in tables:
                if writer is None:
                    schema = t.schema
                    if metadata is not None and f.metadata:
                        schema = schema.with_metadata({**(schema.metadata or {}), META_KEY: json.dumps(metadata)})
                    writer = f.writer(str(tmp), schema)
                writer.write_table(t.replace_schema_metadata(schema.metadata))
                rows += t.num_rows
        finally:
            if writer is not None:
                writer.close()
        if writer is None:
            raise TableError(f"{path}: no rows to write")
    return rows


def is_dataset(path) -> bool:
    """Whether ``path`` is a results folder written by ``iapf sweep --format dataset``."""
    return Path(path).is_dir() and (Path(path) / DATASET_META).is_file()


def check_dataset(path) -> list[Path]:
    """The part files of the results dataset ``path``, in run order, checked against its part list (each
    part there, no other, each with its rows; a dataset written before part lists: its parts as found).

    Raises:
      TableError: a part missing, extra or not of its row count, or an unreadable part list.
    """
    path = Path(path)
    found = sorted(path.glob("*.parquet"))
    listing = path / DATASET_PARTS
    if not listing.exists():
        return found
    try:
        parts = json.loads(listing.read_text())
        rows = {str(k): int(v) for k, v in parts.items()}
    except (OSError, ValueError, AttributeError, TypeError) as err:
        raise TableError(f"{path}: unreadable {DATASET_PARTS}: {err}") from None
    names = {p.name for p in found}
    missing = sorted(set(rows) - names)
    extra = sorted(names - set(rows))
    if missing or extra:
        what = f"{len(missing)} part(s) missing ({missing[0]}" if missing else f"an extra part ({extra[0]}"
        raise TableError(f"{path}: damaged results dataset: {what}, ...); run the sweep again")
    for p in found:
        try:
            n = pq.read_metadata(p).num_rows
        except (OSError, pa.ArrowInvalid, UnicodeDecodeError) as err:
            raise TableError(
                f"{path}: damaged results dataset: {p.name} unreadable ({str(err).splitlines()[0]})"
            ) from None
        if n != rows[p.name]:
            raise TableError(f"{path}: damaged results dataset: {p.name} has {n} rows, not {rows[p.name]}")
    return found


def _read_dataset(path: Path) -> tuple[pa.Table, dict | None]:
    meta = _read_dataset_meta(path)
    parts = check_dataset(path)
    try:
        table = pq.read_table([str(p) for p in parts], page_checksum_verification=True)
        _ = table.schema.names  # decoded now: a damaged name is damage
    except (OSError, pa.ArrowInvalid, UnicodeDecodeError) as err:
        raise TableError(f"{path}: not a readable results dataset: {str(err).splitlines()[0]}") from None
    return table.replace_schema_metadata(None), meta


def _file_format(path: Path) -> TableFormat:
    """The format of the results file ``path`` (by suffix; Parquet if unknown); TableError if there is none."""
    if not path.is_file():
        raise TableError(f"{path}: no such results file")
    return next((f for f in FORMATS.values() if path.suffix.lower() in f.suffixes), FORMATS["parquet"])


def _unreadable(path: Path, err: Exception) -> TableError:
    return TableError(f"{path}: not a readable results table: {str(err).splitlines()[0]}")


def _manifest(raw, path: Path, what: str = f"{META_KEY.decode()} metadata") -> dict:
    """The sweep manifest in the JSON text ``raw`` (``what`` names where it came from in errors)."""
    try:
        meta = json.loads(raw)
    except ValueError:
        raise TableError(f"{path}: malformed {what}") from None
    if not isinstance(meta, dict):
        raise TableError(f"{path}: malformed {what}")
    return meta


def _read_dataset_meta(path: Path) -> dict:
    if not is_dataset(path):
        raise TableError(f"{path}: a folder, and not a results dataset (no {DATASET_META} in it)")
    try:
        raw = (path / DATASET_META).read_text()
    except OSError as err:
        raise TableError(f"{path}: unreadable {DATASET_META}: {err}") from None
    return _manifest(raw, path, DATASET_META)


def read_metadata(path) -> dict | None:
    """The sweep manifest a results table (file or dataset folder) carries, without reading its rows.

    Returns None for a table without one (a CSV file, or a table not written by a sweep).

    Raises:
      TableError: no such table, unreadable, or malformed metadata.
    """
    path = Path(path)
    if path.is_dir():
        return _read_dataset_meta(path)
    if not _file_format(path).metadata:
        return None
    try:
        raw = (pq.read_schema(path).metadata or {}).get(META_KEY)
    except (pa.ArrowInvalid, OSError, UnicodeDecodeError) as err:
        raise _unreadable(path, err) from None
    return None if raw is None else _manifest(raw, path)


def read_table(path) -> tuple[pa.Table, dict | None]:
    """Reads a results table (format by suffix; Parquet if unknown; a dataset folder of
    ``iapf sweep --format dataset``); returns (table, metadata or None).

    Raises:
      TableError: no such file, unreadable, or malformed metadata.
    """
    path = Path(path)
    if path.is_dir():
        return _read_dataset(path)
    f = _file_format(path)
    try:
        table = f.read(path)
        _ = table.schema.names, table.schema.metadata  # decoded now: a damaged name is damage
    except (pa.ArrowInvalid, OSError, UnicodeDecodeError) as err:
        raise _unreadable(path, err) from None
    raw = (table.schema.metadata or {}).get(META_KEY)
    return table, None if raw is None else _manifest(raw, path)


def column(table: pa.Table, name: str) -> np.ndarray:
    """One column as a NumPy array (dictionary and string columns as str arrays)."""
    col = table.column(name)
    if pa.types.is_dictionary(col.type):
        col = pc.cast(col, pa.string())
    if pa.types.is_string(col.type) or pa.types.is_large_string(col.type):
        return np.asarray(col.to_pylist(), dtype=str)
    return col.to_numpy()
