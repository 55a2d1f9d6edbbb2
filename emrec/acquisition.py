"""Face acquisition (section 5.2.1): grey scale, histogram equalisation, Haar face
detection, the closest face (Algorithm 2), chin extension and the 270x300 normalisation."""

from __future__ import annotations

import os
import threading
from dataclasses import dataclass, field, replace
from typing import Callable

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
    min_face_fraction : smallest face searched, as a share of the image's shorter side, in
        (0, 1]. The default 0.2 keeps detection within the speed budget; the faces of a group
        photo, or of a person a few metres from a robot's camera, are smaller: 0.1 finds faces
        half as large at ~1.8 times the time per image, 0.05 at ~5 times (bench_core.py
        --min-faces; README, "Faces further away").
    detection_min_px : the image is shrunk (for detection only) until the smallest face searched
        is this many pixels; the cascade's own window is 24 px, so detection costs about the same
        on a 1024x681 photo as on a thumbnail. None detects at full resolution, as the thesis did
        (see thesis()).
    retry : where the search finds nothing on the shrunk image, search again at the thesis's 10%
        scale steps on an image twice as large (6 of the 204 frl_london faces are found only so;
        it costs time only where the first search failed).
    fallback : where the cascade (its retry, and with the Recognizer's alignment its rotated
        search) finds nothing, take the faces of BlazeFace, a neural detector, as the boxes the
        cascade would give (emrec.blazeface): masked faces, which the cascade hardly ever finds,
        and 2 of the 1,232 taiwanese images. Off in thesis().
    both_detectors : run the fallback on every image, not only where the cascade finds none, and
        add the faces it finds that no face of the cascade overlaps: in a group, a masked or
        turned person beside people the cascade finds (bench_groups.py: a masked face beside two
        others found 8.8% -> 100% of the time). ~1.3 times the time of a 1024x681 photo at the
        default smallest face (20.4 -> 26.9 ms), three runs of BlazeFace (more for smaller faces:
        emrec.blazeface.windows); off by default, as the thesis's one face per image needs no
        second detector. Needs fallback.
    crop_border : for face crops (detect_faces): where the cascade finds no face, or one of at
        least FACE_CROP_SHARE of the image's shorter side, it searches again on the image with a
        border of this share of the shorter side, its edge pixels replicated. 0: never (thesis()).
    screen : with the fallback on, where the cascade's first search of an image finds no face,
        the fallback detector looks at it at once (Glance), and where it sees no face either the
        search ends there: no finer retry, bordered or rotated search (each a cascade run on a
        larger or another image: an image without a face took 10-40 times a face's time, and
        found false faces in textures). The fallback then takes its faces from that look. The
        look is trusted only where the faces searched are SCREEN_MIN_FACE px or more (the default
        smallest face of a photo from a 400 px shorter side on). On 4,496 images made from
        taiwanese and frl_london (whole, rotated, cropped, placed small, masked) every result is
        the same with and without it (benchmarks/bench_no_face.py --check). Without the
        fallback (thesis()) there is no screen: the cascade alone searches.
    verify : with the fallback on, the cascade's faces of the searches after the first (its
        retry, the bordered search, and every search of a turned image in the Recognizer's
        rotated search) are kept only where the fallback detector, looking at the face, finds it
        too (verified_faces). Those searches look at many more windows than the first, where the
        cascade finds false faces: in textures, on a cat, inside a face that is tilted. Faces
        of the first search aren't verified (none of the 1,436 taiwanese and frl_london photos'
        is false; it would cost ~3 ms an image) but, with upright on, those grouped from
        WEAK_NEIGHBOURS windows or fewer (a turned face found the wrong way up); nor, but in a
        turned image, faces under VERIFY_MIN_FACE px, which the fallback doesn't tell from
        textures, unless it sees a face NESTED_GROWTH times their side about them
        (Glance.encloses).
    upright : with the fallback on, each face it finds is looked at in four quarter turns
        (emrec.blazeface.upright): its keypoints follow a face's roll only to about 90 degrees,
        and an upside-down face is found with them laid out as an upright face's. A face turned
        by more than TURN_MIN_DEGREES is then normalised from the input turned upright about it
        (Face.turns): a photo on its side, upside down, a person lying down. Every face the
        cascade finds is upright to about that already. ~8 ms a fallback face.
    """

    scale_factor: float = 1.2
    min_neighbors: int = 3
    min_face_fraction: float = 0.2
    detection_min_px: int | None = 24
    retry: bool = True
    fallback: bool = True
    both_detectors: bool = False
    crop_border: float = 0.25
    screen: bool = True
    verify: bool = True
    upright: bool = True

    def __post_init__(self):
        check_min_face(self.min_face_fraction)
        border = self.crop_border
        if isinstance(border, bool) or not isinstance(border, (int, float)) or not 0 <= border <= 1:
            raise ValueError(f"crop_border is a share of the image's shorter side in [0, 1], not {self.crop_border!r}")
        if self.both_detectors and not self.fallback:
            raise ValueError("both_detectors runs the fallback detector on every image: it can't be on without the fallback")

    @classmethod
    def thesis(cls) -> "DetectorOptions":
        """detectMultiScale as the thesis ran it: OpenCV's defaults on the full-resolution image.

        The default options find the same faces (on taiwanese and London images: 8 misses in
        1,283 against 7) in about half the time, at 20% scale steps on a shrunken image.
        """
        return cls(scale_factor=1.1, min_neighbors=3, detection_min_px=None, fallback=False, crop_border=0.0,
                   screen=False, verify=False, upright=False)

    @property
    def screens(self) -> bool:
        """The fallback detector screens the images where the cascade's first search finds no face."""
        return self.screen and self.fallback

    @property
    def verifies(self) -> bool:
        """The fallback detector verifies the cascade's faces of the further searches."""
        return self.verify and self.fallback

    @property
    def turns_upright(self) -> bool:
        """The fallback detector's faces are turned upright where they are turned (Face.turns)."""
        return self.upright and self.fallback


