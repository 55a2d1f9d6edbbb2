"""emrec: facial expression recognition from static images, after the 2013 bachelor thesis
"Automatic Facial Expression Recognition based on 2D Features" (see README).

    >>> import emrec
    >>> result = emrec.Recognizer().recognize("face.jpg")
    >>> result.emotion, result.au_codes["distances"]
"""

from .acquisition import DetectorOptions
from .errors import DatasetError, EmrecError, ModelError, StepError
from .facs import EMOTIONS
from .recognizer import Analysis, EvaluationReport, FaceResult, Recognizer, Result, TrainingReport
from .datasets import Dataset, Sample, load_dataset
from .model import EmrecModel

__version__ = "0.1.0"

__all__ = [
    "Recognizer", "Result", "FaceResult", "Analysis", "TrainingReport", "EvaluationReport", "EmrecModel",
    "DetectorOptions",
    "Dataset", "Sample", "load_dataset", "EMOTIONS",
    "EmrecError", "StepError", "ModelError", "DatasetError", "__version__",
]
