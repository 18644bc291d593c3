"""The resumable sweep store: finished chunks as Parquet parts beside a manifest.

A sweep to ``OUT`` writes each finished chunk to ``OUT.parts/chunk-NNNNNN.parquet``
next to ``manifest.json``, which holds what defines the sweep (spec, configs and
their sha256, precision, chunk, options). At the end the parts are joined into
``OUT`` through a temporary file and a rename, and the parts folder is removed.
A killed sweep so leaves no half-written table, and a resumed one reruns only
the missing chunks (after checking the manifest matches) and gives the same table.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Sequence
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from ..sweep import Chunk, Columns
from .atomic import atomic_write_bytes
from .tables import columns_to_table, write_table

MANIFEST_VERSION = 2  # 2: status stored as labels


class StoreError(ValueError):
    """A sweep store that cannot be used as asked; ``str(err)`` is one line."""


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

    def open(self, resume: bool) -> None:
        """Creates the parts folder, or checks an existing one against the manifest (``resume`` only)."""
        mpath = self.parts / "manifest.json"
        if self.parts.exists():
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
        atomic_write_bytes(mpath, json.dumps(self.manifest, indent=1).encode())

    def part(self, ch: Chunk) -> Path:
        """The part file of chunk ``ch``."""
        return self.parts / f"chunk-{ch.position:06d}.parquet"

    def has(self, ch: Chunk) -> bool:
        """Whether chunk ``ch`` is already saved."""
        return self.part(ch).exists()

    def runs_done(self, chunks: Sequence[Chunk]) -> int:
        """Runs of ``chunks`` already saved."""
        return sum(ch.hi - ch.lo for ch in chunks if self.has(ch))

    def write(self, ch: Chunk, cols: Columns) -> None:
        """Saves the columns of chunk ``ch`` (atomically)."""
        sink = pa.BufferOutputStream()
        pq.write_table(columns_to_table(cols), sink)
        atomic_write_bytes(self.part(ch), sink.getvalue().to_pybytes())

    def finish(self, chunks: Sequence[Chunk], fmt: str | None = None) -> pa.Table:
        """Joins every chunk's part into ``out`` (with the manifest as metadata) and removes the parts."""
        table = pa.concat_tables([pq.read_table(self.part(ch)) for ch in chunks])
        write_table(table, self.out, fmt, metadata=self.manifest)
        shutil.rmtree(self.parts)
        return table
