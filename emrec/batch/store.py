"""The resumable results store: a folder that is a Parquet dataset of part files.

Layout of a store ``RESULTS/``::

    _emrec_batch.json             what the rows were made with (model checksum, points, columns)
    part-<run>-<n>.parquet        the rows of one completed chunk, written as the chunk completes
    data-<run>.parquet            a run's parts merged into one file at the end of the run
    .lock                         held (flock) by the run writing to the store

Every file is written to a hidden temporary name, flushed to disk and renamed into place
(os.replace), so a killed run leaves whole files or none: it loses only the chunks in flight.
A file is done when it has rows (successful or error rows), so a second run skips it.

Merging ("compaction") writes ``data-<run>.parquet`` listing the parts it replaces in its
Parquet metadata, then deletes them; a run killed in between leaves both, and the next run
finishes the deletion before anything else. Readers (`read_store`, `read_results`) skip
replaced parts, so no row is ever read twice. Any Parquet reader can read the folder
(``pandas.read_parquet("RESULTS")``): hidden and ``_`` files are ignored by Arrow's datasets.
"""

from __future__ import annotations

import json
import os
import time
import uuid
from pathlib import Path
from typing import Iterable, Iterator

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from .. import atomic
from ..errors import EmrecError

META_NAME = "_emrec_batch.json"
LOCK_NAME = ".lock"
PART_PREFIX = "part-"
DATA_PREFIX = "data-"
SUFFIX = ".parquet"
#: Parquet key-value metadata of a merged file: the JSON list of the part files it replaces.
REPLACES_KEY = b"emrec_replaces"
STORE_FORMAT = "emrec-batch-results"
STORE_VERSION = 1
#: Rows per Parquet row group when merging parts and exporting (bounded memory).
ROW_GROUP_ROWS = 8192


class BatchError(EmrecError):
    """A batch can't run: bad INPUT or RESULTS, results of another model, a store in use."""


def write_atomically(path: Path, write) -> None:
    """Call write(tmp_path) and rename it to `path`, flushed to the disk: whole file or none."""
    atomic.write_atomically(path, write, durable=True)


def is_store(path: str | os.PathLike) -> bool:
    """True if `path` is a results folder."""
    return (Path(path) / META_NAME).is_file()


def _parquet_files(folder: Path) -> Iterator[Path]:
    for p in sorted(folder.iterdir()):
        if p.suffix == SUFFIX and p.name.startswith((PART_PREFIX, DATA_PREFIX)):
            yield p


def _replaced_by(data_file: Path) -> list[str]:
    md = pq.read_schema(data_file).metadata or {}
    return json.loads(md.get(REPLACES_KEY, b"[]"))


def store_files(folder: str | os.PathLike) -> list[Path]:
    """The Parquet files of a results folder holding its rows, each row in exactly one
    (parts already merged into a data file by a run killed while merging are left out)."""
    files = list(_parquet_files(Path(folder)))
    replaced = {n for f in files if f.name.startswith(DATA_PREFIX) for n in _replaced_by(f)}
    return [f for f in files if f.name not in replaced]


def read_store(folder: str | os.PathLike) -> pa.Table:
    """Every row of a results folder (read-only: no lock needed)."""
    folder = Path(folder)
    meta = json.loads((folder / META_NAME).read_text(encoding="utf-8"))
    tables = [pq.read_table(f).replace_schema_metadata(None) for f in store_files(folder)]
    if not tables:
        return pa.table({name: pa.array([], pa.null()) for name in meta["columns"]})
    return pa.concat_tables(tables)


