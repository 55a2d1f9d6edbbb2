"""Load check of `emrec serve`: many recognition requests from concurrent clients.

Not a timed test: it prints the number of errors (which must be 0), the requests per second and
the latency percentiles, and exits 1 if any request failed.

    .venv/bin/python benchmarks/load_web.py                       # starts its own server on 127.0.0.1
    .venv/bin/python benchmarks/load_web.py --url http://127.0.0.1:8000/   # an already running one
    .venv/bin/python benchmarks/load_web.py --requests 1000 --clients 16 --image face.jpg

Every request uploads the image (multipart, as the page does) to POST /api/recognitions and must
answer 200 with an emotion. The server recognises one image at a time (the core's Haar cascade
is shared; OpenCV parallelises inside each detection), so the rate is about that of one process
and concurrency shows up as queueing in the latency; the check is that nothing fails or stalls.
"""

from __future__ import annotations

import argparse
import os
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "emrec" / "data" / "sample_london_happy.jpg"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(timeout: float = 60.0) -> tuple[subprocess.Popen, str]:
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "emrec.cli", "serve", "--host", "127.0.0.1", "--port", str(port)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    url = f"http://127.0.0.1:{port}/"
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise SystemExit(f"emrec serve exited with {proc.returncode}: {proc.stderr.read()}")
        try:
            if httpx.get(url + "api/health", timeout=2).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            time.sleep(0.2)
    proc.kill()
    raise SystemExit(f"emrec serve did not answer within {timeout:.0f} s")


def percentile(sorted_values: list[float], q: float) -> float:
    """Nearest-rank percentile of sorted values (q in 0..100)."""
    if not sorted_values:
        return float("nan")
    k = max(0, min(len(sorted_values) - 1, int(round(q / 100 * len(sorted_values) + 0.5)) - 1))
    return sorted_values[k]


def run(url: str, image: Path, requests: int, clients: int, timeout: float) -> dict:
    data = image.read_bytes()
    counter = iter(range(requests))
    lock = threading.Lock()
    latencies: list[float] = []
    errors: list[str] = []

    def client() -> None:
        with httpx.Client(base_url=url, timeout=timeout) as http:
            while True:
                with lock:
                    if next(counter, None) is None:
                        return
                t0 = time.perf_counter()
                try:
                    r = http.post("api/recognitions", files={"image": (image.name, data, "image/jpeg")})
                    ok = r.status_code == 200 and "emotion" in r.json()
                    problem = None if ok else f"HTTP {r.status_code}: {r.text[:200]}"
                except (httpx.HTTPError, ValueError) as exc:
                    problem = f"{type(exc).__name__}: {exc}"
                elapsed = time.perf_counter() - t0
                with lock:
                    latencies.append(elapsed)
                    if problem:
                        errors.append(problem)

    with httpx.Client(base_url=url, timeout=timeout) as http:  # warm-up: first-request costs
        http.post("api/recognitions", files={"image": (image.name, data, "image/jpeg")}).raise_for_status()
    threads = [threading.Thread(target=client, name=f"client-{i}") for i in range(clients)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    lat = sorted(latencies)
    return {"requests": len(lat), "clients": clients, "errors": len(errors), "error_examples": errors[:5],
            "seconds": wall, "rps": len(lat) / wall if wall else 0.0,
            "p50_ms": 1000 * percentile(lat, 50), "p90_ms": 1000 * percentile(lat, 90),
            "p99_ms": 1000 * percentile(lat, 99), "max_ms": 1000 * lat[-1] if lat else float("nan"),
            "mean_ms": 1000 * statistics.fmean(lat) if lat else float("nan")}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--url", help="a running server (default: start one on 127.0.0.1 and a free port)")
    p.add_argument("--requests", type=int, default=1000)
    p.add_argument("--clients", type=int, default=16)
    p.add_argument("--image", type=Path, default=SAMPLE, help="image to upload (default: the shipped sample)")
    p.add_argument("--timeout", type=float, default=120.0, help="per-request timeout in seconds")
    args = p.parse_args(argv)
    proc = None
    url = args.url
    try:
        if url is None:
            proc, url = start_server()
        url = url if url.endswith("/") else url + "/"
        print(f"load check: {args.requests} recognitions of {args.image.name} at {args.clients} concurrent clients "
              f"against {url} ({os.cpu_count()} CPUs)", flush=True)
        res = run(url, args.image, args.requests, args.clients, args.timeout)
    finally:
        if proc is not None:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
    print(f"requests {res['requests']}, errors {res['errors']}, {res['seconds']:.1f} s, "
          f"{res['rps']:.1f} requests/s")
    print(f"latency p50 {res['p50_ms']:.0f} ms, p90 {res['p90_ms']:.0f} ms, p99 {res['p99_ms']:.0f} ms, "
          f"max {res['max_ms']:.0f} ms, mean {res['mean_ms']:.0f} ms")
    for e in res["error_examples"]:
        print(f"  error: {e}")
    return 1 if res["errors"] or res["requests"] != args.requests else 0


if __name__ == "__main__":
    sys.exit(main())
