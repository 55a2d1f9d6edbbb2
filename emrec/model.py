"""Model files: one versioned JSON file per model, safe to load.

A user may receive a model from elsewhere, so nothing in it is pickled: the file is JSON holding
the model's metadata and, per SVM, its scikit-learn estimator in skops format (a zip of JSON and
numpy arrays that skops loads without running code, refusing any type not on its trusted list)
and, from format version 2 on, its decision function as typed arrays (emrec.decision,
emrec.jsonarrays), which is all that recognising reads (with the metadata, where the single stage
reads a shape-free face, its template's warp: canonical.TemplateWarp): skops and scikit-learn are
imported only where the estimator itself is needed (training from it, a version 1 file). A SHA-256 over the content catches
truncated or altered files before anything is loaded.
"""

from __future__ import annotations

import base64
import functools
import hashlib
import json
import logging
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import decision as decisions
from .atomic import write_atomically
from .classifier import TrainedSVM
from .errors import ModelError

log = logging.getLogger(__name__)

FORMAT = "emrec-model"
#: 2: each SVM's decision function as arrays beside its skops estimator; version 1 files (skops
#: only) are read too, their decision functions taken from the decoded estimators.
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)

#: The five SVMs of a model (Tables 6.3-6.5 name them ROI1 (d), ROI1 (a), ROI2 (d), ROI2 (a), Emotion).
SVM_NAMES = ("roi1_distances", "roi2_distances", "roi1_angles", "roi2_angles", "emotion")


@dataclass
class EmrecModel:
    """The trained SVMs and what they were trained on.

    metadata holds at least: points (the feature-point backend), scaled (parameter scaling of
    6.2.4), extra_combinations (the emotion SVM's ROI1 x ROI2 rows), trained_on (dataset summary).
    """

    svms: dict[str, TrainedSVM]
    metadata: dict = field(default_factory=dict)

    def save(self, path: str | os.PathLike, format_version: int = FORMAT_VERSION) -> Path:
        """Write the model atomically: a crash leaves the old file (or none), never half a file.
        format_version 1: as emrec wrote models before version 2 (the estimators alone), for an
        older emrec to read."""
        import skops.io as sio

        if format_version not in READABLE_VERSIONS:
            raise ValueError(f"format_version must be one of {READABLE_VERSIONS}, not {format_version!r}")
        path = Path(path)
        metadata = dict(self.metadata)
        if format_version == 1:
            metadata.pop("single_template_warp", None)
        elif metadata.get("single_template") is not None and metadata.get("single_template_warp") is None:
            # What recognising reads of the shape-free face, so that it needn't triangulate
            # (SciPy); a version 1 model saved again gets it too.
            from .canonical import template_warp

            metadata["single_template_warp"] = template_warp(np.asarray(metadata["single_template"], np.float64)).to_json()
        body = {
            "format": FORMAT,
            "format_version": format_version,
            "metadata": metadata,
            "svms": {
                name: {**svm.info(), "skops": base64.b64encode(sio.dumps(svm.svc, compression=zipfile.ZIP_DEFLATED)).decode("ascii"),
                       **({"decision": decisions.to_json(svm.decision)} if format_version > 1 and svm.decision is not None else {})}
                for name, svm in self.svms.items()
            },
        }
        body["sha256"] = _digest(body)

        def write(tmp: Path) -> None:
            with open(tmp, "w", encoding="utf-8") as f:
                json.dump(body, f, indent=1, sort_keys=True)

        return write_atomically(path, write, durable=True)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "EmrecModel":
        """Read a model file; ModelError for a missing, foreign, other-version, truncated or altered file."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ModelError(f"{path}: model file does not exist") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ModelError(f"{path}: cannot read model file ({exc})") from None
        try:
            body = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ModelError(f"{path}: not a complete emrec model file (truncated or not JSON: {exc})") from None
        if not isinstance(body, dict) or body.get("format") != FORMAT:
            raise ModelError(f"{path}: not an emrec model file")
        version = body.get("format_version")
        if version not in READABLE_VERSIONS:
            raise ModelError(
                f"{path}: model file format version {version}; this emrec reads versions "
                f"{', '.join(map(str, READABLE_VERSIONS))}. "
                "Retrain the model with this emrec (emrec train DATA --out MODEL)."
            )
        stored = body.pop("sha256", None)
        if stored != _digest(body):
            raise ModelError(f"{path}: model file content does not match its checksum (altered or damaged)")
        missing = [n for n in SVM_NAMES if n not in body.get("svms", {})]
        if missing:
            raise ModelError(f"{path}: model file lacks the SVMs {missing}")
        if version == 1:
            log.info("%s: a version 1 model file, whose SVMs skops decodes (seconds of imports); "
                     "EmrecModel.load(path).save(new_path) rewrites it as version %d", path, FORMAT_VERSION)
        svms = {}
        for name, entry in body["svms"].items():
            load_svc = functools.partial(_estimator, path, name, entry["skops"])
            if "decision" in entry:
                try:
                    decision = decisions.from_json(entry["decision"])
                except (ValueError, TypeError) as exc:  # binascii.Error is a ValueError
                    raise ModelError(f"{path}: SVM {name!r} has a damaged decision function ({exc})") from None
                svms[name] = TrainedSVM(None, entry["C"], entry["gamma"], entry["selection"], entry["cv_accuracy"],
                                        decision=decision, load_svc=load_svc)
            else:  # a version 1 file, or an estimator without a decision function of its own
                svms[name] = TrainedSVM(load_svc(), entry["C"], entry["gamma"], entry["selection"], entry["cv_accuracy"])
        return cls(svms, body.get("metadata", {}))


def _estimator(path: Path, name: str, encoded: str):
    """The scikit-learn estimator of SVM `name`, decoded by skops."""
    import skops.io as sio

    try:
        return sio.loads(base64.b64decode(encoded))  # trusted=None: only skops's safe default types
    except Exception as exc:  # skops raises several types for untrusted or broken content
        raise ModelError(f"{path}: SVM {name!r} cannot be loaded safely ({exc})") from None


def _digest(body: dict) -> str:
    canonical = json.dumps(body, sort_keys=True, separators=(",", ":")).encode("utf-8")
    return hashlib.sha256(canonical).hexdigest()
