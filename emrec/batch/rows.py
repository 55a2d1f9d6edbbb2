"""The row schema of batch results: one flat row per face, with named columns.

After OpenFace's output (one row per frame and face, columns such as ``face_id``, ``success``,
``x_0`` ... ``y_67``), a batch result is a table a scientist loads with one line of pandas.
A row is a face of an image, every face the detector found, largest first (Result.faces); an
image whose recognition failed (its closest face included) is one row with the error, and a
face after the closest whose step failed is a row with its error and its boxes.

Columns, in order (``{kind}`` is distances or angles, ``{roi}`` roi1 or roi2, ``{pid}`` an MPEG-4
point id such as 4.1, ``{class}`` one of the model's classes):

=============================  ===========  ==============================================================
file                           string       absolute path of the image (the key of resuming)
face                           int32        index of the face in the image, largest first (0: the closest
                                            face, Algorithm 2; failed images too)
success                        bool         False: the row holds an error and no results (but a failed
                                            face's boxes)
error_step, error_reason       string       the step that failed (StepError.step) and why; null on success
faces_found                    int32        number of faces the detector found (Result.faces_found)
face_x, face_y, face_w, face_h int32        the face box in input pixels (Result.faces[face].face["box"])
extended_x ... extended_h      int32        the box extended over the chin (its face["extended_box"])
face_rotation                  float64      degrees the face was turned by to level its eyes (alignment)
face_detector                  string       who found the face: haar (the thesis's cascade) or blazeface
                                            (the fallback: where the cascade found none, or beside it; emrec.blazeface)
emotion                        string       the emotion of the model's emotion stage (Result.emotion)
emotion_stage                  string       that stage: thesis, fusion or single (emrec.emotion)
confidence                     float64      the probability of emotion (Result.confidence); null where
                                            the stage gives none (the thesis's, or an older model)
probability_{emotion}          float64      that stage's probability of each of the seven emotions
emotion_{answer}               string       every answer: by distances, by angles (the thesis's stage),
                                            fusion, single; null where the model lacks that stage
au_code_{kind}_{roi}           int64        the AU-combination code (Table 5.3), e.g. 1225 = AU12 + AU25;
                                            also au_code_regional_{roi}, the regional stage's
                                            (emrec.regional), null where the model lacks it
au_probability_regional_{roi}  float64      the probability of that regional code (Result.au_probabilities);
                                            null where the model has no temperature for it
wrinkle_{roi}                  int8         wrinkle state 0/1 (Table 5.4)
x_{pid}, y_{pid}               float64      the 19 feature points in input pixels
{kind}_{name}                  float64      the parameters (Table 5.2, equation 5.2), raw face pixels / degrees
score_{kind}_{svm}_{class}     float64      decision value per class of each SVM ({svm}: roi1, roi2, emotion)
score_{stage}_emotion_{class}  float64      the fusion and single stages' score per emotion (where the model has them)
score_regional_{roi}_{class}   float64      the regional stage's score per AU code (where the model has it)
time_{stage}_ms                float64      milliseconds per stage of the whole image, every face's summed
                                            (Result.timings_ms), on the face 0 row; null on the others
=============================  ===========  ==============================================================

The score columns depend on the model's classes, so the schema is made for a model
(`result_schema`); every other column is fixed by the thesis's constants.
"""

from __future__ import annotations

import os
from typing import Any

import pyarrow as pa

from ..constants import EMOTION_STAGES
from ..errors import StepError
from ..facs import EMOTIONS
from ..parameters import ANGLES, DISTANCES, PARAMETER_TYPES, ROIS
from ..points import POINT_IDS

#: Stages of Result.timings_ms (their order in it depends on the points backend). The core has
#: no constant for them; a test (test_timing_stages_match_the_core) keeps the two in step.
TIMING_STAGES = ("read", "face_acquisition", "feature_points", "contours", "parameters", "classification", "total")

#: The SVMs whose scores are kept, per parameter type: the two ROI SVMs and the emotion SVM.
SCORE_SVMS = (*ROIS, "emotion")
#: The emotion stages beyond the thesis whose scores are kept where the model has them.
STAGES_BEYOND = tuple(s for s in EMOTION_STAGES if s != "thesis")
#: The answers of Result.emotions: by distances and by angles (the thesis's stage), then the others.
EMOTION_ANSWERS = (*PARAMETER_TYPES, *STAGES_BEYOND)
#: The kinds of Result.au_codes: the thesis's ROI SVMs per parameter type, the regional stage's.
AU_KINDS = (*PARAMETER_TYPES, "regional")

#: Error step of a file whose recognition raised something other than a StepError (a bug, a
#: library failure): it still becomes a row, never a stopped batch.
STEP_INTERNAL = "internal error"
#: Error step of a file whose worker process died (a crash in native code, memory exhausted).
STEP_WORKER = "worker"

_BOX = ("x", "y", "w", "h")

_HEAD: tuple[tuple[str, pa.DataType], ...] = (
    ("file", pa.string()),
    ("face", pa.int32()),
    ("success", pa.bool_()),
    ("error_step", pa.string()),
    ("error_reason", pa.string()),
    ("faces_found", pa.int32()),
    *((f"face_{c}", pa.int32()) for c in _BOX),
    *((f"extended_{c}", pa.int32()) for c in _BOX),
    ("face_rotation", pa.float64()),
    ("face_detector", pa.string()),
    ("emotion", pa.string()),
    ("emotion_stage", pa.string()),
    ("confidence", pa.float64()),
    *((f"probability_{emotion}", pa.float64()) for emotion in EMOTIONS),
    *((f"emotion_{answer}", pa.string()) for answer in EMOTION_ANSWERS),
    *((f"au_code_{kind}_{roi}", pa.int64()) for kind in AU_KINDS for roi in ROIS),
    *((f"au_probability_regional_{roi}", pa.float64()) for roi in ROIS),
    *((f"wrinkle_{roi}", pa.int8()) for roi in ROIS),
    *((f"{axis}_{pid}", pa.float64()) for pid in POINT_IDS for axis in ("x", "y")),
)