class ResultStore:
    """A results folder, opened by one run at a time (use as a context manager).

    meta : what the rows are made with; a store made with other values is refused (results of
        two models in one table would be wrong), except for informational keys.
    """

    #: meta keys that must match for a run to add rows to an existing store.
    IDENTITY_KEYS = ("model_sha256", "points", "min_face", "both_detectors", "columns")

    def __init__(self, path: str | os.PathLike, meta: dict, schema: pa.Schema):
        self.path = Path(path)
        self.meta = dict(meta, format=STORE_FORMAT, format_version=STORE_VERSION, columns=schema.names)
        self.schema = schema
        self.run_id = f"{time.strftime('%Y%m%dT%H%M%S')}-{uuid.uuid4().hex[:6]}"
        self._seq = 0
        self._lock_fh = None

    # --- opening -------------------------------------------------------------------------------

    def __enter__(self) -> "ResultStore":
        if self.path.exists() and not self.path.is_dir():
            raise BatchError(f"{self.path} exists and is not a results folder")
        self.path.mkdir(parents=True, exist_ok=True)
        self._lock()
        try:
            self._check_meta()
            for stale in self.path.glob(f"{atomic.TMP_PREFIX}*"):  # files a killed run was writing
                stale.unlink()
            self._finish_compaction()
        except BaseException:
            self._unlock()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self._unlock()

    def _lock(self) -> None:
        try:
            import fcntl
        except ImportError:  # Windows: no lock; don't run two batches on one store
            return
        fh = open(self.path / LOCK_NAME, "a+")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            fh.close()
            raise BatchError(f"{self.path}: another emrec batch run is writing to these results") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"{os.getpid()}\n")
        fh.flush()
        self._lock_fh = fh

    def _unlock(self) -> None:
        if self._lock_fh is not None:
            self._lock_fh.close()  # closing releases the flock
            self._lock_fh = None

    def _check_meta(self) -> None:
        meta_path = self.path / META_NAME
        if not meta_path.exists():
            if any(self._files()):
                raise BatchError(f"{self.path} holds Parquet files but no {META_NAME}: not emrec batch results")
            write_atomically(meta_path, lambda p: p.write_text(json.dumps(self.meta, indent=1)))
            return
        try:
            old = json.loads(meta_path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise BatchError(f"{meta_path}: unreadable ({exc})") from None
        if old.get("format") != STORE_FORMAT or old.get("format_version") != STORE_VERSION:
            raise BatchError(f"{meta_path}: not emrec batch results of format version {STORE_VERSION}")
        for key in self.IDENTITY_KEYS:
            if old.get(key) != self.meta.get(key):
                what = {"model_sha256": f"another model ({old.get('model')})",
                        "points": f"points={old.get('points')!r}",
                        "min_face": f"min_face={old.get('min_face') or 'the default'}",
                        "both_detectors": "both_detectors " + ("on" if old.get("both_detectors") else "off"),
                        "columns": "other columns (another emrec version or model classes)"}[key]
                raise BatchError(
                    f"{self.path} holds results made with {what}; give another --out, "
                    "or run with the same options to add to them")

    # --- files ---------------------------------------------------------------------------------

    def _files(self) -> Iterator[Path]:
        return _parquet_files(self.path)

    def _finish_compaction(self) -> None:
        """Delete parts that a merged file replaces (a run killed while merging)."""
        for f in self._files():
            if f.name.startswith(DATA_PREFIX):
                for name in _replaced_by(f):
                    (self.path / name).unlink(missing_ok=True)

    def files(self) -> list[Path]:
        """The Parquet files holding the rows, each row in exactly one."""
        return store_files(self.path)

    # --- reading -------------------------------------------------------------------------------

    def tables(self, columns: list[str] | None = None) -> Iterator[pa.Table]:
        for f in self.files():
            yield pq.read_table(f, columns=columns, schema=None if columns else self.schema)

    def done_files(self) -> dict[str, bool]:
        """{file: True if it has a successful row} of every file with rows."""
        done: dict[str, bool] = {}
        for t in self.tables(columns=["file", "success"]):
            for file, ok in zip(t.column("file").to_pylist(), t.column("success").to_pylist()):
                done[file] = done.get(file, False) or bool(ok)
        return done

    # --- writing -------------------------------------------------------------------------------

    def write_part(self, table: pa.Table) -> Path:
        """Store the rows of one completed chunk (atomically)."""
        self._seq += 1
        path = self.path / f"{PART_PREFIX}{self.run_id}-{self._seq:06d}{SUFFIX}"
        write_atomically(path, lambda p: pq.write_table(table, p))
        return path

    def drop_error_rows(self) -> int:
        """Remove the error rows of files without a successful row (to retry them); returns the file count."""
        done = self.done_files()
        retry = pa.array([f for f, ok in done.items() if not ok], pa.string())
        if not len(retry):
            return 0
        for f in self.files():
            t = pq.read_table(f, schema=self.schema)
            keep = pc.invert(pc.is_in(t.column("file"), value_set=retry))
            if pc.all(keep).as_py():
                continue
            kept = t.filter(keep)
            md = pq.read_schema(f).metadata
            if len(kept) == 0 and not md:
                f.unlink()
            else:
                write_atomically(f, lambda p: pq.write_table(kept.replace_schema_metadata(md), p))
        return len(retry)

    def compact(self) -> Path | None:
        """Merge the part files into one data file (fewer, larger files read faster)."""
        parts = [f for f in self.files() if f.name.startswith(PART_PREFIX)]
        if len(parts) < 2:
            return None
        path = self.path / f"{DATA_PREFIX}{self.run_id}{SUFFIX}"
        schema = self.schema.with_metadata({REPLACES_KEY: json.dumps([p.name for p in parts]).encode()})
        write_atomically(path, lambda p: _write_parquet(p, schema, (pq.read_table(f, schema=self.schema) for f in parts)))
        for p in parts:
            p.unlink()
        atomic.fsync_dir(self.path)
        return path

    def export(self, out: str | os.PathLike) -> Path:
        """Write every row to one .parquet or .csv file (atomically, streaming part by part)."""
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        if out.suffix.lower() == ".csv":
            write_atomically(out, lambda p: _write_csv(p, self.schema, self.tables()))
        else:
            write_atomically(out, lambda p: _write_parquet(p, self.schema, self.tables()))
        return out


def _batches(schema: pa.Schema, tables: Iterable[pa.Table]) -> Iterator[pa.Table]:
    """Tables regrouped into about ROW_GROUP_ROWS rows each."""
    pending: list[pa.Table] = []
    n = 0
    for t in tables:
        pending.append(t.replace_schema_metadata(schema.metadata))
        n += len(t)
        if n >= ROW_GROUP_ROWS:
            yield pa.concat_tables(pending)
            pending, n = [], 0
    if pending:
        yield pa.concat_tables(pending)


def _write_parquet(path: Path, schema: pa.Schema, tables: Iterable[pa.Table]) -> None:
    with pq.ParquetWriter(path, schema) as writer:
        for t in _batches(schema, tables):
            writer.write_table(t)


def _write_csv(path: Path, schema: pa.Schema, tables: Iterable[pa.Table]) -> None:
    import pyarrow.csv as pcsv

    with pcsv.CSVWriter(path, schema.remove_metadata()) as writer:
        for t in _batches(schema.remove_metadata(), tables):
            writer.write_table(t)
