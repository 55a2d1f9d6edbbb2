"""The landmark backend of the feature points: dlib's 68-point shape predictor (iBUG 300-W
annotation, shipped offline in `face-recognition-models`), mapped to the thesis's 19 MPEG-4 points.

Beside the contour backend (section 5.2.2) and never instead of it: the thesis's own finding is
that its contour points are often wrong (6.2.3, 6.2.5). Everything after the points (parameters,
SVMs, AUs, emotion) is shared by both backends.
"""

from __future__ import annotations

import importlib.util
import threading
from pathlib import Path

import cv2
import numpy as np

from .acquisition import Box, Face
from .constants import FACE_HEIGHT, FACE_WIDTH
from .errors import STEP_FEATURE_DETECTION, StepError
from .points import POINT_IDS, FeaturePoints

#: MPEG-4 point -> iBUG 68 indices whose mean it is (0-based; iBUG's "right" is the person's right,
#: on the image's left, as MPEG-4's even numbers). Where MPEG-4 names a lid's middle and iBUG has
#: two points on the lid, their mean is used.
MPEG4_FROM_IBUG: dict[str, tuple[int, ...]] = {
    "4.6": (17,), "4.4": (19,), "4.2": (21,),  # person's right brow: outer, middle, inner
    "4.1": (22,), "4.3": (24,), "4.5": (26,),  # person's left brow: inner, middle, outer
    "3.12": (36,), "3.2": (37, 38), "3.8": (39,), "3.4": (40, 41),  # right eye: outer, top, inner, bottom
    "3.11": (42,), "3.1": (43, 44), "3.7": (45,), "3.3": (46, 47),  # left eye: inner, top, outer, bottom
    "9.15": (33,),  # nose bottom, middle
    "8.4": (48,), "8.1": (51,), "8.3": (54,), "8.2": (57,),  # mouth: right corner, upper lip top, left corner, lower lip bottom
}

#: The one shape predictor of the process (~65 MB, ~0.4 s to load) and the lock its calls take:
#: dlib objects may be used from any thread but not from two at once (its maintainer, dlib issues
#: 340 and 998). One per thread instead cost a web server a load and a copy for each of its pool's
#: threads; a call takes ~1 ms, so the lock costs threads little.
_shared: dict = {}
_lock = threading.Lock()

#: The 68-point model file inside the face-recognition-models package.
PREDICTOR_FILE = "shape_predictor_68_face_landmarks.dat"


def predictor_path() -> Path:
    """Where face-recognition-models keeps the 68-point model.

    Found without importing the package: its __init__ imports pkg_resources, which newer
    setuptools no longer ship.
    """
    spec = importlib.util.find_spec("face_recognition_models")
    if spec is None or not spec.submodule_search_locations:
        raise RuntimeError("the landmark backend needs the face-recognition-models package (pip install face-recognition-models)")
    path = Path(next(iter(spec.submodule_search_locations))) / "models" / PREDICTOR_FILE
    if not path.is_file():
        raise RuntimeError(f"{path} is missing from the face-recognition-models package")
    return path


def _predictor():
    """dlib's shape predictor, loaded on first use; call it holding _lock."""
    if "predictor" not in _shared:
        import dlib

        with _lock:
            if "predictor" not in _shared:
                _shared["predictor"] = dlib.shape_predictor(str(predictor_path()))
    return _shared["predictor"]


def detect_landmarks(grey: np.ndarray, box: Box) -> np.ndarray:
    """The 68 iBUG landmarks, (68, 2) float input pixels, of the face in `box` of a grey image.

    A box that runs off the image (a face crop's, acquisition.detect_faces) is searched on the
    image with its edge pixels replicated around it, as the normalisation fills such a box:
    dlib reads the pixels outside an image as black, and a black band where the cheeks and
    chin should be pulls the jaw's points in.
    """
    import dlib

    h, w = grey.shape[:2]
    pad = max(0, -box.x, -box.y, box.x + box.w - w, box.y + box.h - h)
    if pad:
        grey = cv2.copyMakeBorder(grey, pad, pad, pad, pad, cv2.BORDER_REPLICATE)
    predictor, grey = _predictor(), np.ascontiguousarray(grey)
    with _lock:
        shape = predictor(grey, dlib.rectangle(box.x + pad, box.y + pad, box.x + box.w + pad, box.y + box.h + pad))
    return np.array([[p.x - pad, p.y - pad] for p in shape.parts()], dtype=np.float64)


#: MPEG4_FROM_IBUG as two index arrays in POINT_IDS order: each point is the mean of its first and
#: second landmark (the same one twice where it is one landmark; (a + a) / 2 == a).
_FIRST = np.array([MPEG4_FROM_IBUG[pid][0] for pid in POINT_IDS])
_SECOND = np.array([MPEG4_FROM_IBUG[pid][-1] for pid in POINT_IDS])
assert all(len(MPEG4_FROM_IBUG[pid]) <= 2 for pid in POINT_IDS)


def mpeg4_points(landmarks_face: np.ndarray) -> FeaturePoints:
    """The 19 MPEG-4 points from 68 landmarks given in face pixels."""
    # One array expression rather than 19 means (0.1 ms): the same values, a mean of one or two.
    m = np.asarray(landmarks_face, dtype=np.float64)
    pts = ((m[_FIRST] + m[_SECOND]) / 2).tolist()
    return FeaturePoints({pid: (x, y) for pid, (x, y) in zip(POINT_IDS, pts)})


def landmark_points(grey_frame: np.ndarray, face: Face) -> tuple[FeaturePoints, np.ndarray]:
    """The 19 points (face pixels) and all 68 landmarks (face pixels) of the acquired face."""
    marks = face.to_face(detect_landmarks(grey_frame, face.box))
    return landmark_points_from(face, marks), marks


def landmark_points_from(face: Face, marks: np.ndarray) -> FeaturePoints:
    """The 19 points from 68 landmarks in face pixels.

    Raises StepError (feature detection) where the landmarks fall outside the normalised face,
    which happens only where the detected box holds no face.
    """
    inside = (marks[:, 0] > -0.1 * FACE_WIDTH) & (marks[:, 0] < 1.1 * FACE_WIDTH) & (marks[:, 1] > -0.1 * FACE_HEIGHT) & (marks[:, 1] < 1.1 * FACE_HEIGHT)
    if inside.mean() < 0.9:
        raise StepError(STEP_FEATURE_DETECTION, "the landmarks fall outside the detected face")
    return mpeg4_points(marks)
