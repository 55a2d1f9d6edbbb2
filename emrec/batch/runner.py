"""Recognition at scale on a Dask cluster (dask.distributed): a local one or a real multi-machine one.

The driver (this process) cuts the list of images into chunks and keeps a bounded number of
chunk tasks in flight (a sliding window over as_completed), so memory stays bounded for any
number of images. Each worker process builds one Recognizer when it joins (RecognizerPlugin,
a Dask worker plugin), with OpenCV, OpenMP and BLAS at one thread: one single-threaded worker
per core is the fastest layout for this pipeline. A file that fails is a row with its error,
never a stopped batch: StepErrors and unexpected exceptions are caught per file in the worker,
and a chunk whose worker died is retried image by image, so only the culprit gets an error row.

Workers read the images and the results come back to the driver, which alone writes them:
on a multi-machine cluster the image paths must be valid on every worker (a shared file system),
the results folder only on the driver. The model file is sent to the workers with the plugin.
"""

from __future__ import annotations

import hashlib
import logging
import os
import sys
import tempfile
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Sequence

from .. import __version__
from ..acquisition import DetectorOptions
from ..datasets import is_image_file, load_dataset
from ..errors import DatasetError, StepError
from ..model import EmrecModel
from ..recognizer import Recognizer, default_model_path
from .rows import (STEP_WORKER, error_row, normalise_path, result_rows, result_schema, rows_table,
                   step_error_row, unexpected_error_row)
from .store import BatchError, ResultStore, is_store, read_store

log = logging.getLogger("emrec.batch")

#: Images per task: large enough that the scheduler's per-task cost (about a millisecond) is
#: small against the work (10-50 ms per image), small enough to spread over the workers evenly.
DEFAULT_CHUNK_SIZE = 32
#: Tasks in flight per worker thread: one running, one queued so no worker waits for the driver.
TASKS_PER_THREAD = 2
#: Thread-count variables set to 1 in every worker (before numpy and OpenCV load).
SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

#: Dask settings of the local cluster (measured on this 2-core machine, see docs/batch.md):
#: - Dask's nannies set MALLOC_TRIM_THRESHOLD_, which also switches off glibc's adaptive mmap
#:   threshold: every image-sized array is then mapped and unmapped again, 10-20% more CPU per
#:   image. None leaves the variable unset (Dask's way to drop one of its pre-spawn variables).
#: - Dask's housekeeping (event-loop ticks every 20 ms, the statistical profiler, memory and system
#:   monitors) took 2.5% of a core per idle worker and 4% in the driver; these intervals bring it to
#:   0.3% and 1.5%, CPU the workers get back. What they slow is only the dashboard's detail.
LOCAL_CLUSTER_CONFIG = {
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    "distributed.admin.tick.interval": "500ms",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.worker.profile.enabled": False,
}

PLUGIN_PREFIX = "emrec-recognizer"


# --------------------------------------------------------------------------- inputs


def collect_inputs(inputs: str | os.PathLike | Iterable[str | os.PathLike]) -> list[str]:
    """The image paths of INPUTs, absolute, in order, each once.

    Each input is a folder (its images, recursively, sorted), a CSV manifest (``file,subject,emotion``,
    as emrec train reads it; every row's file, labelled or not, sorted), an image file, or a text file
    of paths (one a line; blank lines and ``#`` comments skipped; relative paths are relative to
    the text file's folder). Listed files that don't exist are kept: they become error rows.
    """
    if isinstance(inputs, (str, os.PathLike)):
        inputs = [inputs]
    paths: dict[str, None] = {}
    for item in inputs:
        for p in _input_paths(os.fspath(item)):
            paths.setdefault(normalise_path(p), None)
    return list(paths)


def image_paths(paths) -> list[str]:
    """The paths argument of the Python API: one INPUT (str or PathLike, see collect_inputs), or
    an iterable of image paths, taken as they are (a missing file becomes an error row)."""
    if isinstance(paths, (str, os.PathLike)):
        return collect_inputs([paths])
    return list(dict.fromkeys(normalise_path(p) for p in paths))