def check_min_face(fraction: float) -> float:
    """A smallest face share of the shorter side, checked: ValueError unless 0 < fraction <= 1."""
    if isinstance(fraction, bool) or not isinstance(fraction, (int, float)) or not 0 < fraction <= 1:
        raise ValueError(f"the smallest face must be a share of the image's shorter side in (0, 1], not {fraction!r}")
    return float(fraction)


def parse_min_face(value: object) -> float:
    """A smallest face as a user gives it (a number, or its text: a command line, a ROS launch
    file), checked as check_min_face; ValueError naming what is wrong."""
    try:
        share = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"expected a number, a share of the image's shorter side in (0, 1], not {value!r}") from None
    return check_min_face(share)


class _Deferred:
    """A Face field that may be given as a zero-argument function, called on first use (and kept).

    The aligned pass (recognizer._aligned) makes a second Face and the first one's 270x300 face
    is then never looked at, nor is an aligned frame by the landmark backend (its landmarks are
    turned with the face, not searched again): deferring them saves a resize and a warp of a
    ~700 px square per image (~1.4 ms of a 1024x681 one). A dataclass field of descriptor type
    (see the dataclasses docs): __init__ sets it through __set__.
    """

    def __init__(self, default=AttributeError):
        self.default = default

    def __set_name__(self, owner, name):
        self.key = "_deferred_" + name

    def __get__(self, obj, objtype=None):
        if obj is None:  # the class's own lookup: the field's default, or none (AttributeError)
            if self.default is AttributeError:
                raise AttributeError(self.key)
            return self.default
        value = obj.__dict__[self.key]
        if callable(value):
            value = value()
            obj.__dict__[self.key] = value
        return value

    def __set__(self, obj, value):
        obj.__dict__[self.key] = value


@dataclass(frozen=True)
class Face:
    """The normalised face and where it came from.

    box : the detected face (Algorithm 2's choice), pixels of the detection frame.
    extended_box : box extended down to the chin; what was resized to 270x300.
    faces : every face the detector found, largest first.
    grey : the equalised grey face, FACE_HEIGHT x FACE_WIDTH, uint8.
    frame : the grey (not equalised) image the boxes are in: the input, or the input rotated so
        that the eyes are level (rotation alignment, future work of section 7.3).
    rotation : degrees the input was rotated by (counter-clockwise on screen) to make the frame.
    frame_to_input : 2x3 affine matrix from frame to input pixels (None: the frame is the input).
    detected : every face the detector found, as input-pixel boxes, largest first.
    detectors : the detector that found each of faces: "haar" (the thesis's cascade), "blazeface"
        (the fallback, DetectorOptions.fallback; beside the cascade with both_detectors) or "given"
        (a box passed to acquire_face); empty: all the cascade's. found_by is the face's own.
    turns : the degrees each of faces is turned by in the frame, where the fallback detector
        found it turned further than TURN_MIN_DEGREES (DetectorOptions.upright), else 0; empty:
        none. The Recognizer normalises such a face from the input turned upright (turn_of).
    input_greys : the input's grey and equalised grey images (for a second, aligned pass).
    grey and frame may be given as zero-argument functions: they are made on first use
    (_Deferred). dataclasses.replace reads every field, and so makes them.
    """

    box: Box
    extended_box: Box
    faces: tuple[Box, ...]
    grey: np.ndarray = _Deferred()
    frame: np.ndarray | None = _Deferred(None)
    rotation: float = 0.0
    frame_to_input: np.ndarray | None = None
    detected: tuple[Box, ...] = ()
    detectors: tuple[str, ...] = ()
    turns: tuple[float, ...] = ()
    input_greys: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    def __getstate__(self) -> dict:
        # Deferred fields are made before pickling or copying (a function may not pickle).
        self.grey, self.frame  # noqa: B018
        return dict(self.__dict__)

    def detector_of(self, box: Box) -> str:
        """Which detector found `box`, one of faces (Face.detectors)."""
        return self.detectors[self.faces.index(box)] if self.detectors else "haar"

    def turn_of(self, box: Box) -> float:
        """The degrees `box`, one of faces, is turned by in the frame (Face.turns)."""
        return self.turns[self.faces.index(box)] if self.turns else 0.0

    @property
    def found_by(self) -> str:
        """Which detector found the face's own box."""
        return self.detector_of(self.box)

    def input_box(self, box: Box | None = None) -> Box:
        """A box of the frame (default: the face's box) as an axis-aligned box of input pixels."""
        return _input_box(self.frame_to_input, box or self.box)

    def to_frame(self, points: np.ndarray) -> np.ndarray:
        """Map (N, 2) points of the 270x300 face to frame pixels."""
        eb = self.extended_box
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        return np.column_stack([eb.x + pts[:, 0] * eb.w / FACE_WIDTH, eb.y + pts[:, 1] * eb.h / FACE_HEIGHT])

    def to_face(self, points: np.ndarray) -> np.ndarray:
        """Map (N, 2) frame pixels to the 270x300 face's pixels (the inverse of to_frame)."""
        eb = self.extended_box
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        return np.column_stack([(pts[:, 0] - eb.x) * FACE_WIDTH / eb.w, (pts[:, 1] - eb.y) * FACE_HEIGHT / eb.h])

    def to_input(self, points: np.ndarray) -> np.ndarray:
        """Map (N, 2) points of the 270x300 face back to input-image pixels."""
        pts = self.to_frame(points)
        if self.frame_to_input is None:
            return pts
        return pts @ self.frame_to_input[:, :2].T + self.frame_to_input[:, 2]

    def input_to_frame(self, points: np.ndarray) -> np.ndarray:
        """Map (N, 2) input-image pixels to frame pixels (the inverse of the frame's rotation)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if self.frame_to_input is None:
            return pts
        m = cv2.invertAffineTransform(self.frame_to_input)
        return pts @ m[:, :2].T + m[:, 2]

    def box_corners(self, box: Box | None = None) -> np.ndarray:
        """The four corners of a box of the frame (default: the extended box) in input pixels."""
        return _box_corners(self.frame_to_input, box or self.extended_box)


def _box_corners(frame_to_input: np.ndarray | None, b: Box) -> np.ndarray:
    corners = np.array([[b.x, b.y], [b.x + b.w, b.y], [b.x + b.w, b.y + b.h], [b.x, b.y + b.h]], dtype=np.float64)
    if frame_to_input is None:
        return corners
    return corners @ frame_to_input[:, :2].T + frame_to_input[:, 2]


def _input_box(frame_to_input: np.ndarray | None, box: Box) -> Box:
    """Face.input_box of a box of a frame that maps to the input by frame_to_input."""
    c = _box_corners(frame_to_input, box)
    x0, y0 = np.floor(c.min(axis=0)).astype(int)
    x1, y1 = np.ceil(c.max(axis=0)).astype(int)
    return Box(int(x0), int(y0), int(x1 - x0), int(y1 - y0))


_local = threading.local()


def _cascade(name: str = CASCADE_FILE) -> cv2.CascadeClassifier:
    """The cascade, one per thread: a CascadeClassifier shared by threads that detect at the same
    time returns wrong faces (seen with 6 threads: 403 of ~46 x 6 boxes differed)."""
    cascades = _local.__dict__.setdefault("cascades", {})
    if name not in cascades:
        path = os.path.join(cv2.data.haarcascades, name)
        cascade = cv2.CascadeClassifier(path)
        if cascade.empty():
            raise RuntimeError(f"OpenCV's Haar cascade {path} could not be loaded; is opencv-contrib-python-headless installed?")
        cascades[name] = cascade
    return cascades[name]


def equalised_grey(image_bgr: np.ndarray) -> np.ndarray:
    """Grey scale, then OpenCV's histogram equalisation: the thesis's step before detection."""
    return cv2.equalizeHist(cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY))


def input_greys(image_bgr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The input's grey and equalised grey images (Face.input_greys), made once per input.

    Equalised over the whole input in every case, so that an aligned face is normalised from
    the same grey values as an upright one (and each rotation of the search from the same ones).
    """
    raw = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY)
    return raw, cv2.equalizeHist(raw)