def parameter_names(kind: str) -> tuple[str, ...]:
    """Names of the distance or angle parameters of both ROIs (the wrinkle states are columns of their own)."""
    table = DISTANCES if kind == "distances" else ANGLES
    return tuple(name for roi in ROIS for name, *_ in table[roi])


def score_classes(model) -> dict[str, dict[str, list[str]]]:
    """{kind: {svm: [class, ...]}} of an EmrecModel, as the class labels appear in Result.scores."""
    out: dict[str, dict[str, list[str]]] = {}
    for kind in PARAMETER_TYPES:
        out[kind] = {}
        for svm in SCORE_SVMS:
            name = "emotion" if svm == "emotion" else f"{svm}_{kind}"
            out[kind][svm] = [str(c) for c in model.svms[name].classes]
    for stage in STAGES_BEYOND:
        if stage in model.svms:
            out[stage] = {"emotion": [str(c) for c in model.svms[stage].classes]}
    if "roi1_regional" in model.svms:
        out["regional"] = {roi: [str(c) for c in model.svms[f"{roi}_regional"].classes] for roi in ROIS}
    return out


def result_schema(model) -> pa.Schema:
    """The Arrow schema of the rows of recognitions with `model` (an EmrecModel)."""
    fields = [pa.field(n, t) for n, t in _HEAD]
    fields += [pa.field(f"{kind}_{n}", pa.float64()) for kind in PARAMETER_TYPES for n in parameter_names(kind)]
    fields += [
        pa.field(f"score_{kind}_{svm}_{c}", pa.float64())
        for kind, per_svm in score_classes(model).items() for svm, classes in per_svm.items() for c in classes
    ]
    fields += [pa.field(f"time_{stage}_ms", pa.float64()) for stage in TIMING_STAGES]
    return pa.schema(fields)


def result_rows(file: str, result) -> list[dict[str, Any]]:
    """The rows of one Result: one per face, largest first (face 0: the closest face).

    `file` is the key the rows are stored under (the absolute path given to the batch).
    """
    rows = [face_row(file, i, face, result.faces_found) for i, face in enumerate(result.faces)]
    for row in rows:
        if row["success"]:
            row["emotion_stage"] = result.emotion_stage
    for stage, ms in result.timings_ms.items():  # the image's times, once
        rows[0][f"time_{stage}_ms"] = ms
    return rows


def face_row(file: str, index: int, face, faces_found: int) -> dict[str, Any]:
    """The row of one FaceResult: its results, or its error (with the boxes where it was found)."""
    error = face.error
    row: dict[str, Any] = {
        "file": file, "face": index, "success": error is None,
        "error_step": error["step"] if error else None, "error_reason": error["reason"] if error else None,
        "faces_found": faces_found,
    }
    row.update(zip((f"face_{c}" for c in _BOX), face.face["box"]))
    row.update(zip((f"extended_{c}" for c in _BOX), face.face["extended_box"]))
    row["face_rotation"] = face.face.get("rotation")
    row["face_detector"] = face.face.get("detector")
    if error:
        return row
    row["emotion"] = face.emotion
    row["confidence"] = face.confidence
    for emotion, p in (face.probabilities or {}).items():
        row[f"probability_{emotion}"] = p
    for answer in EMOTION_ANSWERS:
        row[f"emotion_{answer}"] = (face.emotions or {}).get(answer)
    for kind, codes in face.au_codes.items():
        for roi, code in codes.items():
            row[f"au_code_{kind}_{roi}"] = code
    for roi, p in (face.au_confidence or {}).items():
        row[f"au_probability_regional_{roi}"] = p
    for roi, state in face.wrinkles.items():
        row[f"wrinkle_{roi}"] = state
    for pid, (x, y) in face.points.items():
        row[f"x_{pid}"], row[f"y_{pid}"] = x, y
    for kind, values in (("distances", face.distances), ("angles", face.angles)):
        for name, value in values.items():
            if not name.startswith("wrinkle_"):  # the wrinkle states have their own columns
                row[f"{kind}_{name}"] = value
    for kind, per_svm in face.scores.items():
        for svm, scores in per_svm.items():
            for cls, score in scores.items():
                row[f"score_{kind}_{svm}_{cls}"] = score
    return row


def error_row(file: str, step: str, reason: str) -> dict[str, Any]:
    """The row of an image that failed: its error, no results (face 0: the image's first face)."""
    return {"file": file, "face": 0, "success": False, "error_step": step, "error_reason": reason}


def step_error_row(file: str, exc: StepError) -> dict[str, Any]:
    return error_row(file, exc.step, exc.reason)


def unexpected_error_row(file: str, exc: BaseException) -> dict[str, Any]:
    return error_row(file, STEP_INTERNAL, f"{type(exc).__name__}: {exc}")


def rows_table(rows: list[dict[str, Any]], schema: pa.Schema) -> pa.Table:
    """An Arrow table of rows in `schema`; raises ValueError naming keys the schema lacks (a core change)."""
    names = set(schema.names)
    unknown = sorted({k for r in rows for k in r} - names)
    if unknown:
        raise ValueError(f"result fields without a batch column: {', '.join(unknown)} (update emrec/batch/rows.py)")
    return pa.Table.from_pylist(rows, schema=schema)


def normalise_path(path: str | os.PathLike) -> str:
    """The key a file is stored under: its absolute, normalised path (symlinks kept: they are inputs of their own)."""
    return os.path.abspath(os.fspath(path))
