"""emrec: facial expression recognition from static images, after the 2013 bachelor thesis
"Automatic Facial Expression Recognition based on 2D Features" (see README).

    >>> import emrec
    >>> result = emrec.Recognizer().recognize("face.jpg")
    >>> result.emotion, result.au_codes["distances"]
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

__version__ = "0.1.0"

#: The public names and the module of each, imported on first use (PEP 562): `emrec --help`,
#: `emrec --version` or `import emrec.facs` need neither OpenCV nor the recogniser, and training
#: (EmrecModel.save, Recognizer.train) alone imports scikit-learn and skops, 3-4 s on a slow
#: machine (benchmarks/bench_startup.py).
_EXPORTS = {
    "Recognizer": "recognizer", "Result": "recognizer", "FaceResult": "recognizer", "Analysis": "recognizer",
    "TrainingReport": "recognizer", "EvaluationReport": "recognizer",
    "EmrecModel": "model",
    "DetectorOptions": "acquisition",
    "Dataset": "datasets", "Sample": "datasets", "load_dataset": "datasets",
    "EMOTIONS": "facs",
    "EmrecError": "errors", "StepError": "errors", "ModelError": "errors", "DatasetError": "errors",
}

__all__ = [*_EXPORTS, "__version__"]


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'emrec' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # looked up once
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})


if TYPE_CHECKING:  # what type checkers and editors see
    from .acquisition import DetectorOptions
    from .datasets import Dataset, Sample, load_dataset
    from .errors import DatasetError, EmrecError, ModelError, StepError
    from .facs import EMOTIONS
    from .model import EmrecModel
    from .recognizer import Analysis, EvaluationReport, FaceResult, Recognizer, Result, TrainingReport
