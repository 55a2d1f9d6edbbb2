"""`emrec batch`: recognition of many images on a Dask cluster, resumable. A thin shell around
emrec.batch.run_batch; Dask, pandas and pyarrow are imported only when the command runs."""

from __future__ import annotations

import argparse
import logging
import signal
import sys

from ..cli import add_both_detectors, add_min_face
from ..constants import POINT_BACKENDS
from ..errors import EmrecError

DESCRIPTION = """\
Recognise every image of INPUT (a folder, recursively; a manifest.csv; an image; or a text file
of paths, one a line) on a Dask cluster and write one row per face to RESULTS.

RESULTS is a folder (a Parquet dataset: read it with pandas.read_parquet(RESULTS)) and/or a
.parquet or .csv file, written at the end of the run from the folder <file>.parts beside it.
Run again with the same RESULTS to resume: images that have rows (results or errors) are
skipped; an interrupted run loses only the images in flight. A failing image is a row with
its error (columns success, error_step, error_reason), never a stopped batch.

Without --scheduler a local cluster on 127.0.0.1 runs one single-threaded worker per core.
With --scheduler the workers of a running cluster are used (`dask scheduler`, then
`dask worker tcp://HOST:8786 --nthreads 1` on each machine; the image paths must be the
same on every machine)."""


def register(subparsers) -> None:
    b = subparsers.add_parser(
        "batch", help="recognise many images on a Dask cluster into a Parquet/CSV table (resumable)",
        description=DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    b.add_argument("inputs", nargs="+", metavar="INPUT", help="folder, manifest.csv, image, or text file of image paths")
    b.add_argument("--out", action="append", required=True, metavar="RESULTS",
                   help="results folder, or a .parquet / .csv file; may be given twice (a folder and a .csv)")
    b.add_argument("--scheduler", metavar="ADDRESS",
                   help="address of a running Dask scheduler (tcp://host:8786) or its scheduler file (.json)")
    b.add_argument("--workers", type=int, metavar="N", help="worker processes of the local cluster (default: one per core)")
    b.add_argument("--points", metavar="BACKEND",
                   help=f"feature-point backend: {' or '.join(POINT_BACKENDS)} (default: the model's)")
    b.add_argument("--model", help="model file (default: the model shipped with emrec)")
    add_min_face(b)
    add_both_detectors(b)
    b.add_argument("--chunk-size", type=int, default=None, metavar="K", help="images per task (default 32)")
    b.add_argument("--retry-errors", action="store_true", help="recognise again the images that have only error rows")
    b.add_argument("--dashboard", action="store_true", help="serve the local cluster's Dask dashboard on 127.0.0.1")
    b.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    b.set_defaults(func=cmd_batch, parser=b)


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def cmd_batch(args) -> int:
    if args.scheduler and args.workers:
        args.parser.error("--workers sets the size of the local cluster; with --scheduler the cluster's workers are used")
    try:
        import distributed  # noqa: F401
        import pandas  # noqa: F401
        import pyarrow  # noqa: F401

        from . import runner
    except ModuleNotFoundError as exc:
        raise EmrecError(f"emrec batch needs {exc.name}: pip install 'emrec[batch]' (dask[distributed], pandas, pyarrow)") from None
    if getattr(args, "verbose", 0) < 2:  # a local cluster's scheduler runs in this process: its INFO lines are noise
        logging.getLogger("distributed").setLevel(logging.WARNING)
    # SIGTERM (a scheduler's or container's stop) ends the run as Ctrl-C does: the local cluster
    # shuts down and the results written so far stay for the next run.
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        summary = runner.run_batch(
            runner.collect_inputs(args.inputs), args.out, args.scheduler, model=args.model or "default",
            points=args.points, min_face=args.min_face, both_detectors=args.both_detectors, n_workers=args.workers, chunk_size=args.chunk_size or runner.DEFAULT_CHUNK_SIZE,
            retry_errors=args.retry_errors, progress=not args.quiet, dashboard=args.dashboard)
    except KeyboardInterrupt:
        print("emrec batch: interrupted; the results so far are kept: run the same command again to resume",
              file=sys.stderr)
        raise
    finally:
        signal.signal(signal.SIGTERM, previous)
    rate = (f" in {summary.seconds:.1f} s ({summary.images_per_s:.1f} images/s, after {summary.startup_seconds:.1f} s "
            "starting workers)") if summary.n_recognised else ""
    print(f"{summary.n_inputs} images: {summary.n_recognised} recognised{rate}, {summary.n_errors} of them failed, "
          f"{summary.n_skipped} already done; results in {', '.join([summary.store, *summary.exports])}",
          file=sys.stderr)
    return 1 if summary.n_recognised and summary.n_errors == summary.n_recognised else 0
