"""The resumable sweep store: finished chunks as Parquet parts beside a manifest.

A sweep to ``OUT`` writes each finished chunk to ``OUT.parts/chunk-NNNNNN.parquet``
next to ``manifest.json``, which holds what defines the sweep (spec, configs and
their sha256, precision, chunk, options). Each part records the manifest's
digest. At the end the parts are streamed into ``OUT`` through a temporary file
and a rename (memory of one part), and the parts folder is removed. A killed
sweep so leaves no half-written table; a resumed one checks every part (readable,
its row count, its columns, its manifest digest), runs again the chunks whose
part is missing or damaged, and gives the same table.
"""

from __future__ import annotations

import fcntl
import functools
import hashlib
import json
import os
import shutil
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ..sweep import METRICS, SUMMARY_IN_MEMORY, Chunk, Columns, summarize_pieces
from .atomic import atomic_write_bytes, process_alive, remove_stale_temporaries
from .tables import (
    DATASET,
    DATASET_META,
    DATASET_PARTS,
    TableError,
    check_dataset,
    columns_to_table,
    status_codes,
    write_tables,
)

__all__ = [
    "MANIFEST_VERSION",
    "StoreError",
    "SweepStore",
    "config_digest",
    "encode_part",
    "read_part",
    "summarize_files",
    "summarize_table",
]

MANIFEST_VERSION = 2  # 2: status stored as labels
_DIGEST_KEY = b"iapf_manifest_sha256"


class StoreError(ValueError):
    """A sweep store that cannot be used as asked; ``str(err)`` is one line."""


def encode_part(cols: Columns, digest: bytes) -> bytes:
    """The Parquet bytes of one part: ``cols`` tagged with the manifest ``digest``."""
    table = columns_to_table(cols)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), _DIGEST_KEY: digest})
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, write_page_checksum=True)  # a flipped byte in the data is caught on reading
    return sink.getvalue().to_pybytes()


def read_part(path) -> pa.Table:
    """A part's table, every page checked against its checksum (ArrowInvalid or OSError when damaged)."""
    try:
        table = pq.read_table(path, page_checksum_verification=True)
        _ = table.schema.names, table.schema.metadata  # decoded now: a damaged name is damage, not a traceback
    except UnicodeDecodeError as err:
        raise pa.ArrowInvalid(f"a damaged string in the footer ({err})") from None
    return table


