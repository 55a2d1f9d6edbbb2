"""emrec.litert: the shipped networks' interpreters, one per thread, without LiteRT's start-up line."""

from __future__ import annotations

import subprocess
import sys
import threading

from emrec import litert
from emrec.blazeface import MODEL_FILE as DETECTOR
from emrec.expression_cnn import MODEL_FILE as CNN


def test_one_network_per_thread_and_file():
    here = litert.network(CNN)
    assert litert.network(CNN) is here and litert.network(DETECTOR) is not here
    there = []
    worker = threading.Thread(target=lambda: there.append(litert.network(CNN)))
    worker.start()
    worker.join()
    assert there[0] is not here and there[0].input_index == here.input_index
    assert [tuple(o["shape"]) for o in here.outputs] == [(1, 7)]  # the seven class logits


def test_the_runtimes_delegate_line_is_not_printed_and_stderr_still_works():
    code = (f"import os; from emrec import litert; litert.network({CNN!r}); litert.network({DETECTOR!r}); "
            "os.write(2, b'after\\n')")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stderr == b"after\n"  # no "INFO: Created TensorFlow Lite XNNPACK delegate for CPU."