def _input_paths(item: str) -> list[str]:
    if os.path.isdir(item):
        try:  # the one image finder: every image below the folder, labelled by its name or not
            ds = load_dataset(item, use_manifest=False)
        except DatasetError as exc:
            raise BatchError(str(exc)) from None
        return sorted([*ds.paths, *(u.path for u in ds.unlabelled)])
    if not os.path.exists(item):
        raise BatchError(f"input does not exist: {item}")
    if item.lower().endswith(".csv"):
        try:
            ds = load_dataset(item)
        except DatasetError as exc:
            raise BatchError(str(exc)) from None
        # Unlabelled rows are images too (a batch needs no label); rows with an empty file cell
        # are named "<manifest>:<line>" and are not files.
        listed = [u.path for u in ds.unlabelled if not u.path.startswith(f"{ds.manifest}:")]
        return sorted([*ds.paths, *listed])
    if is_image_file(item):
        return [item]
    folder = os.path.dirname(os.path.abspath(item))
    try:
        with open(item, encoding="utf-8") as fh:
            lines = [line.strip() for line in fh]
    except (OSError, UnicodeDecodeError) as exc:
        raise BatchError(f"{item}: not a folder, manifest, image or text file of paths ({exc})") from None
    return [os.path.join(folder, line) for line in lines if line and not line.startswith("#")]


# --------------------------------------------------------------------------- the recognizer on workers


def recognizer_options(points: str | None, min_face: float | None = None,
                       both_detectors: bool = False) -> dict[str, Any]:
    """Recognizer keyword arguments for the feature-point backend `points` (None: the model's),
    the smallest face searched (DetectorOptions.min_face_fraction; None: the default) and
    DetectorOptions.both_detectors."""
    options: dict[str, Any] = {} if points is None else {"points": points}
    if min_face is not None or both_detectors:
        try:
            options["detector"] = DetectorOptions(
                min_face_fraction=DetectorOptions.min_face_fraction if min_face is None else min_face,
                both_detectors=both_detectors)
        except ValueError as exc:
            raise BatchError(f"min_face: {exc}") from None
    return options


@dataclass(frozen=True)
class RecognizerSpec:
    """What a worker needs to build the Recognizer: the model file's text and the options.

    points is the backend in effect (the model's own where none was asked for), so that results
    made with and without an explicit --points of the same model count as the same. min_face:
    the detector's smallest face, None for its default; both_detectors: DetectorOptions'.
    """

    model_label: str
    model_text: str = field(repr=False)
    model_sha256: str
    points: str | None
    emrec_version: str = __version__
    min_face: float | None = None
    both_detectors: bool = False

    @classmethod
    def create(cls, model: str | os.PathLike | EmrecModel = "default", points: str | None = None,
               min_face: float | None = None, both_detectors: bool = False) -> "RecognizerSpec":
        if min_face == DetectorOptions.min_face_fraction:  # the default, however given: the same rows
            min_face = None
        options = recognizer_options(points, min_face, both_detectors)
        if isinstance(model, EmrecModel):
            with tempfile.TemporaryDirectory() as tmp:
                path = model.save(Path(tmp) / "model.json")
                text = path.read_text(encoding="utf-8")
            label = "(in-memory model)"
        else:
            # The file Recognizer(model) loads: the shipped model of the backend, or the one given.
            path = (default_model_path(points) if points else default_model_path()) if model == "default" else Path(model)
            text = path.read_text(encoding="utf-8") if path.is_file() else ""
            label = "default" if model == "default" else os.path.abspath(path)
        try:  # a missing, foreign or damaged model, or one of another backend, fails here, once
            recognizer = Recognizer(model if isinstance(model, EmrecModel) else path, **options)
        except ValueError as exc:
            raise BatchError(str(exc)) from None
        spec = cls(label, text, hashlib.sha256(text.encode("utf-8")).hexdigest(),
                   recognizer.points, min_face=min_face, both_detectors=bool(both_detectors))
        _SCHEMAS.setdefault((spec.model_sha256, spec.points), result_schema(recognizer.model))
        return spec

    @property
    def plugin_name(self) -> str:
        face = "" if self.min_face is None else f"-face{self.min_face:g}"
        both = "-both" if self.both_detectors else ""
        return f"{PLUGIN_PREFIX}-{self.model_sha256[:16]}-{self.points or 'default'}{face}{both}"

    def build(self) -> Recognizer:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "model.json"
            path.write_text(self.model_text, encoding="utf-8")
            model = EmrecModel.load(path)
        return Recognizer(model, **recognizer_options(self.points, self.min_face, self.both_detectors))

    def schema(self):
        """The Arrow schema of the rows (its score columns are the model's classes)."""
        key = (self.model_sha256, self.points)
        if key not in _SCHEMAS:
            _SCHEMAS[key] = result_schema(self.build().model)
        return _SCHEMAS[key]