def config_digest(path) -> str:
    """The sha256 of a config file's bytes (recorded so a resume cannot mix configs)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


class SweepStore:
    """The parts folder of one sweep to ``out``.

    Args:
      out: the final table's path; parts go to ``out`` + ``.parts``.
      manifest: a JSON-ready dict describing the sweep; a resume must match it.
    """

    def __init__(self, out, manifest: dict):
        self.out = Path(out)
        self.parts = Path(str(self.out) + ".parts")
        self.manifest = {"version": MANIFEST_VERSION, **manifest}
        text = json.dumps(self.manifest, sort_keys=True).encode()
        self.digest = hashlib.sha256(text).hexdigest().encode()
        self._checked: dict[int, bool] = {}
        self._lock_fd: int | None = None

    def _part_files(self) -> list[Path]:
        return sorted(self.parts.glob("chunk-*.parquet")) if self.parts.is_dir() else []

    def open(self, resume: bool) -> None:
        """Creates the parts folder, or checks an existing one against the manifest (``resume`` only).

        A folder that holds no part yet (a sweep that failed before its first
        chunk) is taken over whatever its manifest says: there is nothing to lose.
        Temporary files that a killed write left behind are removed. The folder
        stays locked for this store until :meth:`close` or :meth:`finish`.
        """
        try:
            self._open(resume)
        except BaseException:
            self.close()
            raise

    def _open(self, resume: bool) -> None:
        mpath = self.parts / "manifest.json"
        if self.parts.exists() and not self.parts.is_dir():
            raise StoreError(f"{self.parts}: exists and is not a folder; delete it")
        if self._part_files() or (self.parts / "lock").exists():
            self.parts.mkdir(parents=True, exist_ok=True)
            self._lock()  # before reading the manifest: a live writer may be changing it
        if self._part_files():
            if not resume:
                raise StoreError(f"{self.parts} holds an unfinished sweep: resume it, or delete it")
            try:
                old = json.loads(mpath.read_text())
            except (OSError, ValueError):
                raise StoreError(f"{mpath}: missing or unreadable; delete {self.parts} to start afresh") from None
            if not isinstance(old, dict):
                raise StoreError(f"{mpath}: not a sweep manifest; delete {self.parts} to start afresh")
            for key, value in self.manifest.items():
                if old.get(key) != value:
                    raise StoreError(
                        f"resume: the sweep in {self.parts} differs in {key!r}; delete it or rerun it as it was"
                    )
        self.parts.mkdir(parents=True, exist_ok=True)
        self._lock()
        remove_stale_temporaries(self.parts)
        remove_stale_temporaries(self.out.parent, self.out)
        atomic_write_bytes(mpath, json.dumps(self.manifest, indent=1).encode())

    def _lock(self) -> None:
        """Claims the parts folder for this store: an exclusive ``flock`` on ``lock`` (its pid written in it).

        The kernel drops the lock when the holder ends, however it ends, so a
        killed sweep never blocks the next one; a live one does.
        """
        if self._lock_fd is not None:
            return
        fd = os.open(self.parts / "lock", os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            held = False
        except OSError:
            held = True
        if held:
            other = os.read(fd, 32).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise StoreError(f"{self.parts}: another sweep (pid {other}) is writing it; wait for it or stop it")
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self._lock_fd = fd

    def close(self) -> None:
        """Releases the parts folder (the lock); :meth:`finish` and the end of the process do too."""
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None

    def part(self, ch: Chunk) -> Path:
        """The part file of chunk ``ch``."""
        return self.parts / f"chunk-{ch.position:06d}.parquet"

    def _valid(self, ch: Chunk) -> bool:
        """The part of ``ch`` is readable (every page's checksum), has its rows, columns and manifest digest."""
        try:
            table = read_part(self.part(ch))
        except (OSError, pa.ArrowInvalid, UnicodeDecodeError):  # a damaged footer string too
            return False
        return (
            table.num_rows == ch.hi - ch.lo
            and (table.schema.metadata or {}).get(_DIGEST_KEY) == self.digest
            and set(METRICS) <= set(table.schema.names)
        )

    def has(self, ch: Chunk) -> bool:
        """Whether chunk ``ch`` is saved whole (checked once; a damaged part is removed, to run again)."""
        if ch.position not in self._checked:
            ok = self.part(ch).exists() and self._valid(ch)
            if not ok:
                self.part(ch).unlink(missing_ok=True)
            self._checked[ch.position] = ok
        return self._checked[ch.position]

    def damaged(self, chunks: Sequence[Chunk]) -> int:
        """Checks every part of ``chunks`` (see :meth:`has`); returns how many were there but damaged."""
        present = {ch.position for ch in chunks if self.part(ch).exists()}
        return sum(1 for ch in chunks if ch.position in present and not self.has(ch))

    def runs_done(self, chunks: Sequence[Chunk]) -> int:
        """Runs of ``chunks`` already saved whole."""
        return sum(ch.hi - ch.lo for ch in chunks if self.has(ch))

    def encoder(self) -> Callable[[Columns], bytes]:
        """``encode(columns) -> bytes``: a part of this store, as :meth:`write_part` takes it (picklable).

        A cluster sweep encodes each part on the worker that ran it, so the
        driver's turn per chunk is one file write.
        """
        return functools.partial(encode_part, digest=self.digest)

    def write(self, ch: Chunk, cols: Columns) -> None:
        """Saves the columns of chunk ``ch`` (atomically), tagged with the manifest's digest."""
        self.write_part(ch, encode_part(cols, self.digest))

    def write_part(self, ch: Chunk, data: bytes) -> None:
        """Saves the encoded part ``data`` of chunk ``ch`` (from :meth:`encoder`), atomically."""
        atomic_write_bytes(self.part(ch), data)
        self._checked[ch.position] = True

    def finish(self, chunks: Sequence[Chunk], fmt: str | None = None) -> dict:
        """Streams every chunk's part into ``out`` (the manifest as metadata), removes the parts;
        with ``fmt`` ``"dataset"`` the parts folder itself becomes ``out`` (:meth:`_become_dataset`).

        Returns:
          the summary of the table (:func:`iapf_jax.sweep.summarize_pieces`,
          read from the parts: memory of one part, whatever the row count).
        """

        def tables() -> Iterator[pa.Table]:
            for ch in chunks:
                try:
                    t = read_part(self.part(ch))
                except (OSError, pa.ArrowInvalid, UnicodeDecodeError) as err:  # damaged since it was checked
                    self.part(ch).unlink(missing_ok=True)
                    raise StoreError(
                        f"{self.part(ch)}: damaged ({str(err).splitlines()[0]}); removed, so --resume runs its chunk "
                        f"again (the other parts are in {self.parts})"
                    ) from None
                yield t.replace_schema_metadata(
                    {k: v for k, v in (t.schema.metadata or {}).items() if k != _DIGEST_KEY}
                )

        if fmt != DATASET:
            write_tables(tables(), self.out, fmt, metadata=self.manifest)
        summary = summarize_files([self.part(ch) for ch in chunks])
        if fmt == DATASET:
            self._become_dataset(chunks)
        else:
            self.close()
            shutil.rmtree(self.parts)
        return summary

    def recover_dataset(self) -> str | None:
        """Finishes a dataset whose last renames a kill interrupted; returns a line saying what was done, or None.

        :meth:`_become_dataset` (1) writes the part list and metadata into the parts folder and removes its
        manifest and lock, (2) moves an older dataset at ``out`` aside (``.NAME.old-PID``), (3) renames the
        parts folder to ``out``, (4) removes the older one. Killed after (1), the parts folder is a whole
        dataset: it is renamed into place (an older one at ``out`` moved aside and removed, as (2)-(4) do).
        A set-aside folder whose process is gone is removed where ``out`` is there, else renamed back.
        """
        done = (
            self.parts.is_dir()
            and (self.parts / DATASET_META).is_file()
            and (self.parts / DATASET_PARTS).is_file()
            and not (self.parts / "manifest.json").exists()
        )
        olds = []
        for old in sorted(self.out.parent.glob(f".{self.out.name}.old-*")):
            pid = old.name.rpartition(".old-")[2]
            if pid.isdigit() and (int(pid) == os.getpid() or not process_alive(int(pid))):
                olds.append(old)
        said = None
        if done:
            if self.out.exists():  # killed before (2)
                aside = self.out.with_name(f".{self.out.name}.old-{os.getpid()}")
                os.rename(self.out, aside)
                olds.append(aside)
            os.rename(self.parts, self.out)
            said = f"finished {self.out}: a killed sweep had left it whole in {self.parts}"
        elif olds and not self.out.exists():  # killed between (2) and (3), the parts folder not whole
            os.rename(olds.pop(), self.out)
            said = f"restored {self.out}, which a killed sweep had moved aside"
        for old in olds:
            shutil.rmtree(old, ignore_errors=True)
        return said

    def _become_dataset(self, chunks: Sequence[Chunk]) -> None:
        """The parts folder, renamed to ``out``: a folder of Parquet parts in run order, its manifest and its
        part list (:data:`~iapf_jax.io.tables.DATASET_PARTS`: each part's rows, checked by every reader).

        An older dataset at ``out`` is moved aside first and removed after, so
        ``out`` is always a whole dataset or briefly absent, never a mixture.
        """
        parts = {self.part(ch).name: ch.hi - ch.lo for ch in chunks}
        atomic_write_bytes(self.parts / DATASET_PARTS, json.dumps(parts, indent=0).encode())
        atomic_write_bytes(self.parts / DATASET_META, json.dumps(self.manifest, indent=1).encode())
        (self.parts / "manifest.json").unlink()
        (self.parts / "lock").unlink()
        self.close()
        old = None
        if self.out.exists():
            old = self.out.with_name(f".{self.out.name}.old-{os.getpid()}")
            os.rename(self.out, old)
        os.rename(self.parts, self.out)
        if old is not None:
            shutil.rmtree(old)


def summarize_files(files: Sequence[Path], in_memory: int = SUMMARY_IN_MEMORY) -> dict:
    """:func:`iapf_jax.sweep.summarize_pieces` of the rows of Parquet ``files``, read a row group at a time."""

    def pieces() -> Iterator[tuple[np.ndarray, np.ndarray]]:
        for f in files:
            try:  # every column, every page against its checksum (where written with them: tables since 0.2)
                for batch in pq.ParquetFile(f, page_checksum_verification=True).iter_batches():
                    yield status_codes(batch.column("status")), batch.column("d_trav").to_numpy()
            except (PermissionError, FileNotFoundError):
                raise  # not damage: said as it is
            except (OSError, pa.ArrowException, KeyError) as err:
                raise TableError(f"{f}: damaged ({str(err).splitlines()[0] if str(err) else 'unreadable'})") from None

    return summarize_pieces(pieces, in_memory)


def summarize_table(path, in_memory: int = SUMMARY_IN_MEMORY) -> dict:
    """The summary of a written Parquet results table (or dataset folder), read a row group at a time."""
    path = Path(path)
    return summarize_files(check_dataset(path) if path.is_dir() else [path], in_memory)
