"""Errors emrec raises. Every error on an image names the step that failed."""

from __future__ import annotations

#: The steps of Figure 5.1, as they are named in errors and results.
STEP_READ = "read image"
STEP_FACE_DETECTION = "face detection"
STEP_NORMALISATION = "normalisation"
STEP_FEATURE_DETECTION = "feature detection"
STEP_PARAMETERS = "parameters"
STEP_CLASSIFICATION = "classification"


class EmrecError(Exception):
    """Base class of every error emrec raises on purpose."""


class StepError(EmrecError):
    """A pipeline step could not be done on an image.

    Attributes
    ----------
    step : str
        One of the STEP_* names above.
    reason : str
        What went wrong, in words.
    source : str or None
        The file the image came from, when known.
    """

    def __init__(self, step: str, reason: str, source: str | None = None):
        self.step = step
        self.reason = reason
        self.source = source
        super().__init__(self._text())

    def _text(self) -> str:
        where = f"{self.source}: " if self.source else ""
        return f"{where}{self.step} failed: {self.reason}"

    def with_source(self, source: str) -> "StepError":
        """The same error, naming the file it happened on."""
        return type(self)(self.step, self.reason, source)

    def to_dict(self) -> dict:
        return {"step": self.step, "reason": self.reason, "file": self.source}


class ModelError(EmrecError):
    """A model file is missing, of another version, truncated or altered."""


class DatasetError(EmrecError):
    """A dataset can't be used for training or evaluation (e.g. a class is missing)."""
