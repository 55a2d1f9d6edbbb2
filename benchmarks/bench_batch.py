"""Benchmark of emrec batch: images/s of one process, and of a local Dask cluster of 1 and 2 workers.

    .venv/bin/python benchmarks/bench_batch.py [--workers 1 2] [--repeats 1] [--chunk-size 32] [--limit N]

The same images for every configuration, in one run: all of ../shared/datasets/taiwanese
(256x256) plus the Face Research Lab London set (1350x1350), read in place; where neither is
present, the six London test fixtures repeated. "1 process" is Recognizer.recognize in a loop in
a fresh process, single-threaded like a worker. The cluster figures are `emrec batch` as a user
runs it (run_batch: chunks on the workers, rows written to a results folder), timed after the
cluster has started and each worker has loaded the model and warmed up (the startup is printed
apart), with no other cluster running. Each --repeats round measures every configuration once, in turn, so that load from other
jobs on the machine hits them alike; the best round of each is reported.
Target: >= 1.8x the single process with 2 workers on a 2-core machine.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import logging
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "datasets"
FIXTURES = REPO / "tests" / "fixtures"


def benchmark_images(tmp: Path, limit: int | None) -> tuple[list[str], str]:
    from emrec.batch import collect_inputs

    sources = [d for d in (SHARED / "taiwanese" / "images", SHARED / "frl_london") if d.is_dir()]
    if sources:
        files = collect_inputs(sources)
        what = " + ".join(f"{d.relative_to(SHARED)} ({len(collect_inputs([d]))})" for d in sources)
    else:  # the fixtures, as links, so that each is an input of its own
        files = []
        for i in range(300):
            src = sorted(FIXTURES.glob("london_*.jpg"))[i % 6]
            link = tmp / f"frame_{i:04d}.jpg"
            link.symlink_to(src)
            files.append(str(link))
        what = "the 6 London fixtures x 50 (shared datasets not found)"
    if limit:
        files = files[:limit]
    return files, what


def single_process(files: list[str]) -> tuple[float, float, int]:
    """Seconds, CPU seconds and failures of Recognizer.recognize over `files`, single-threaded."""
    from emrec import Recognizer, StepError
    from emrec.batch.runner import limit_threads

    limit_threads()
    rec = Recognizer()
    for f in files[:4]:  # warm-up, as the workers get
        try:
            rec.recognize(f)
        except StepError:
            pass
    failed = 0
    t, cpu = time.perf_counter(), time.process_time()
    for f in files:
        try:
            rec.recognize(f)
        except StepError:
            failed += 1
    return time.perf_counter() - t, time.process_time() - cpu, failed


def in_new_process(fn, *args):
    """fn(*args) in a fresh process, as `emrec recognize` runs (not beside this one's schedulers)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(fn, *args).result()


def on_cluster(files: list[str], client, tmp: Path, chunk_size: int, round_no: int):
    from emrec.batch import run_batch

    out = tmp / f"results-{len(client.nthreads())}w-{round_no}"
    cpu = _cluster_cpu(client)
    summary = run_batch(files, out, client, chunk_size=chunk_size)
    return summary.seconds, _cluster_cpu(client) - cpu, summary.n_errors


def _cluster_cpu(client) -> float:
    """CPU seconds used so far by the worker processes and this one (driver and scheduler)."""
    return sum(client.run(time.process_time).values()) + time.process_time()


def cluster_label(n_workers: int) -> str:
    return f"cluster, {n_workers} worker{'s' if n_workers > 1 else ''}"


@contextmanager
def warm_cluster(n_workers: int, files: list[str]):
    """A LocalCluster as emrec batch makes it, with the model loaded and warmed up on every
    worker: (client, seconds that took)."""
    from emrec.batch import dask_client, recognize_many

    t = time.perf_counter()
    with dask_client(None, n_workers=n_workers) as client:
        client.wait_for_workers(n_workers)
        recognize_many(files[: 4 * n_workers], client, chunk_size=1)  # loads the model, fills the caches
        yield client, time.perf_counter() - t


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="local cluster sizes (default 1 2)")
    ap.add_argument("--repeats", type=int, default=1, help="rounds of all configurations (best one reported)")
    ap.add_argument("--chunk-size", type=int, default=32)
    ap.add_argument("--limit", type=int, help="use only the first N images")
    args = ap.parse_args()
    import distributed  # noqa: F401 - configures its loggers on import; quiet them after

    logging.getLogger("distributed").setLevel(logging.ERROR)

    cores = os.cpu_count()
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="emrec-bench-batch-") as tmp_name:
        tmp = Path(tmp_name)
        files, what = benchmark_images(tmp, args.limit)
        print(f"emrec batch benchmark: {len(files)} images: {what}")
        print(f"machine: {cores} cores; load average {load_before[0]:.2f} {load_before[1]:.2f} {load_before[2]:.2f} "
              "(1/5/15 min) before the run; chunk size {}".format(args.chunk_size))
        best: dict[str, tuple[float, float]] = {}
        for r in range(args.repeats):
            runs = [("1 process", None)] + [(cluster_label(n), n) for n in args.workers]
            for name, n in runs:
                load = os.getloadavg()[0]
                if n is None:
                    seconds, cpu, failed = in_new_process(single_process, files)
                    started = ""
                else:  # a cluster only while it is measured: an idle one would take CPU from the others
                    with warm_cluster(n, files) as (client, startup):
                        seconds, cpu, failed = on_cluster(files, client, tmp, args.chunk_size, r)
                    started = f"; started, loaded and warmed up in {startup:.1f} s before"
                print(f"  round {r + 1}: {name:20s} {seconds:7.2f} s  {len(files) / seconds:7.1f} images/s  "
                      f"{len(files) / cpu:6.1f} images per CPU-s  (load {load:.2f} -> {os.getloadavg()[0]:.2f}; "
                      f"{failed} images failed a step{started})", flush=True)
                if name not in best or seconds < best[name][0]:
                    best[name] = (seconds, cpu)
    load_after = os.getloadavg()
    base = len(files) / best["1 process"][0]
    print(f"\nresults (best of {args.repeats} round(s)), {len(files)} images:")
    for name, (seconds, cpu) in best.items():
        rate = len(files) / seconds
        print(f"  {name:20s} {rate:7.1f} images/s   x{rate / base:.2f} of 1 process   "
              f"{len(files) / cpu:6.1f} images per CPU-second")
    if 1 in args.workers and 2 in args.workers:
        one, two = (len(files) / best[cluster_label(n)][0] for n in (1, 2))
        print(f"  2 workers / 1 worker: x{two / one:.2f}")
    print(f"load average after the run: {load_after[0]:.2f} {load_after[1]:.2f} {load_after[2]:.2f}. Other jobs share "
          "these cores: images per CPU-second shows the work done per image (its fall from 1 process is the "
          "batch's own overhead), images/s what the cores left to this run allowed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