_SCHEMAS: dict[tuple[str, str | None], Any] = {}


def limit_threads() -> None:
    """One thread for OpenCV, OpenMP and BLAS in this process: the worker processes are the parallelism."""
    for var, value in SINGLE_THREAD_ENV.items():
        os.environ[var] = value  # for libraries loaded from now on
    import cv2

    cv2.setNumThreads(1)
    try:
        from threadpoolctl import threadpool_limits  # with scikit-learn; for BLAS already loaded
    except ImportError:
        return
    threadpool_limits(1)


def _plugin_class():
    from distributed import WorkerPlugin

    class RecognizerPlugin(WorkerPlugin):
        """Builds one Recognizer per worker process, when the worker joins (the model loads once)."""

        idempotent = True  # registering it again (another batch on the same cluster) keeps it

        def __init__(self, spec: RecognizerSpec):
            self.spec = spec
            self.recognizer: Recognizer | None = None
            self.images = 0

        def setup(self, worker) -> None:
            if self.spec.emrec_version != __version__:
                raise BatchError(f"worker {worker.address} runs emrec {__version__}, the driver "
                                 f"{self.spec.emrec_version}: install the same emrec on every machine")
            limit_threads()
            self.recognizer = self.spec.build()
            try:  # load what the first image would (the landmark predictor, once per process) now, not in a task
                self.recognizer.warm_up()
            except Exception as exc:  # noqa: BLE001 - a warm-up only
                log.debug("warm-up on the sample image failed: %s", exc)

    return RecognizerPlugin


def _worker_recognizer(plugin_name: str):
    from distributed import get_worker

    worker = get_worker()
    plugin = worker.plugins.get(plugin_name)
    if plugin is None or plugin.recognizer is None:
        raise RuntimeError(f"worker {worker.address} has no emrec recognizer {plugin_name}")
    return plugin


def recognize_chunk(files: Sequence[str], plugin_name: str) -> list[dict[str, Any]]:
    """The task: the rows of a chunk of files, on a worker. Never raises for a file."""
    plugin = _worker_recognizer(plugin_name)
    rows: list[dict[str, Any]] = []
    for file in files:
        try:
            rows += result_rows(file, plugin.recognizer.recognize(file))
        except StepError as exc:
            rows.append(step_error_row(file, exc))
        except Exception as exc:  # noqa: BLE001 - a file must never stop the batch
            rows.append(unexpected_error_row(file, exc))
        plugin.images += 1
    return rows


# --------------------------------------------------------------------------- clusters


@contextmanager
def dask_client(client=None, *, n_workers: int | None = None, dashboard: bool = False):
    """A dask.distributed Client: the one given, one connected to a scheduler address (or a
    scheduler JSON file), or a new LocalCluster on 127.0.0.1 with `n_workers` single-threaded
    worker processes (default: one per core), shut down on exit."""
    import dask
    from distributed import Client, LocalCluster

    if client is not None and not isinstance(client, (str, os.PathLike)):
        yield client
        return
    if client is not None:
        address = os.fspath(client)
        kwargs = {"scheduler_file": address} if address.endswith(".json") and os.path.isfile(address) else {"address": address}
        try:
            c = Client(**kwargs, timeout="30s")
        except OSError as exc:
            raise BatchError(f"can't connect to the Dask scheduler at {address}: {exc}") from None
        with c:
            yield c
        return
    n = n_workers or os.cpu_count() or 1
    if n < 1:
        raise BatchError(f"--workers must be at least 1, got {n}")
    # The scheduler's HTTP server (health, metrics; the dashboard when asked) listens on a free
    # loopback port, never on 8787 of all interfaces.
    with dask.config.set(LOCAL_CLUSTER_CONFIG), \
            LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                         dashboard_address="127.0.0.1:0", scheduler_kwargs={"dashboard": dashboard},
                         env=dict(SINGLE_THREAD_ENV), silence_logs=logging.ERROR) as cluster, \
            Client(cluster) as c:
        yield c


