"""The shipped networks' LiteRT interpreters (the expression CNN, the fallback face detector).

One interpreter per thread and model file (a LiteRT interpreter runs one input at a time), each on
one thread, as the speed target is measured. LiteRT prints "INFO: Created TensorFlow Lite XNNPACK
delegate for CPU." to the process's stderr the first time an interpreter is allocated, and has no
Python switch for its log (github.com/google-ai-edge/mediapipe issues 2119, 3672): emrec's CLI,
ROS node and server would show that line before their first answer. So the first allocation runs
with file descriptor 2 pointed at /dev/null for its few milliseconds; errors still come back as
Python exceptions. (Without the delegate the line goes, but BlazeFace takes 11 ms, not 2.)
"""

from __future__ import annotations

import os
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from importlib import resources
from typing import Any

_local = threading.local()
_first = threading.Lock()
_quiet_done = False


@contextmanager
def _without_the_delegate_line():
    """The first allocation of the process with its stderr (fd 2) on /dev/null; later ones as they are."""
    global _quiet_done
    with _first:
        if _quiet_done:
            yield
            return
        _quiet_done = True
        try:
            saved = os.dup(2)
        except OSError:  # no stderr to quieten
            yield
            return
        try:
            with open(os.devnull, "wb") as null:
                os.dup2(null.fileno(), 2)
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)


@dataclass(frozen=True)
class Network:
    """An allocated interpreter, its input tensor's index and its outputs' details (in the file's
    order), read once: get_*_details builds dicts on every call (~0.03 ms)."""

    interpreter: Any
    input_index: int
    outputs: tuple[dict, ...]


def network(model_file: str) -> Network:
    """The network of emrec/data/`model_file`, this thread's."""
    made = _local.__dict__.setdefault("networks", {})
    if model_file not in made:
        # Imported here: only the single-phase stage and the fallback detector need the runtime.
        from ai_edge_litert.interpreter import Interpreter

        path = resources.files("emrec") / "data" / model_file
        interpreter = Interpreter(model_path=str(path), num_threads=1)
        with _without_the_delegate_line():
            interpreter.allocate_tensors()
        made[model_file] = Network(interpreter, interpreter.get_input_details()[0]["index"],
                                   tuple(interpreter.get_output_details()))
    return made[model_file]
