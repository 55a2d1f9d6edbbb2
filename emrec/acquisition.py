"""Face acquisition (section 5.2.1): grey scale, histogram equalisation, Haar face
detection, the closest face (Algorithm 2), chin extension and the 270x300 normalisation."""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from .constants import CHIN_EXTENSION, FACE_HEIGHT, FACE_WIDTH, MIN_FACE_SIZE
from .errors import STEP_FACE_DETECTION, STEP_NORMALISATION, StepError

#: The cascade of the thesis: OpenCV's frontal-face Haar cascade (Viola-Jones with Lienhart's extension).
CASCADE_FILE = "haarcascade_frontalface_default.xml"


@dataclass(frozen=True)
class Box:
    """An axis-aligned box in input-image pixels."""

    x: int
    y: int
    w: int
    h: int

    @property
    def area(self) -> int:
        return self.w * self.h

    def to_list(self) -> list[int]:
        return [int(self.x), int(self.y), int(self.w), int(self.h)]


@dataclass(frozen=True)
class DetectorOptions:
    """How the Haar cascade is run.

    scale_factor, min_neighbors : the arguments of detectMultiScale.
    min_face_fraction : smallest face searched, as a share of the image's shorter side.
    detection_min_px : the image is shrunk (for detection only) until the smallest face searched
        is this many pixels; the cascade's own window is 24 px, so detection costs about the same
        on a 1024x681 photo as on a thumbnail. None detects at full resolution, as the thesis did
        (see thesis()).
    """

    scale_factor: float = 1.2
    min_neighbors: int = 3
    min_face_fraction: float = 0.2
    detection_min_px: int | None = 24

    @classmethod
    def thesis(cls) -> "DetectorOptions":
        """detectMultiScale as the thesis ran it: OpenCV's defaults on the full-resolution image.

        The default options find the same faces (on taiwanese and London images: 8 misses in
        1,283 against 7) in about half the time, at 20% scale steps on a shrunken image.
        """
        return cls(scale_factor=1.1, min_neighbors=3, detection_min_px=None)


@dataclass(frozen=True)
class Face:
    """The normalised face and where it came from.

    box : the detected face (Algorithm 2's choice), input pixels.
    extended_box : box extended down to the chin; what was resized to 270x300.
    faces : every face the detector found, largest first.
    grey : the equalised grey face, FACE_HEIGHT x FACE_WIDTH, uint8.
    """

    box: Box
    extended_box: Box
    faces: tuple[Box, ...]
    grey: np.ndarray

    def to_input(self, points: np.ndarray) -> np.ndarray:
        """Map (N, 2) points of the 270x300 face back to input-image pixels."""
        eb = self.extended_box
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        return np.column_stack(
            [eb.x + pts[:, 0] * eb.w / FACE_WIDTH, eb.y + pts[:, 1] * eb.h / FACE_HEIGHT]
        )


@lru_cache(maxsize=None)
def _cascade(name: str = CASCADE_FILE) -> cv2.CascadeClassifier:
    path = os.path.join(cv2.data.haarcascades, name)
    cascade = cv2.CascadeClassifier(path)
    if cascade.empty():
        raise RuntimeError(f"OpenCV's Haar cascade {path} could not be loaded; is opencv-contrib-python-headless installed?")
    return cascade


def equalised_grey(image_bgr: np.ndarray) -> np.ndarray:
    """Grey scale, then OpenCV's histogram equalisation: the thesis's step before detection."""
    return cv2.equalizeHist(cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY))


def _run_cascade(grey: np.ndarray, scale: float, scale_factor: float, min_neighbors: int,
                 min_px: int, max_px: int | None = None) -> list[Box]:
    small = grey if scale == 1.0 else cv2.resize(grey, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    max_size = (max_px, max_px) if max_px else None
    found = _cascade().detectMultiScale(
        small, scaleFactor=scale_factor, minNeighbors=min_neighbors, minSize=(min_px, min_px),
        **({"maxSize": max_size} if max_size else {}),
    )
    return [Box(*(int(round(v / scale)) for v in f)) for f in (found if len(found) else [])]


def detect_faces(grey: np.ndarray, options: DetectorOptions = DetectorOptions()) -> list[Box]:
    """Every face of the Haar cascade in an equalised grey image, input pixels, largest first."""
    h, w = grey.shape[:2]
    min_side = max(24, int(round(min(h, w) * options.min_face_fraction)))
    scale = 1.0
    if options.detection_min_px is not None and min_side > options.detection_min_px:
        scale = options.detection_min_px / min_side
    boxes = _run_cascade(grey, scale, options.scale_factor, options.min_neighbors, max(24, int(round(min_side * scale))))
    return sorted(boxes, key=lambda b: b.area, reverse=True)


def closest_face(faces: list[Box]) -> Box:
    """Algorithm 2, "Detection of the closest face", compared by area.

    The thesis keeps the first face unless a later one is larger in width *and* height; that can
    keep a smaller face when a later one is larger in one side only. Comparing areas picks the
    largest, i.e. closest, face in every case, and equals the thesis's choice when the boxes are
    square (OpenCV's Haar boxes always are). Ties keep the earlier face, as Algorithm 2 does.
    """
    if not faces:
        raise StepError(STEP_FACE_DETECTION, "no face found")
    best = faces[0]
    for f in faces[1:]:
        if f.area > best.area:
            best = f
    return best


def extend_to_chin(box: Box, extension: float = CHIN_EXTENSION) -> Box:
    """The detected box extended down by `extension` of its height (section 5.2.1)."""
    return Box(box.x, box.y, box.w, int(round(box.h * (1.0 + extension))))


def crop_padded(image: np.ndarray, box: Box) -> np.ndarray:
    """The box's pixels; parts outside the image are filled by replicating the border.

    Cropped portraits (taiwanese, passport photos) end at the chin: padding keeps the face's
    proportions the same as in a wider photo, where clipping would stretch it.
    """
    h, w = image.shape[:2]
    x0, y0, x1, y1 = box.x, box.y, box.x + box.w, box.y + box.h
    pad = (max(0, -y0), max(0, y1 - h), max(0, -x0), max(0, x1 - w))
    crop = image[max(0, y0) : min(h, y1), max(0, x0) : min(w, x1)]
    if any(pad):
        crop = cv2.copyMakeBorder(crop, *pad, cv2.BORDER_REPLICATE)
    return crop


def normalise(grey: np.ndarray, box: Box) -> np.ndarray:
    """The face resized to 270x300 with OpenCV's scaling function (section 5.2.1)."""
    if min(box.w, box.h) < MIN_FACE_SIZE:
        raise StepError(
            STEP_NORMALISATION,
            f"face of {box.w}x{box.h} px is too small for the {FACE_WIDTH}x{FACE_HEIGHT} normalisation "
            f"(at least {MIN_FACE_SIZE} px needed)",
        )
    crop = crop_padded(grey, box)
    interpolation = cv2.INTER_AREA if crop.shape[1] > FACE_WIDTH else cv2.INTER_LINEAR
    return cv2.resize(crop, (FACE_WIDTH, FACE_HEIGHT), interpolation=interpolation)


def acquire_face(image_bgr: np.ndarray, options: DetectorOptions = DetectorOptions()) -> Face:
    """Detect the closest face and normalise it: the whole of section 5.2.1 but the regions."""
    grey = equalised_grey(image_bgr)
    faces = detect_faces(grey, options)
    box = closest_face(faces)
    extended = extend_to_chin(box)
    return Face(box=box, extended_box=extended, faces=tuple(faces), grey=normalise(grey, extended))