def prepare_workers(client, spec: RecognizerSpec) -> None:
    """Give every worker (and every worker that joins later) its Recognizer for `spec`; the model
    loads there now, once per worker process. Registering the same spec again is a no-op."""
    client.register_plugin(_plugin_class()(spec), name=spec.plugin_name)


def _threads(client) -> int:
    return sum(client.nthreads().values())


def iter_chunk_rows(
    client,
    files: Sequence[str],
    spec: RecognizerSpec,
    *,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    max_in_flight: int | None = None,
    task: Callable = recognize_chunk,
) -> Iterator[tuple[list[str], list[dict[str, Any]]]]:
    """(files, rows) of each chunk as it completes, on workers given `spec` by prepare_workers.

    At most `max_in_flight` chunk tasks are submitted at once (default TASKS_PER_THREAD per
    worker thread, counted as workers join), so memory holds only those. Chunks are `chunk_size`
    images until the last few rounds, which shrink (guided self-scheduling) so that no worker
    idles while another finishes a long last chunk.

    A chunk whose task failed (its worker died, e.g. a crash in native code) is split into
    one-image tasks. An image whose own task fails runs once more, alone on the cluster (it may
    only have been on the worker another image killed); failing again, it gets an error row of
    step "worker".
    """
    from distributed import as_completed

    if chunk_size < 1:
        raise BatchError(f"chunk size must be at least 1, got {chunk_size}")
    run = uuid.uuid4().hex[:8]
    remaining = list(reversed(files))  # pop() from the end takes the files in input order
    singles: list[str] = []  # files of a failed chunk, retried one per task
    suspects: list[str] = []  # files whose one-image task failed once: run again, alone
    retried: set[str] = set()
    chunk_of: dict[Any, list[str]] = {}
    seq = 0

    def submit(threads: int):
        nonlocal seq
        if suspects:
            chunk = [suspects.pop()]
        elif singles:
            chunk = [singles.pop()]
        else:
            size = max(1, min(chunk_size, -(-len(remaining) // (TASKS_PER_THREAD * threads))))
            chunk = [remaining.pop() for _ in range(min(size, len(remaining)))]
        seq += 1
        fut = client.submit(task, chunk, spec.plugin_name, key=f"emrec-chunk-{run}-{seq}", pure=False)
        chunk_of[fut] = chunk
        return fut

    def fill(futures) -> None:
        threads = max(_threads(client), 1)
        window = max_in_flight or TASKS_PER_THREAD * threads
        if suspects:  # after everything in flight, one at a time
            if not chunk_of:
                futures.add(submit(threads))
            return
        while (remaining or singles) and len(chunk_of) < window:
            futures.add(submit(threads))

    futures = as_completed()
    fill(futures)
    for fut in futures:
        chunk = chunk_of.pop(fut)
        try:
            rows = fut.result()
        except Exception as exc:  # noqa: BLE001 - the task died with its worker, not on a file
            if len(chunk) > 1:
                log.warning("a task of %d images failed (%s); retrying them one by one", len(chunk), exc)
                singles.extend(reversed(chunk))
                rows = None
            elif chunk[0] not in retried:
                retried.add(chunk[0])
                suspects.append(chunk[0])
                rows = None
            else:
                rows = [error_row(chunk[0], STEP_WORKER, f"the task failed: {type(exc).__name__}: {exc}")]
        fut.release()
        fill(futures)
        if rows is not None:
            yield chunk, rows


# --------------------------------------------------------------------------- the Python API


def _iter_tables(files, client, spec, n_workers, chunk_size, max_in_flight):
    """(schema, Arrow table per completed chunk) of the Python API's arguments."""
    schema = spec.schema()
    yield schema
    if not files:
        return
    with dask_client(client, n_workers=n_workers) as c:
        prepare_workers(c, spec)
        for _, rows in iter_chunk_rows(c, files, spec, chunk_size=chunk_size, max_in_flight=max_in_flight):
            yield rows_table(rows, schema)


def iter_recognize(
    paths,
    client=None,
    *,
    model: str | os.PathLike | EmrecModel = "default",
    points: str | None = None,
    min_face: float | None = None,
    both_detectors: bool = False,
    n_workers: int | None = None,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    max_in_flight: int | None = None,
) -> Iterator["pandas.DataFrame"]:  # noqa: F821
    """Recognise images on a Dask cluster, yielding a DataFrame of rows per completed chunk.

    For very large inputs: memory holds only the chunks in flight. Rows come in completion
    order; columns as in emrec.batch.rows. Arguments as in recognize_many.
    """
    spec = RecognizerSpec.create(model, points, min_face, both_detectors)
    tables = _iter_tables(image_paths(paths), client, spec, n_workers, chunk_size, max_in_flight)
    next(tables)
    for table in tables:
        yield to_pandas(table)


def recognize_many(
    paths,
    client=None,
    *,
    model: str | os.PathLike | EmrecModel = "default",
    points: str | None = None,
    min_face: float | None = None,
    both_detectors: bool = False,
    n_workers: int | None = None,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    max_in_flight: int | None = None,
) -> "pandas.DataFrame":  # noqa: F821
    """Recognise images on a Dask cluster: one row per face, in input order.

    Parameters
    ----------
    paths : image paths, or one folder / manifest / text file of paths (see image_paths).
    client : a dask.distributed Client, a scheduler address ("tcp://host:8786") or scheduler
        file, or None for a LocalCluster on 127.0.0.1 of `n_workers` single-threaded worker
        processes (default: one per core) for the duration of the call.
    model : "default", a model file or an EmrecModel; sent to each worker, loaded once there.
    points : the feature-point backend (None: the Recognizer's default).
    min_face : the smallest face searched, a share of the shorter side (None: the default, 0.2;
        see DetectorOptions.min_face_fraction).
    both_detectors : also run the fallback face detector on every image and add the faces the
        cascade missed (DetectorOptions.both_detectors).
    chunk_size : images per task; max_in_flight : tasks submitted at once (default 2 per worker).

    Returns a DataFrame with the columns of emrec.batch.rows. Failed images are rows with
    success False and error_step / error_reason. For inputs too large for memory use
    iter_recognize, or run_batch, which writes the rows to disk as it goes.
    """
    import pyarrow as pa

    files = image_paths(paths)
    spec = RecognizerSpec.create(model, points, min_face, both_detectors)
    tables = _iter_tables(files, client, spec, n_workers, chunk_size, max_in_flight)
    schema = next(tables)
    table = pa.concat_tables([schema.empty_table(), *tables])
    order = {f: i for i, f in enumerate(files)}
    df = to_pandas(table)
    df = df.sort_values(["file", "face"], key=lambda s: s.map(order) if s.name == "file" else s, kind="stable")
    return df.reset_index(drop=True)


def to_pandas(table) -> "pandas.DataFrame":  # noqa: F821
    """A DataFrame of result rows; integer and bool columns as pandas' nullable types (error rows hold nulls)."""
    import pandas as pd
    import pyarrow as pa

    mapping = {pa.int8(): pd.Int8Dtype(), pa.int32(): pd.Int32Dtype(), pa.int64(): pd.Int64Dtype(),
               pa.bool_(): pd.BooleanDtype()}
    return table.to_pandas(types_mapper=mapping.get)


def read_results(results: str | os.PathLike) -> "pandas.DataFrame":  # noqa: F821
    """The rows of emrec batch results (a results folder, or a .parquet or .csv file it wrote),
    sorted by file and face. A file output not written yet is read from its <file>.parts folder."""
    import pandas as pd
    import pyarrow.parquet as pq

    p = Path(results)
    if is_store(p) or (is_export(p) and not p.exists() and is_store(store_for(p))):
        df = to_pandas(read_store(p if is_store(p) else store_for(p)))
    elif not p.exists():
        raise BatchError(f"no batch results at {p}")
    elif p.suffix.lower() == ".csv":
        df = pd.read_csv(p)
    else:
        df = to_pandas(pq.read_table(p))
    return df.sort_values(["file", "face"], kind="stable").reset_index(drop=True)


# --------------------------------------------------------------------------- resumable runs


def store_for(out: str | os.PathLike) -> Path:
    """The results folder behind RESULTS: RESULTS itself, or <RESULTS>.parts for a .parquet / .csv file."""
    p = Path(out)
    return p.with_name(p.name + ".parts") if is_export(p) else p


def is_export(out: str | os.PathLike) -> bool:
    return Path(out).suffix.lower() in (".parquet", ".csv")


@dataclass(frozen=True)
class BatchSummary:
    """What a run did: inputs, skipped (already done), recognised now and how many of those
    failed; seconds of recognition, after startup_seconds of starting the cluster and loading
    the model on the workers."""

    n_inputs: int
    n_skipped: int
    n_recognised: int
    n_errors: int
    seconds: float
    startup_seconds: float
    store: str
    exports: tuple[str, ...]

    @property
    def images_per_s(self) -> float:
        return self.n_recognised / self.seconds if self.seconds > 0 else 0.0


def run_batch(
    paths,
    out: str | os.PathLike | Sequence[str | os.PathLike],
    client=None,
    *,
    model: str | os.PathLike | EmrecModel = "default",
    points: str | None = None,
    min_face: float | None = None,
    both_detectors: bool = False,
    n_workers: int | None = None,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    max_in_flight: int | None = None,
    retry_errors: bool = False,
    progress: bool = False,
    dashboard: bool = False,
) -> BatchSummary:
    """Recognise images into a resumable results store, skipping files that already have rows.

    out : a folder (the store: a Parquet dataset of part files), and/or .parquet / .csv files,
        each rewritten from the store at the end of the run; a store of a file output is
        <file>.parts beside it. Several outputs share the store of the first folder, else of
        the first file.
    retry_errors : recognise again the files that have only error rows.
    """
    outs = [out] if isinstance(out, (str, os.PathLike)) else list(out)
    if not outs:
        raise BatchError("no output given")
    folders = [o for o in outs if not is_export(o)]
    if len(folders) > 1:
        raise BatchError(f"several results folders given ({', '.join(map(str, folders))}); give one")
    store_path = Path(folders[0]) if folders else store_for(outs[0])
    exports = [Path(o) for o in outs if is_export(o)]
    files = image_paths(paths)
    spec = RecognizerSpec.create(model, points, min_face, both_detectors)
    schema = spec.schema()
    meta = {"model": spec.model_label, "model_sha256": spec.model_sha256, "points": spec.points,
            "emrec_version": __version__}
    if spec.min_face is not None:  # absent where the default: stores of earlier runs stay addable
        meta["min_face"] = spec.min_face
    if spec.both_detectors:
        meta["both_detectors"] = True
    n_new = n_errors = 0
    startup = seconds = 0.0
    with ResultStore(store_path, meta, schema) as store:
        if retry_errors:
            log.info("retrying %d files that have only error rows", store.drop_error_rows())
        done = store.done_files()
        todo = [f for f in files if f not in done]
        if progress and len(todo) < len(files):
            print(f"{len(files) - len(todo)} of {len(files)} images already done, skipped", file=sys.stderr)
        if todo:
            t0 = time.perf_counter()
            with dask_client(client, n_workers=n_workers, dashboard=dashboard) as c:
                if dashboard:
                    print(f"Dask dashboard: {c.dashboard_link}", file=sys.stderr)
                prepare_workers(c, spec)
                t1 = time.perf_counter()
                startup = t1 - t0
                bar = _progress_bar(progress, len(todo))
                try:
                    for chunk, rows in iter_chunk_rows(c, todo, spec, chunk_size=chunk_size, max_in_flight=max_in_flight):
                        store.write_part(rows_table(rows, schema))
                        n_new += len(chunk)
                        n_errors += len({r["file"] for r in rows if not r["success"] and r["face"] == 0})  # images, not faces
                        if bar is not None:
                            bar.set_postfix(errors=n_errors, refresh=False)
                            bar.update(len(chunk))
                finally:
                    seconds = time.perf_counter() - t1
                    if bar is not None:
                        bar.close()
        store.compact()
        for e in exports:
            store.export(e)
    return BatchSummary(len(files), len(files) - len(todo), n_new, n_errors, round(seconds, 3), round(startup, 3),
                        str(store_path), tuple(map(str, exports)))


def _progress_bar(enabled: bool, total: int):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="emrec batch", unit="img", file=sys.stderr, dynamic_ncols=True, smoothing=0.1)
