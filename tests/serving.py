"""`emrec serve` as a real process for the tests that talk to it over HTTP (the API's and the
browser's): started on 127.0.0.1 and a free port, stopped at the end, also when a test fails."""

from __future__ import annotations

import contextlib
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator

import httpx
import pytest

from test_ros_common import free_port  # noqa: E402  (the tests folder)

START_TIMEOUT = 60  # s, server start-up (imports, model) on a busy machine


@contextlib.contextmanager
def emrec_serve(args: list[str], cwd: Path, log_path: Path, timeout: float = START_TIMEOUT) -> Iterator[str]:
    """Run `emrec serve --host 127.0.0.1 --port <free> ARGS` in cwd, its output appended to
    log_path; yield its base URL ("http://127.0.0.1:<port>/") once /api/health answers."""
    proc = None
    try:
        for _attempt in range(3):  # a free port can be taken between choosing and binding it
            port = free_port()
            with open(log_path, "a") as log:
                proc = subprocess.Popen(
                    [sys.executable, "-m", "emrec.cli", "serve", "--host", "127.0.0.1", "--port", str(port), *args],
                    stdout=log, stderr=subprocess.STDOUT, cwd=cwd)
            base = f"http://127.0.0.1:{port}/"
            end = time.monotonic() + timeout
            while time.monotonic() < end and proc.poll() is None:
                try:
                    if httpx.get(base + "api/health", timeout=2).status_code == 200:
                        break
                except httpx.HTTPError:
                    time.sleep(0.2)
            else:
                if proc.poll() is None:
                    pytest.fail(f"emrec serve did not answer within {timeout} s:\n{log_path.read_text()}")
                continue  # it exited (port taken?): try another port
            yield base
            return
        pytest.fail(f"emrec serve did not start:\n{log_path.read_text()}")
    finally:
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)