#: From this many source pixels on (2048x2048), area_shrink halves first. Every image of the
#: figures in README and docs/ is under it, and so shrunk as before: taiwanese's 256x256,
#: frl_london's 1350x1350 and the copy of it with the face-crop search's border (2025x2025, 4.1
#: MP), bench_core's 1024x681. A phone's photo (9-12 MP) is over it.
LARGE_SHRINK_PIXELS = 4_200_000


def area_shrink(image: np.ndarray, size: tuple[int, int] | None = None, scale: float | None = None) -> np.ndarray:
    """cv2.resize(image, size, fx=scale, fy=scale, interpolation=cv2.INTER_AREA): the image shrunk
    to size (width, height), or by scale, by area averaging.

    In one step, except where the source has LARGE_SHRINK_PIXELS or more: then halved while it is
    still twice the size asked for or more (OpenCV's fast path, ~0.1 ns a pixel against ~3 for
    other factors), and the rest in one step. A 3024x3024 photo's copy for detection takes ~1
    ms so instead of ~30; a 4032x3024 JPEG is read and recognised in 0.77-0.78 of the time
    (benchmarks/bench_large.py). Not on smaller images: the steps differ from one by a grey level
    or two, and the cascade answers with boxes 2.9% of their side away; the contour path, as
    fragile as the thesis found (6.2.3), had its frl_london point error go 0.098 -> 0.103 so (the
    aim is <= 0.10, docs/points.md, thirteenth session)."""
    large = image.shape[0] * image.shape[1] >= LARGE_SHRINK_PIXELS
    while large and (min(image.shape[1] / size[0], image.shape[0] / size[1]) if size else 1.0 / scale) >= 2:
        image = cv2.resize(image, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
        if scale:
            scale *= 2
    return cv2.resize(image, size, fx=scale or 0, fy=scale or 0, interpolation=cv2.INTER_AREA)


def shrunk_for_detection(grey: np.ndarray, scale: float) -> np.ndarray:
    """The grey image shrunk by `scale` (< 1) by area averaging (area_shrink)."""
    return area_shrink(grey, scale=scale)


def _run_cascade(grey: np.ndarray, scale: float, scale_factor: float, min_neighbors: int,
                 min_px: int, max_px: int | None = None) -> list[tuple[Box, int]]:
    """The cascade's boxes in input pixels, each with its number of neighbours (the windows
    grouped into it: detectMultiScale2, whose boxes are detectMultiScale's)."""
    small = grey if scale == 1.0 else shrunk_for_detection(grey, scale)
    max_size = (max_px, max_px) if max_px else None
    found, neighbours = _cascade().detectMultiScale2(
        small, scaleFactor=scale_factor, minNeighbors=min_neighbors, minSize=(min_px, min_px),
        **({"maxSize": max_size} if max_size else {}),
    )
    return [(Box(int(round(x / scale)), int(round(y / scale)), int(round(bw / scale)), int(round(bh / scale))), int(n))
            for (x, y, bw, bh), n in zip(found if len(found) else [], np.ravel(neighbours))]


def smallest_face_px(grey: np.ndarray, options: DetectorOptions) -> int:
    """The smallest face searched in this image, pixels (never under the cascade's 24 px window)."""
    return max(24, int(round(min(grey.shape[:2]) * options.min_face_fraction)))


#: A face of at least this share of the image's shorter side may be the inner face of a face crop
#: (detect_faces; a crop to the cascade's own box: 0.80): the taiwanese portraits' faces are 0.67
#: of it (median; 289 of 1,232 over 0.7, searched twice, none of their results moved), the face of
#: bench_core.py's 1024x681 image 0.58, London's 0.40. At 0.6, 9 taiwanese faces moved.
FACE_CROP_SHARE = 0.7
#: The bordered search's face replaces the first one where it is at least this much larger: a step
#: of the cascade's 1.2 scale steps, not the few per cent that any change of the image moves a box.
FACE_CROP_GROWTH = 1.2
#: Where a face was found, the bordered search is after a larger one: it looks only at windows of
#: at least this share of the first face's side, on the image shrunk as for the first search (so
#: the windows it looks at are the first search's): ~5 ms instead of ~13 on a 256 px crop.
BORDERED_WINDOWS = 0.7


#: The screen (DetectorOptions.screen) trusts the fallback detector's look only where every face
#: searched is at least this many pixels and at least SCREEN_SHARE of the square it is looked for
#: in: frl_london faces placed in a 640x480 frame score under the network's threshold where smaller
#: (40-64 px faces: 1-36 of 204; 80 px faces at 0.17 of the square: 10; 96 px faces at 0.2: none,
#: the lowest 0.61). So the default smallest face (0.2 of the shorter side) is screened from a
#: 400 px shorter side on; a thumbnail, or faces searched further away, are searched in full.
SCREEN_MIN_FACE = 80
SCREEN_SHARE = 0.2


class Glance:
    """The fallback detector's look at an equalised grey image (emrec.blazeface.look at the
    smallest face searched), taken where first asked for and kept: it gives the fallback's faces
    and screens the cascade's further searches (DetectorOptions.screen, sees_no_face)."""

    def __init__(self, grey: np.ndarray, options: DetectorOptions):
        self.grey, self.min_side, self.crop_border = grey, smallest_face_px(grey, options), options.crop_border
        self._look = self._detections = self._sees_none = self._whole = None
        self._upright: dict[int, tuple] = {}

    @property
    def look(self):
        """BlazeFace's outputs on the image's windows for the smallest face (emrec.blazeface.Look)."""
        if self._look is None:
            from . import blazeface  # imported here: LiteRT is loaded only where BlazeFace runs

            self._look = blazeface.look(self.grey, self.min_side)
        return self._look

    @property
    def detections(self) -> list:
        """The fallback's detections (emrec.blazeface.Detection), most confident first."""
        if self._detections is None:
            from . import blazeface

            self._detections = blazeface.detect(self.grey, self.min_side, self.look)
        return self._detections

    def upright(self, i: int) -> tuple:
        """detections[i] as seen the right way up, and its quarter turn (emrec.blazeface.upright),
        looked at once (~8 ms)."""
        if i not in self._upright:
            from . import blazeface

            self._upright[i] = blazeface.upright(self.grey, self.detections[i],
                                                 confirm=lambda d: cascade_sees_upright(self.grey, d))
        return self._upright[i]

    def encloses(self, face: Box) -> bool:
        """Whether the network's look at the whole image (one run, made once) sees a face of
        NESTED_GROWTH times the face's side or more (its own box's longer side) about the face's
        centre: the cascade's face is then a part of it (verified_faces)."""
        if self._whole is None:
            from . import blazeface

            # Where the fallback's own look is the one run on the whole image, it is that look.
            h, w = self.grey.shape[:2]
            one = blazeface.windows(h, w, self.min_side) == blazeface.windows(h, w)
            self._whole = self.detections if one else blazeface.detect(self.grey)
        cx, cy = face.x + face.w / 2, face.y + face.h / 2
        return any(float((d.corners[1] - d.corners[0]).max()) >= NESTED_GROWTH * face.w
                   and d.corners[0][0] <= cx <= d.corners[1][0] and d.corners[0][1] <= cy <= d.corners[1][1]
                   for d in self._whole)

    def sees_no_face(self) -> bool:
        """True where the look can be trusted (SCREEN_MIN_FACE) and no anchor of the network
        scores over its threshold (MIN_SCORE, the fallback's), in squares holding the smallest
        face at SCREEN_SHARE or more, nor, where the bordered search is on, on the whole image
        with a mid-grey border (one run): on a tight face crop the network scores the face under
        the threshold (frl_london cropped a tenth inside the cascade's box: 0.37-0.50 for 18 of
        204), with the border 0.76 or more (at 256 and 512 px)."""
        if self._sees_none is None:
            self._sees_none = self.min_side >= SCREEN_MIN_FACE and not self._sees_a_face()
        return self._sees_none

    def _sees_a_face(self) -> bool:
        from . import blazeface

        # windows() holds a face of its min_side at SMALLEST_SHARE of a square: asked for a
        # smaller one, it holds this one at SCREEN_SHARE (the fallback's own where they agree).
        wanted = self.min_side * blazeface.SMALLEST_SHARE / SCREEN_SHARE
        h, w = self.grey.shape[:2]
        same = blazeface.windows(h, w, wanted) == blazeface.windows(h, w, self.min_side)
        if (self.look if same else blazeface.look(self.grey, wanted)).best_score > blazeface.MIN_SCORE:
            return True
        if not self.crop_border:
            return False
        k = int(round(self.crop_border * min(h, w)))
        bordered = cv2.copyMakeBorder(self.grey, k, k, k, k, cv2.BORDER_CONSTANT, value=128)
        return blazeface.look(bordered).best_score > blazeface.MIN_SCORE


def detect_faces(grey: np.ndarray, options: DetectorOptions = DetectorOptions(),
                 glance: Glance | None = None, turned: bool = False) -> list[Box]:
    """Every face of the Haar cascade in an equalised grey image, input pixels, largest first.

    A face crop (an image that is little more than a face: another detector's output, a dataset
    of cropped faces) leaves the cascade no head around the face, and it finds the inner face, a
    fifth smaller and lower than on the uncropped image, or no face (the 102 neutral London faces
    cropped to their Haar box: the box 0.80 of its side, 8 missed; crops a tenth tighter: 87
    missed, most of the others a small false face inside the face). So where
    it finds no face, or one of at least FACE_CROP_SHARE of the shorter side, the search runs again
    on the image with a border of options.crop_border of its shorter side (its edge pixels
    replicated, as crop_padded fills a box that runs off the image), and its faces, which may run
    off the image, are taken where the first search found none or where its largest face is
    FACE_CROP_GROWTH times the first one's or more (benchmarks/bench_crops.py).

    With options.screens, where the first search finds nothing and the fallback detector's look
    at the image (glance, made here where not given) sees no face either, nothing more is searched.
    With options.verifies, the faces of the retry and of the bordered search (of every search
    where turned: the image is a turned copy of the input, the Recognizer's rotated search) are
    verified_faces.
    """
    min_side = smallest_face_px(grey, options)
    glance = glance or Glance(grey, options)  # no network run until something looks
    screen = glance if options.screens else None
    faces, retried, weak = _search(grey, options, min_side, screen=screen)
    if retried or turned:
        faces = verified_faces(grey, faces, options, every_size=turned, glance=glance)
    elif weak and options.verifies and options.turns_upright:
        # The first search's faces held by the fewest windows: where the input is turned, a face
        # found the wrong way up or inside a face on its side (WEAK_NEIGHBOURS).
        dropped = set(weak) - set(verified_faces(grey, weak, options, glance=glance))
        faces = [f for f in faces if f not in dropped]
    if not faces and screen is not None and screen.sees_no_face():
        return faces
    short = min(grey.shape[:2])
    if options.crop_border and (not faces or faces[0].w >= FACE_CROP_SHARE * short):
        k = int(round(options.crop_border * short))
        bordered = cv2.copyMakeBorder(grey, k, k, k, k, cv2.BORDER_REPLICATE)
        # On the first search's shrunk image (one shrunk for larger faces finds larger boxes
        # around any face: 729 of the 1,232 taiwanese ones moved); where a face was found, only
        # the windows of BORDERED_WINDOWS of it and more, and no finer retry.
        found, _, _ = _search(bordered, replace(options, retry=False) if faces else options, min_side,
                           int(BORDERED_WINDOWS * faces[0].w) if faces else 0)

        def replaces(found: list[Box]) -> bool:
            return bool(found) and (not faces or found[0].w >= FACE_CROP_GROWTH * faces[0].w)

        # Verified only where they would replace the first search's (verifying drops faces, never
        # adds): a crop with a margin finds its face again, and ~3 ms are saved. On the input,
        # which face_score pads with mid-grey: BlazeFace doesn't see the face of a tight crop in
        # the replicated border's streaks (frl_london cut a tenth inside the cascade's box: 0.0,
        # with mid-grey 0.78).
        if replaces(found):
            found = verified_faces(grey, [Box(b.x - k, b.y - k, b.w, b.h) for b in found], options, every_size=turned,
                                   glance=glance)
            if replaces(found):
                faces = found
    return faces


def _search(grey: np.ndarray, options: DetectorOptions, min_side: int, at_least: int = 0,
            screen: Glance | None = None) -> tuple[list[Box], bool, list[Box]]:
    """The cascade's faces of at least min_side pixels, on the image shrunk so that such a face is
    options.detection_min_px (then at finer steps on a larger copy where options.retry and none,
    unless the screen's look sees no face); at_least: on the same shrunk image, only the windows
    of at least so many pixels. With whether they are the retry's, and those of them with
    WEAK_NEIGHBOURS neighbours or fewer."""
    scale = 1.0
    if options.detection_min_px is not None and min_side > options.detection_min_px:
        scale = options.detection_min_px / min_side
    found = _run_cascade(grey, scale, options.scale_factor, options.min_neighbors,
                         max(24, int(round(max(min_side, at_least) * scale))))
    retried = not found and options.retry and scale < 1.0 and (screen is None or not screen.sees_no_face())
    if retried:
        scale = min(1.0, 2 * scale)
        found = _run_cascade(grey, scale, 1.1, options.min_neighbors, max(24, int(round(min_side * scale))))
    boxes = sorted((b for b, _ in found), key=lambda b: b.area, reverse=True)
    return boxes, retried, [b for b, n in found if n <= WEAK_NEIGHBOURS]


#: The cascade's first search's faces aren't verified (none of the 1,436 taiwanese and London
#: photos' is false), but those grouped from this many windows or fewer (minNeighbors 3 keeps 4
#: or more): in turned images the first search finds faces the wrong way up and inside faces on
#: their side, held by few windows (taiwanese turned by ±90 / ±135 / ±180 degrees: 24 / 16 / 13
#: of the 31 / 28 / 17 images with a first-search face there), a face upright by many (London's
#: 4-5 on 9 of its 204 photos, which pay the look, ~11 ms, with the same results; taiwanese's 5
#: on 1 of 612; bench_core's image 39; twenty-fifth session).
WEAK_NEIGHBOURS = 5
#: verified_faces leaves faces under this side alone: BlazeFace scores London faces placed small
#: in a 640x480 frame under its threshold (56 px: 27 of 181 the cascade found; 96 px: 3 of 188),
#: and textures as faces, where it sees them small (the screen's limit, SCREEN_MIN_FACE).
VERIFY_MIN_FACE = 80
#: A face under VERIFY_MIN_FACE px is dropped where the fallback detector sees a face of at least
#: this many times its side about its centre: the cascade's finer searches find false faces
#: inside a face they miss (taiwanese turned by ±90 degrees, 256 px images: boxes of 57-69 px
#: inside the face on its side, ~180 px, read as angry or disgusted; twenty-fifth session). The
#: fallback's box of a face the cascade finds is 0.8-1.2 of the cascade's side.
NESTED_GROWTH = 2.0


def verified_faces(grey: np.ndarray, faces: list[Box], options: DetectorOptions,
                   every_size: bool = False, glance: Glance | None = None) -> list[Box]:
    """The cascade's faces of an equalised grey image that the fallback detector finds too, where
    options.verifies: BlazeFace's face_score on a square about each face over its MIN_SCORE
    (emrec.blazeface; with options.upright its upright_score, the face the right way up), or
    the face under VERIFY_MIN_FACE px, unless every_size: kept unless the fallback's look at the
    whole image sees a face NESTED_GROWTH times its side or more about it (glance.encloses). One
    network run a face (four where it scores over MIN_SCORE and options.upright); one for all
    the small faces.

    every_size in a turned image (detect_faces): the rotated search looks only where the upright
    one found nothing, on four turned copies, and a false face dropped there is found again a
    little smaller by the bordered search (the cat of tests/fixtures_no_face turned by -20
    degrees: 80 px, then 78). Not upright: London's faces placed at 32 and 40 px in a VGA frame,
    which the bordered search finds, BlazeFace scores under its threshold (2 of 204 each)."""
    if not options.verifies or not faces:
        return faces
    from . import blazeface

    # With options.upright, a face must also be the right way up (upright_score): the cascade
    # finds faces in a turned face, the wrong way up, that BlazeFace sees a face in all the same.
    def score(f: Box) -> float:
        if _tells_the_way_up(options, f.w):
            return blazeface.upright_score(grey, (f.x, f.y, f.w), confirm=lambda d: cascade_sees_upright(grey, d))
        return blazeface.face_score(grey, (f.x, f.y, f.w))

    glance = glance or Glance(grey, options)

    def kept(f: Box) -> bool:
        if f.w < VERIFY_MIN_FACE and not every_size:
            return not glance.encloses(f)
        return score(f) > blazeface.MIN_SCORE

    return [f for f in faces if kept(f)]


def _tells_the_way_up(options: DetectorOptions, side: int) -> bool:
    """Whether a face of `side` px is looked at in quarter turns (options.upright): not under
    VERIFY_MIN_FACE px, where BlazeFace's looks score a face too unevenly to tell the way up, and
    its keypoints too unevenly to tell the roll (frl_london faces placed upright at 40-97 px in a
    VGA frame: turned looks up to 0.14 higher, or the face missed; a 49 px face's eye line at 31
    degrees). Such a face is taken as found."""
    return options.turns_upright and side >= VERIFY_MIN_FACE


#: cascade_sees_upright: the face is looked for at this many pixels (the cascade's window is 24),
#: by the cascade at its own default 10% scale steps and with this many neighbours, far more than
#: the search's 3: in a masked face turned the wrong way up the cascade finds false faces (of the
#: way-up decisions on frl_london's masked faces turned by 0-180 degrees, 22 went wrong at 3
#: neighbours, 6 at 8, 1 at 12, none at 16; unmasked faces lose none at any), within a quarter of
#: its side of the look's centre (twenty-fourth session; docs/bench_way_up.txt).
CONFIRM_FACE_PX = 48
CONFIRM_NEIGHBOURS = 16
CONFIRM_CENTRE = 0.25


def cascade_sees_upright(grey: np.ndarray, detection) -> bool:
    """Whether the Haar cascade finds the face of a BlazeFace detection (emrec.blazeface.Detection,
    input pixels) in the equalised grey image levelled by the detection's roll: the cascade,
    trained on upright faces, tells which of two readings of a face is the right way up where
    BlazeFace scores them alike (emrec.blazeface.upright's confirm). A square of twice the
    Haar box's side about its centre, shrunk so that the face is CONFIRM_FACE_PX, then turned."""
    from .blazeface import roll

    x, y, side = detection.haar_box()
    if side <= 0:
        return False
    scale = CONFIRM_FACE_PX / side
    reach = int(np.ceil(side * 2 ** 0.5))  # the square's corners, whatever the roll
    window = crop_padded(grey, Box(int(round(x + side / 2)) - reach, int(round(y + side / 2)) - reach, 2 * reach, 2 * reach))
    small = area_shrink(window, scale=scale)
    out = 2 * CONFIRM_FACE_PX
    centre = small.shape[1] / 2.0, small.shape[0] / 2.0
    m = cv2.getRotationMatrix2D(centre, roll(detection.keypoints), 1.0)
    m[:, 2] += (out / 2.0 - centre[0], out / 2.0 - centre[1])
    level = cv2.warpAffine(small, m, (out, out), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    found = _cascade().detectMultiScale(level, scaleFactor=1.1, minNeighbors=CONFIRM_NEIGHBOURS,
                                        minSize=(int(0.7 * CONFIRM_FACE_PX),) * 2,
                                        maxSize=(int(1.45 * CONFIRM_FACE_PX),) * 2)
    return any(abs(fx + fw / 2 - out / 2) <= CONFIRM_CENTRE * fw and abs(fy + fh / 2 - out / 2) <= CONFIRM_CENTRE * fh
               for fx, fy, fw, fh in (found if len(found) else []))


#: The fallback's faces turned by more than this many degrees are turned upright (Face.turns):
#: the Haar cascade finds faces tilted up to about 25 degrees (section 6.2.2), and every later
#: step was measured on such faces; the alignment levels what tilt is left.
TURN_MIN_DEGREES = 25.0


def fallback_faces(grey: np.ndarray, options: DetectorOptions = DetectorOptions(),
                   glance: Glance | None = None) -> list[Box]:
    """BlazeFace's faces as the Haar cascade's boxes (emrec.blazeface), input pixels, largest
    first; none smaller than the cascade would have searched (options.min_face_fraction).
    glance : the look at this image already taken, if any."""
    return [box for box, _ in fallback_found(grey, options, glance)]


def fallback_found(grey: np.ndarray, options: DetectorOptions = DetectorOptions(),
                   glance: Glance | None = None, beside: list[Box] = ()) -> list[tuple[Box, float]]:
    """fallback_faces, each with the degrees it is turned by (Face.turns): with options.upright
    and a face of VERIFY_MIN_FACE px or more, its roll where its detection seen the right way up
    (emrec.blazeface.upright) is turned by more than TURN_MIN_DEGREES, else 0; the box from that
    detection's keypoints. beside: leave out the faces that overlap one of these (the cascade's,
    with both_detectors) before looking at how they are turned (~8 ms a face)."""
    glance = glance or Glance(grey, options)
    found = []
    for i, d in enumerate(glance.detections):
        # Where it will be looked at turned, by the box it is looked at in (upright_box): a face on
        # its side whose keypoints are misread is not dropped for the small box they give.
        x, y, side = d.upright_box() if options.turns_upright else d.haar_box()
        if side < glance.min_side or any(_overlap(Box(x, y, side, side), f) for f in beside):
            continue
        turn = 0.0
        if _tells_the_way_up(options, side):
            from . import blazeface

            d = glance.upright(i)[0]
            roll = blazeface.roll(d.keypoints)
            turn = roll if abs(roll) > TURN_MIN_DEGREES else 0.0
        x, y, side = d.haar_box()
        if side >= glance.min_side:
            found.append((Box(x, y, side, side), turn))
    return sorted(found, key=lambda bt: bt[0].area, reverse=True)


#: find_faces's searches: the cascade then the fallback where DetectorOptions.fallback is on, or one of them.
SEARCHES = ("both", "cascade", "fallback")


def find_faces(grey: np.ndarray, options: DetectorOptions = DetectorOptions(), search: str = "both",
               glance: Glance | None = None, turned: bool = False
               ) -> tuple[list[Box], tuple[str, ...], tuple[float, ...]]:
    """The faces of an equalised grey image, largest first, the detector of each ("haar" or
    "blazeface", Face.detectors) and the degrees each is turned by (Face.turns: the cascade's
    faces 0). search "both": the cascade, then where it finds none and
    options.fallback is on, the fallback; "cascade": no fallback where the cascade finds none
    (the Recognizer's rotated search tries the cascade at every tilt before the fallback);
    "fallback": the fallback alone. With options.both_detectors, where the cascade finds faces
    the fallback's others are added (the faces whose boxes overlap none of the cascade's).
    glance : the fallback detector's look at this image (Glance), where one is kept across searches
    (the Recognizer's); made here where needed otherwise. turned : as detect_faces's."""
    if search not in SEARCHES:
        raise ValueError(f"search must be one of {', '.join(SEARCHES)}, not {search!r}")
    glance = glance or Glance(grey, options)  # no network run until something looks
    if search != "fallback":
        faces = detect_faces(grey, options, glance, turned)
        if faces and options.both_detectors:
            # Checked again on the final box: a face turned upright has its box from the turned look.
            others = [(b, "blazeface", t) for b, t in fallback_found(grey, options, glance, beside=faces)
                      if not any(_overlap(b, f) for f in faces)]
            found = sorted([(f, "haar", 0.0) for f in faces] + others, key=lambda fdt: fdt[0].area, reverse=True)
            return [f for f, _, _ in found], tuple(d for _, d, _ in found), tuple(t for _, _, t in found)
        if faces or search == "cascade" or not options.fallback:
            return faces, ("haar",) * len(faces), (0.0,) * len(faces)
    found = fallback_found(grey, options, glance)
    return [b for b, _ in found], ("blazeface",) * len(found), tuple(t for _, t in found)


def _overlap(a: Box, b: Box) -> bool:
    """The two boxes are one face: either's centre lies inside the other."""
    def inside(p: Box, q: Box) -> bool:
        cx, cy = p.x + p.w / 2, p.y + p.h / 2
        return q.x <= cx <= q.x + q.w and q.y <= cy <= q.y + q.h
    return inside(a, b) or inside(b, a)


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


def crop_padded(image: np.ndarray, box: Box, fill: int | None = None) -> np.ndarray:
    """The box's pixels; parts outside the image are filled by replicating the border, or with
    the grey level `fill` where given (all of the box where it misses the image).

    Cropped portraits (taiwanese, passport photos) end at the chin: padding keeps the face's
    proportions the same as in a wider photo, where clipping would stretch it.
    """
    h, w = image.shape[:2]
    x0, y0, x1, y1 = box.x, box.y, box.x + box.w, box.y + box.h
    if fill is not None and (x1 <= 0 or y1 <= 0 or x0 >= w or y0 >= h):
        return np.full((box.h, box.w, *image.shape[2:]), fill, image.dtype)
    pad = (max(0, -y0), max(0, y1 - h), max(0, -x0), max(0, x1 - w))
    crop = image[max(0, y0) : min(h, y1), max(0, x0) : min(w, x1)]
    if any(pad):
        crop = (cv2.copyMakeBorder(crop, *pad, cv2.BORDER_REPLICATE) if fill is None
                else cv2.copyMakeBorder(crop, *pad, cv2.BORDER_CONSTANT, value=fill))
    return crop


def check_normalisable(box: Box) -> None:
    """StepError (normalisation) where the box is too small for the 270x300 normalisation."""
    if min(box.w, box.h) < MIN_FACE_SIZE:
        raise StepError(
            STEP_NORMALISATION,
            f"face of {box.w}x{box.h} px is too small for the {FACE_WIDTH}x{FACE_HEIGHT} normalisation "
            f"(at least {MIN_FACE_SIZE} px needed)",
        )


def normalise(grey: np.ndarray, box: Box) -> np.ndarray:
    """The face resized to 270x300 with OpenCV's scaling function (section 5.2.1)."""
    check_normalisable(box)
    crop = crop_padded(grey, box)
    if crop.shape[1] > FACE_WIDTH:
        return area_shrink(crop, (FACE_WIDTH, FACE_HEIGHT))
    return cv2.resize(crop, (FACE_WIDTH, FACE_HEIGHT), interpolation=cv2.INTER_LINEAR)


def acquire_face(
    image_bgr: np.ndarray,
    options: DetectorOptions = DetectorOptions(),
    rotation: float = 0.0,
    centre: tuple[float, float] | None = None,
    box: Box | None = None,
    greys: tuple[np.ndarray, np.ndarray] | None = None,
    detected: tuple[Box, ...] | None = None,
    found_by: str = "given",
    search: str = "both",
    glance: Glance | None = None,
) -> Face:
    """Detect the closest face and normalise it: the whole of section 5.2.1 but the regions.

    rotation : rotate the image by this many degrees (counter-clockwise on screen) about `centre`
        (default: the image centre) before detection, to level a tilted face's eyes (section 7.3).
    box : the face's box in the (rotated) frame, known already: no detection is run. Rotating
        about the face's centre leaves that centre, and so the box, where it was.
    greys : the input's grey and equalised grey images, where already made (a second pass).
    detected : Face.detected where known already (a second pass keeps the first pass's).
    found_by : the detector of a given box (Face.detectors; a second pass keeps the first pass's).
    search : which detectors look for the face (find_faces).
    glance : the fallback detector's look at the upright input's equalised grey (Glance), kept
        across searches of it; not for a rotated search, whose frame is another image.

    The 270x300 face (Face.grey) and, where turned, the frame are made on first use; a face too
    small for the normalisation raises here all the same.
    """
    greys = input_greys(image_bgr) if greys is None else greys
    raw, grey = greys
    frame_to_input = None
    frame: np.ndarray | Callable[[], np.ndarray] = raw
    face_grey: Callable[[], np.ndarray] | None = None
    if rotation:
        h, w = raw.shape
        c = centre or (w / 2.0, h / 2.0)
        to_frame = cv2.getRotationMatrix2D((float(c[0]), float(c[1])), float(rotation), 1.0)
        size = (w, h)
        if box is not None:
            # Only the face's surroundings are needed: warp a square about the centre rather than
            # the whole image (a few times faster on a photo). 1.7 box sides hold the chin-extended
            # box at any rotation (its corners lie within 0.8 sides of the centre).
            side = int(1.7 * max(box.w, box.h))
            ox, oy = c[0] - side / 2.0, c[1] - side / 2.0
            to_frame[:, 2] -= (ox, oy)
            box = Box(int(round(box.x - ox)), int(round(box.y - oy)), box.w, box.h)
            size = (side, side)
            frame = _warp_later(raw, to_frame, size)
            # The equalised grey is needed only under the extended box, the part normalise
            # crops: warped there alone (a third of the square), the same pixels.
            eb = extend_to_chin(box)
            face_grey = _warp_face_later(grey, to_frame, eb)
        else:
            # The frame is read only where the face is found (and then by the landmark backend).
            frame = _warp_later(raw, to_frame, size)
            grey = cv2.warpAffine(grey, to_frame, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        frame_to_input = cv2.invertAffineTransform(to_frame)
    if box is None:
        if rotation and glance is not None:
            raise ValueError("a glance is of the upright input: a rotated search takes its own")
        faces, detectors, turns = find_faces(grey, options, search, glance, turned=bool(rotation))
        box = closest_face(faces)
    else:
        faces, detectors, turns = [box], (found_by,), ()
    extended = extend_to_chin(box)
    check_normalisable(extended)
    if face_grey is None:
        def face_grey(grey=grey, extended=extended):
            return normalise(grey, extended)
    if detected is None:
        detected = tuple(_input_box(frame_to_input, f) for f in faces)
    return Face(box=box, extended_box=extended, faces=tuple(faces), grey=face_grey, frame=frame,
                rotation=float(rotation), frame_to_input=frame_to_input, detected=tuple(detected),
                detectors=tuple(detectors), turns=tuple(turns) if any(turns) else (), input_greys=greys)


def _warp_later(image: np.ndarray, to_frame: np.ndarray, size: tuple[int, int]) -> Callable[[], np.ndarray]:
    return lambda: cv2.warpAffine(image, to_frame, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def _warp_face_later(grey: np.ndarray, to_frame: np.ndarray, extended: Box) -> Callable[[], np.ndarray]:
    """normalise(warp(grey), extended) from a warp of the extended box's pixels only: the frame
    shifted so that the box starts at (0, 0)."""
    def face_grey() -> np.ndarray:
        m = to_frame.copy()
        m[:, 2] -= (extended.x, extended.y)
        part = cv2.warpAffine(grey, m, (extended.w, extended.h), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REPLICATE)
        return normalise(part, Box(0, 0, extended.w, extended.h))
    return face_grey
