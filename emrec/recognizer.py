"""The facade every interface shares: Recognizer.recognize(image) -> Result, Recognizer.train(dataset).

The stages of Figure 5.1, in order: acquisition -> regions -> contours -> points -> parameters ->
AU recognition (two SVMs per parameter type) -> emotion interpretation (third SVM).
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np

from . import expression_cnn, facs
from .acquisition import (TURN_MIN_DEGREES, Box, DetectorOptions, Face, Glance, acquire_face, extend_to_chin,
                          fallback_found, input_greys)
from .classifier import TrainedSVM, train_svm
from .constants import EMOTION_STAGES, FIXED_PARAMETERS, POINT_BACKENDS
from .contours import ContourResult, EdgeOptions, detect_contours
from .datasets import Dataset, Sample, group_labels
from .errors import STEP_CLASSIFICATION, STEP_FACE_DETECTION, DatasetError, EmrecError, ModelError, StepError
from .evaluation import FAILED, Calibration, Evaluation, calibration, evaluate
from .imageio import ImageInput, load
from .landmarks import detect_landmarks, landmark_points, landmark_points_from
from .model import EmrecModel
from .canonical import SHAPE_FREE_BORDER, TemplateWarp, canonical_face, remember_warp
from . import confidence as stage_confidence
from . import emotion as emotion_stages
from . import regional
from .parameters import PARAMETER_TYPES, ROIS, Parameters, extract_parameters
from .points import POINT_IDS, FeaturePoints, contour_points

log = logging.getLogger("emrec")

#: The backend of the shipped default model: the better measured one (README, "Shipped models").
#: Both backends' models ship, trained on all of the taiwanese set.
DEFAULT_POINTS = "landmarks"


#: Tilts below this are left alone by the rotation alignment (a second pass costs a detection).
ALIGN_MIN_DEGREES = 3.0
#: Rotations tried, with alignment on, where no face is found upright.
SEARCH_ROTATIONS = (-20.0, 20.0, -40.0, 40.0)
#: The largest tilt the rotated search finds a face at: its largest rotation, and the cascade's
#: ~25 degrees about it (section 6.2.2).
ROTATED_SEARCH_REACH = max(abs(r) for r in SEARCH_ROTATIONS) + TURN_MIN_DEGREES
#: A face the cascade finds where the fallback found one turned (Recognizer._upright) is the same
#: face where their sides differ by less than this factor: the cascade's 1.2 scale steps, and the
#: fallback's box from keypoints within 6% of the cascade's (emrec.blazeface.SIDE_PER_EYES).
UPRIGHT_SIDE_RATIO = 1.3


def default_model_path(points: str | None = None) -> Path:
    """The shipped model: the best measured one, or the one of a given points backend."""
    name = f"model_{points or DEFAULT_POINTS}.json"
    return Path(str(resources.files("emrec") / "data" / name))


def sample_image_path() -> Path:
    """The shipped sample image (Face Research Lab London Set, CC BY 4.0)."""
    return Path(str(resources.files("emrec") / "data" / "sample_london_happy.jpg"))


@dataclass(frozen=True)
class Analysis:
    """Every intermediate result of one face, from the input image to the parameters."""

    image: np.ndarray
    face: Face
    contours: ContourResult
    points: FeaturePoints
    parameters: Parameters
    timings: dict[str, float]  # milliseconds per stage
    #: The face acquisition as the detector left it, before the alignment: every face's box in
    #: its frame (detection.faces, largest first), for recognising the other faces.
    detection: Face | None = field(default=None, repr=False, compare=False)
    landmarks: np.ndarray | None = None  # the landmark backend's 68 points, input pixels


@dataclass(frozen=True)
class Classification:
    """What the SVMs made of one face's parameters, per parameter type."""

    au_codes: dict[str, dict[str, int]]  # {type: {roi: code}}, and "regional" (emrec.regional) where the model has it
    emotions: dict[str, str]  # {type or stage: emotion}: "distances", "angles" (the thesis's stage), "fusion", "single"
    # {type: {"roi1"|"roi2"|"emotion": {class: score}}, stage: {"emotion": {...}}, "regional": {"roi1"|"roi2": {...}}}
    scores: dict[str, dict[str, dict]]
    emotion: str = ""  # the answer of the selected emotion stage
    #: {stage: {emotion: probability}} of the stages whose scores the model can turn into
    #: probabilities ("single" where it was trained with its confidence, "fusion"; emrec.confidence).
    probabilities: dict[str, dict[str, float]] = field(default_factory=dict)
    #: {roi: {code: probability}} of the regional AU stage's codes, where the model has its confidence
    au_probabilities: dict[str, dict[str, float]] = field(default_factory=dict)


#: The fields of a face's recognition, in a Result and in each of its faces (and their JSON order).
FACE_FIELDS = ("emotion", "confidence", "probabilities", "emotions", "emotion_by_angles", "au_codes", "au_probabilities",
               "face", "points", "points_face", "wrinkles", "distances", "angles", "scores")


@dataclass(frozen=True)
class FaceResult:
    """The recognition of one face of an image: the fields of Result, for this face.

    error : None, or the StepError (as a dict: step, reason, file) that stopped this face, e.g.
        a face too small for the normalisation or without a mouth; its other fields but face
        are None then. face is known in every case (where the detector found it).
    """

    face: dict
    points: dict[str, list[float]] | None = None
    points_face: dict[str, list[float]] | None = None
    wrinkles: dict[str, int] | None = None
    distances: dict[str, float] | None = None
    angles: dict[str, float] | None = None
    au_codes: dict[str, dict[str, int]] | None = None
    emotion: str | None = None
    emotions: dict[str, str] | None = None
    emotion_by_angles: str | None = None
    scores: dict[str, dict[str, dict]] | None = None
    error: dict | None = None
    probabilities: dict[str, float] | None = None
    confidence: float | None = None
    au_probabilities: dict[str, dict[str, float]] | None = None

    @property
    def ok(self) -> bool:
        return self.error is None

    @property
    def aus(self) -> dict[str, dict[str, list[int]]] | None:
        """au_codes as AU numbers: {"distances": {"roi1": [1, 2, 5], ...}, ...}; None where the face failed."""
        return None if self.au_codes is None else _aus(self.au_codes)

    @property
    def au_confidence(self) -> dict[str, float] | None:
        """{roi: probability} of each ROI's regional code (au_codes["regional"]); None without."""
        return _au_confidence(self.au_codes, self.au_probabilities)

    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in FACE_FIELDS}
        d["aus"] = self.aus
        d["error"] = self.error
        return d


def _au_confidence(au_codes: dict | None, au_probabilities: dict | None) -> dict[str, float] | None:
    if not au_probabilities:
        return None
    return {roi: p[str(au_codes["regional"][roi])] for roi, p in au_probabilities.items()}


def _aus(au_codes: dict[str, dict[str, int]]) -> dict[str, dict[str, list[int]]]:
    return {kind: {roi: list(facs.code_aus(code)) for roi, code in codes.items()} for kind, codes in au_codes.items()}


@dataclass(frozen=True)
class Result:
    """The recognition of one image. JSON via to_dict() / to_json().

    The top-level fields are the closest face's (Algorithm 2: the largest), the thesis's one
    face per image. emotion is the answer of the model's emotion stage (emotion_stage): for the
    thesis's stage the emotion by distance parameters, the one the thesis publishes (appendix
    E.2); emotion_by_angles the angle parameters' answer; emotions every stage's answer the model
    gives ("distances", "angles", "fusion", "single", see emrec.emotion); au_codes the thesis's ROI
    SVMs' AU codes per parameter type and, where the model has it, the regional stage's
    ("regional", emrec.regional), "aus" in JSON the same as AU numbers. Points are in input-image
    pixels, keyed by MPEG-4 id; points_face in the 270x300 normalised face. face: "box" and
    "extended_box" are input-pixel boxes [x, y, w, h] (around the rotated box where the face was
    aligned), "rotation" the degrees it was turned by, "corners" the extended box's corners in
    the input.

    probabilities : {emotion: probability} of the model's emotion stage, for the faces of persons
        it was not trained on (the single stage's scores at the temperature fitted on held-out
        persons in training; the fusion stage's own; emrec.confidence); confidence the probability of
        emotion. None for the thesis's stage (its third SVM's scores are votes on an AU vector)
        and for the single stage of models trained before this emrec fitted the temperature.
        au_probabilities : {roi: {code: probability}} of the regional stage's AU codes (its
        au_codes["regional"] is each ROI's most probable), fitted as the single stage's; None
        where the model has no such stage or temperature. au_confidence: each ROI's code's own.
    faces : every face recognised, a FaceResult each, largest (closest) first; faces[0] is the
        closest face, the same as the top-level fields. A face after the first whose step failed
        is there with its error, never raised (the closest face's failure is raised, as before).
        In JSON a list of dicts with the top-level keys of a face plus "error" (null on success).
        (It used to be the list of boxes only; a face's box is now faces[i]["face"]["box"].)
    image : the input as recognised, 8-bit BGR (the file decoded once: a caller that shows or
        annotates it needs no second read); not in JSON.
    faces_found : how many faces the detector found (more than len(faces) where recognize was
        given max_faces).
    detectors : the detector of each face found, largest first (Face.detectors: "haar", or
        "blazeface" for a face only the fallback found), recognised or not; not in JSON (each
        face of faces has its own face["detector"]).
    timings_ms : the image's, every face's stages summed into the same stages.
    """

    source: str | None
    face: dict
    faces: list[FaceResult]
    points: dict[str, list[float]]
    points_face: dict[str, list[float]]
    wrinkles: dict[str, int]
    distances: dict[str, float]
    angles: dict[str, float]
    au_codes: dict[str, dict[str, int]]
    emotion: str
    emotion_by_angles: str
    scores: dict[str, dict[str, dict]]
    timings_ms: dict[str, float]
    faces_found: int = 1
    emotion_stage: str = "thesis"
    emotions: dict[str, str] = field(default_factory=dict)
    probabilities: dict[str, float] | None = None
    confidence: float | None = None
    au_probabilities: dict[str, dict[str, float]] | None = None
    steps: dict[str, np.ndarray] | None = field(default=None, repr=False, compare=False)
    image: np.ndarray | None = field(default=None, repr=False, compare=False)
    detectors: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        d = {"source": self.source, "emotion_stage": self.emotion_stage, **{k: getattr(self, k) for k in FACE_FIELDS}}
        d["faces"] = [f.to_dict() for f in self.faces]
        d["faces_found"] = self.faces_found
        d["timings_ms"] = self.timings_ms
        d["aus"] = self.aus
        return d

    @property
    def aus(self) -> dict[str, dict[str, list[int]]]:
        """au_codes as AU numbers: {"distances": {"roi1": [1, 2, 5], ...}, "regional": {...}}."""
        return _aus(self.au_codes)

    @property
    def au_confidence(self) -> dict[str, float] | None:
        """{roi: probability} of each ROI's regional code (au_codes["regional"]); None without."""
        return _au_confidence(self.au_codes, self.au_probabilities)

    def to_json(self, **kwargs) -> str:
        return json.dumps(self.to_dict(), **kwargs)


@dataclass(frozen=True)
class TrainingReport:
    n_images: int
    n_failed: int
    failures: list[dict]
    unlabelled: list[dict]
    svms: dict[str, dict]
    seconds: float


@dataclass(frozen=True)
class EvaluationReport:
    """Evaluation of a model on a labelled set: one Evaluation per parameter type ("distances",
    "angles") and per emotion stage beyond the thesis the model has ("fusion", "single"), plus the ROI SVMs'
    AU accuracy (section "SVM Classification")."""

    evaluations: dict[str, Evaluation]
    roi_accuracy: dict[str, dict[str, float]]
    failures: list[dict]
    unlabelled: list[dict]
    seconds: float
    n_images: int
    #: {stage or regional SVM ("roi1_regional"): Calibration} of the answers that gave
    #: probabilities (emrec.evaluation.calibration; the regional codes against the emotion's, Table 5.3)
    calibrations: dict[str, Calibration] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "n_images": self.n_images, "seconds": self.seconds,
            "accuracy": {k: e.accuracy for k, e in self.evaluations.items()},
            "roi_accuracy": self.roi_accuracy,
            "calibration": {k: c.to_dict() for k, c in self.calibrations.items()},
            "evaluations": {k: e.to_dict() for k, e in self.evaluations.items()},
            "failures": self.failures, "unlabelled": self.unlabelled,
        }


def _per_class(classes, values) -> dict[str, float]:
    """{class label: value} of an SVM's scores or probabilities, to 4 decimals (Result.scores)."""
    return {str(c): round(float(v), 4) for c, v in zip(classes, values)}


def _ms(t0: float) -> float:
    return round((time.perf_counter() - t0) * 1000.0, 3)


def _add_timings(total: dict[str, float], part: dict[str, float]) -> None:
    """Add a face's stage times to the image's (the stages of every face, summed)."""
    for stage, ms in part.items():
        total[stage] = round(total.get(stage, 0.0) + ms, 3)


def _face_dict(face: Face, box: Box | None = None) -> dict:
    """Result.face of a box of face's frame (default: the face's own box), in input pixels."""
    extended = face.extended_box if box is None else extend_to_chin(box)
    box = box or face.box
    return {"box": face.input_box(box).to_list(), "extended_box": face.input_box(extended).to_list(),
            "rotation": round(face.rotation, 2), "detector": face.detector_of(box),
            "corners": [[round(float(x), 1), round(float(y), 1)] for x, y in face.box_corners(extended)]}


class Recognizer:
    """The emotion recognition system of the thesis.

    Parameters
    ----------
    model : "default", None, a path or an EmrecModel
        "default" loads the model shipped inside the package; None starts untrained (train() first).
    detector : DetectorOptions of the Haar face detection.
    edges : EdgeOptions of the Canny step.
    adaptive_lines : place the brow/eye and nose/mouth division lines at this face's gaps
        (False: the thesis's fixed half-zone lines).
    emotion_stage : "thesis", "fusion" or "single" (emrec.emotion): whose answer is Result.emotion;
        default the model's choice (its metadata "emotion_stage"; "thesis" for older models).
    """

    def __init__(
        self,
        model: str | os.PathLike | EmrecModel | None = "default",
        *,
        points: str | None = None,
        align: bool | None = None,
        detector: DetectorOptions = DetectorOptions(),
        edges: EdgeOptions = EdgeOptions(),
        adaptive_lines: bool = True,
        emotion_stage: str | None = None,
    ):
        if emotion_stage is not None and emotion_stage not in EMOTION_STAGES:
            raise ValueError(f"emotion_stage must be one of {', '.join(EMOTION_STAGES)}, not {emotion_stage!r}")
        if points is not None and points not in POINT_BACKENDS:
            raise ValueError(f"points must be one of {', '.join(POINT_BACKENDS)}, not {points!r}")
        self._emotion_cache: dict[tuple[int, int], tuple[str, dict]] = {}
        #: The file the model was loaded from (None for a model given as an object, or none).
        self.model_path: Path | None = None
        if isinstance(model, EmrecModel) or model is None:
            self.model = model
        elif isinstance(model, str) and model == "default":
            path = default_model_path(points)
            if not path.exists():
                raise ModelError(f"the default model {path} is missing from this installation; train one with 'emrec train'")
            self.model, self.model_path = EmrecModel.load(path), path
        else:
            self.model, self.model_path = EmrecModel.load(model), Path(model).resolve()
        trained = self.model.metadata if self.model is not None else {}
        if points is not None and trained.get("points", points) != points:
            raise ModelError(f"the model was trained on {trained['points']} points; it can't classify {points} points")
        self.points = points or trained.get("points", "contour")
        self.align = bool(trained.get("align", False)) if align is None else align
        self._stage = emotion_stage
        if emotion_stage not in (None, "thesis") and self.model is not None and emotion_stage not in self.model.svms:
            raise ModelError(f"the model has no {emotion_stage!r} emotion stage; train one with this emrec")
        unknown = set(trained.get("single_features") or ()) - set(emotion_stages.BLOCK_WEIGHTS)
        if unknown:
            raise ModelError(f"the model's single-phase stage reads features this emrec doesn't make: {', '.join(sorted(unknown))}")
        self.detector = detector
        self.edges = edges
        self.adaptive_lines = adaptive_lines

    def warm_up(self) -> "Recognizer":
        """Load now what the first image would load (dlib's 68-point model, ~0.4 s; the cascade;
        scikit-learn's first-call imports) by recognising the shipped sample once, so that the
        first image's timings_ms are an image's, not the start-up's. dlib's model is loaded once
        per process, the cascade once per thread (acquisition._cascade): warm up in the thread
        that recognises. Returns self."""
        if self.model is None:
            return self
        try:
            self.recognize(sample_image_path(), max_faces=1)
        except StepError as exc:  # a model that fails on the sample still serves other images
            log.debug("warm-up on the sample: %s", exc)
        return self

    # --- feature extraction (sections 5.2.1, 5.2.2) ---------------------------------------------

    def analyse(self, image: ImageInput, *, canonical: bool | None = None) -> Analysis:
        """Run the pipeline up to the parameters, on the closest face (Algorithm 2).

        canonical : make the canonical face of the single-phase stage (Parameters.canonical);
            None: where the model has that stage, or there is no model yet.
        Raises StepError naming the step (and file).
        """
        source = a_source(image)
        try:
            timings: dict[str, float] = {}
            t = time.perf_counter()
            img, source = load(image)
            timings["read"] = _ms(t)
            face, contours, points, landmarks, detection = self._locate_or_search(img, timings)
            parameters = self._parameters(face, points, contours, landmarks, timings, canonical)
            log.debug("%s: face %s (%d found), wrinkles ROI1 %d, ROI2 %d", source or "image", face.box.to_list(),
                      len(detection.faces), contours.wrinkles["roi1"], contours.wrinkles["roi2"])
        except StepError as exc:
            raise exc.with_source(source) if source and not exc.source else exc
        return Analysis(img, face, contours, points, parameters, timings, detection, landmarks)

    def _analyse_other(self, first: Analysis, box: Box) -> Analysis:
        """The pipeline up to the parameters on another face of the image `first` analysed: `box`,
        one of first.detection.faces (frame pixels). No detection is run again; a face of a
        rotated frame (the search of _locate_or_search) is turned as that frame was.
        Raises StepError (without the file).
        """
        timings: dict[str, float] = {}
        t = time.perf_counter()
        detection = first.detection
        face = self._upright(first.image, detection, box)
        timings["face_acquisition"] = _ms(t)
        face, contours, points, landmarks = self._features(first.image, face, timings)
        parameters = self._parameters(face, points, contours, landmarks, timings)
        return Analysis(first.image, face, contours, points, parameters, timings, detection, landmarks)

    def _parameters(self, face: Face, points: FeaturePoints, contours: ContourResult, landmarks: np.ndarray | None,
                    timings: dict, canonical: bool | None = None) -> Parameters:
        """The parameters of Table 5.2 / equation 5.2, with the canonical face of the single-phase
        stage: warped from the raw grey input, where the anchors are measured (no second
        resampling of the 270x300 face). canonical None: made unless the model lacks that stage
        (its ~1.3 ms would be lost); a training that wants it asks for it (train)."""
        t = time.perf_counter()
        parameters = extract_parameters(points, contours.wrinkles)
        asked = canonical is True
        if canonical is None:
            canonical = self.model is None or "single" in self.model.svms
        if canonical:
            made = canonical_face(face.input_greys[0], face.to_input(points.as_array()), landmarks)
            # The expression CNN's crop (~0.26 ms) where a training asks for the canonical face or
            # the model reads the CNN's block (models before it don't).
            if asked or self._reads_cnn:
                crop = expression_cnn.face_crop(face.input_greys[0], face.box_corners(face.box))
                made = replace(made, expression_crop=crop)
            parameters = replace(parameters, canonical=made)
        timings["parameters"] = _ms(t)
        return parameters

    def _locate_or_search(self, img: np.ndarray, timings: dict):
        """_locate; with alignment on, where no face is found upright, also at the SEARCH_ROTATIONS
        (the Haar cascade finds faces tilted up to about 25 degrees, section 6.2.2)."""
        # Grey and equalised once for every rotation tried (each warps these, acquire_face).
        t = time.perf_counter()
        greys = input_greys(img)
        timings["face_acquisition"] = _ms(t)
        # The fallback detector (DetectorOptions.fallback) comes after the cascade's every tilt:
        # the contour step levels a tilted face by its contour eyes, which a tilted face's
        # contours place badly (bench_rotation: at 25 degrees the fallback first found 83% of
        # the faces with a point error of 0.24, the rotated cascade 92% with 0.12).
        search = "cascade" if self.align and self.detector.fallback else "both"
        glance = Glance(greys[1], self.detector)  # the fallback's look at the upright input, where one is taken
        try:
            return self._locate(img, timings, greys=greys, search=search, glance=glance)
        except StepError as exc:
            if not self.align or exc.step != STEP_FACE_DETECTION:
                raise
            # The fallback detector sees faces at any tilt (frl_london and taiwanese faces turned
            # by up to 90 degrees: all at a score of 0.59 or more, its threshold 0.5): where its
            # look at the upright input found none, no tilt is searched (DetectorOptions.screen);
            # where it saw one, every tilt is searched as without the screen.
            if self.detector.screens and glance.sees_no_face():
                raise
            # Faces the fallback sees turned further than the rotated search reaches (on their
            # side, upside down) are turned upright at once (_upright): the turned searches would
            # find none of them, and take several times a face's time to say so.
            if self.detector.turns_upright:
                seen = fallback_found(greys[1], self.detector, glance)
                if seen and all(abs(turn) > ROTATED_SEARCH_REACH for _, turn in seen):
                    return self._locate(img, timings, greys=greys, search="fallback", glance=glance)
            unscreened = replace(self.detector, screen=False)
            for rotation in SEARCH_ROTATIONS:
                try:
                    return self._locate(img, timings, rotation=rotation, greys=greys, search=search, detector=unscreened)
                except StepError as again:
                    if again.step != STEP_FACE_DETECTION:
                        raise
            if search == "both":
                raise
            return self._locate(img, timings, greys=greys, search="fallback", glance=glance)

    def _locate(self, img: np.ndarray, timings: dict, rotation: float = 0.0,
                greys: tuple[np.ndarray, np.ndarray] | None = None, search: str = "both",
                glance: Glance | None = None, detector: DetectorOptions | None = None):
        """Face acquisition (with `detector`, default the Recognizer's), then _features: (face,
        contours, points, landmarks or None, the detection's Face). A face the fallback detector
        found turned (Face.turns: on its side, upside down) is normalised from the input turned
        upright about it."""
        t = time.perf_counter()
        try:
            detection = acquire_face(img, detector or self.detector, rotation=rotation, greys=greys, search=search,
                                     glance=glance)
            face = self._upright(img, detection, detection.box) if detection.turn_of(detection.box) else detection
        finally:  # a rotation of the search that finds no face is acquisition time too
            timings["face_acquisition"] = timings.get("face_acquisition", 0.0) + _ms(t)
        return (*self._features(img, face, timings), detection)

    def _features(self, img: np.ndarray, face: Face, timings: dict):
        """Contours and the feature points of the selected backend on an acquired face, with the
        rotation alignment (section 7.3) when it is on: (face, contours, points, the 68 landmarks
        in input pixels or None).

        Alignment: the eye line of the first points gives the tilt; the input is rotated about the
        face's centre by it (the box stays where it was, so no second detection) and the face
        normalised again. Landmarks are rotated with the face instead of being searched again;
        the contour step runs on the aligned face. A second contour pass that fails (its first
        eye line was wrong) keeps the first pass.
        """
        if self.points == "landmarks":
            t = time.perf_counter()
            frame = face.frame  # made on first use where turned (acquire_face): timed as the acquisition's
            timings["face_acquisition"] += _ms(t)
            t = time.perf_counter()
            marks = face.to_input(face.to_face(detect_landmarks(frame, face.box)))
            timings["feature_points"] = _ms(t)
            if self.align:
                t = time.perf_counter()
                face = self._aligned(img, face, marks[36:42].mean(axis=0), marks[42:48].mean(axis=0)) or face
                timings["face_acquisition"] += _ms(t)
            t = time.perf_counter()
            points = landmark_points_from(face, face.to_face(face.input_to_frame(marks)))
            timings["feature_points"] += _ms(t)
            t = time.perf_counter()
            face.grey  # noqa: B018  the 270x300 face, made on first use (acquire_face): timed as the acquisition's
            timings["face_acquisition"] += _ms(t)
            t = time.perf_counter()
            # The contour step runs for both backends: its wrinkle zones give the wrinkle states.
            contours = self._contour_step(face.grey)
            timings["contours"] = _ms(t)
            return face, contours, points, marks
        t = time.perf_counter()
        face.grey  # noqa: B018  the 270x300 face, made on first use (acquire_face): timed as the acquisition's
        timings["face_acquisition"] += _ms(t)
        t = time.perf_counter()
        contours = self._contour_step(face.grey)
        timings["contours"] = _ms(t)
        t = time.perf_counter()
        points = contour_points(contours)
        timings["feature_points"] = _ms(t)
        if self.align:
            eyes = face.to_input(np.vstack([(points["3.12"] + points["3.8"]) / 2, (points["3.11"] + points["3.7"]) / 2]))
            aligned = self._aligned(img, face, *eyes)
            if aligned is not None:
                t = time.perf_counter()
                aligned.grey  # noqa: B018  (as above)
                timings["face_acquisition"] += _ms(t)
                try:
                    t = time.perf_counter()
                    aligned_contours = self._contour_step(aligned.grey)
                    aligned_points = contour_points(aligned_contours)
                    face, contours, points = aligned, aligned_contours, aligned_points
                except StepError as exc:
                    log.debug("alignment kept the unaligned face: %s", exc)
                finally:
                    timings["contours"] += _ms(t)
        return face, contours, points, None

    def _contour_step(self, face_grey: np.ndarray) -> ContourResult:
        """Section 5.2.2's contour step on a 270x300 face. The landmark backend's stops at the
        wrinkle states: its components, lip check and further ROI2 passes would only serve contour
        points, which it doesn't use (~1.5 ms a face; detect_contours)."""
        return detect_contours(face_grey, options=self.edges, adaptive=self.adaptive_lines,
                               components=self.points != "landmarks")

    def _aligned(self, img: np.ndarray, face: Face, right_eye: np.ndarray, left_eye: np.ndarray) -> Face | None:
        """The face normalised again with its eyes (input pixels) level, or None if it is level."""
        d = np.asarray(left_eye, float) - np.asarray(right_eye, float)
        angle = float(np.degrees(np.arctan2(d[1], d[0])))
        if abs(angle) < ALIGN_MIN_DEGREES:
            return None
        # detected passed on rather than by dataclasses.replace, which would make the deferred
        # fields of the Face (its frame, which nothing reads here; acquire_face).
        return self._acquire_turned(img, face, face.box, angle, detected=face.detected)

    def _upright(self, img: np.ndarray, detection: Face, box: Box) -> Face:
        """The face of `box`, one of detection.faces, normalised as found (_acquire_turned), and
        where the fallback detector found it turned (Face.turns), from the input turned upright
        about it: there the Haar cascade searches again, and its face is taken where it is the
        same face (its box holds the fallback box's centre and is within UPRIGHT_SIDE_RATIO of
        its side), the box every later step was measured on; else the fallback's box."""
        turn = detection.turn_of(box)
        rotation = detection.rotation + turn
        if not turn:
            return self._acquire_turned(img, detection, box, rotation, detected=detection.detected)
        centre = detection.box_corners(box).mean(axis=0)
        try:
            again = acquire_face(img, self.detector, rotation=rotation, centre=(float(centre[0]), float(centre[1])),
                                 greys=detection.input_greys, detected=detection.detected, search="cascade")
        except StepError:
            again = None
        if again is not None:
            (cx, cy), b = again.input_to_frame(centre)[0], again.box
            if (b.x <= cx <= b.x + b.w and b.y <= cy <= b.y + b.h
                    and 1 / UPRIGHT_SIDE_RATIO <= b.w / box.w <= UPRIGHT_SIDE_RATIO):
                return again
        return self._acquire_turned(img, detection, box, rotation, detected=detection.detected)

    def _acquire_turned(self, img: np.ndarray, frame_face: Face, box: Box, rotation: float,
                        detected: tuple[Box, ...] | None = None) -> Face:
        """The face of `box` (pixels of frame_face's frame) normalised from the input turned by
        `rotation` degrees about the box's centre; no detection. Turning about the box's centre
        leaves it there, so the box keeps its size and is centred on the same input pixel.
        detected : the Face's detected (default: the box alone)."""
        if not rotation:
            return acquire_face(img, self.detector, box=box, greys=frame_face.input_greys, detected=detected,
                                found_by=frame_face.detector_of(box))
        centre = frame_face.box_corners(box).mean(axis=0)
        turned = Box(int(round(centre[0] - box.w / 2)), int(round(centre[1] - box.h / 2)), box.w, box.h)
        return acquire_face(img, self.detector, rotation=rotation, centre=(float(centre[0]), float(centre[1])),
                            box=turned, greys=frame_face.input_greys, detected=detected,
                            found_by=frame_face.detector_of(box))

    def step_images(self, image: ImageInput) -> tuple[dict[str, np.ndarray], StepError | None]:
        """The detailed view: the image of every step reached, and the error that stopped the rest.

        Unlike recognize, a failed step is returned rather than raised, so the steps before it
        can still be looked at (why was no mouth found?).
        """
        from .steps import step_images

        source = a_source(image)
        try:
            a = self.analyse(image)
            return step_images(a.image, a.face, a.contours, a.points), None
        except StepError:
            pass  # run again step by step, to show the steps before the one that failed
        try:
            img, _ = load(image)
        except StepError as exc:
            return {}, exc
        try:
            face = acquire_face(img, self.detector)
        except StepError as exc:
            return {"01_input": img}, exc.with_source(source) if source else exc
        contours = self._contour_step(face.grey)
        try:
            points = landmark_points(face.frame, face)[0] if self.points == "landmarks" else contour_points(contours)
        except StepError as exc:
            return step_images(img, face, contours, None), exc.with_source(source) if source else exc
        return step_images(img, face, contours, points), None

    def parameters(self, image: ImageInput, *, canonical: bool | None = None) -> Parameters:
        return self.analyse(image, canonical=canonical).parameters

    # --- classification (section 5.2.3) ---------------------------------------------------------

    @property
    def model(self) -> EmrecModel | None:
        return self._model

    @model.setter
    def model(self, model: EmrecModel | None) -> None:
        self._model = model
        self._emotion_cache = {}
        # What the single stage reads, converted once per model rather than per face. Models
        # trained before the Gabor jets name no blocks: they read shape and HOG.
        md = model.metadata if model is not None else {}
        template = md.get("single_template")
        self._single_input = (tuple(md.get("single_features") or emotion_stages.SINGLE_BLOCKS_BEFORE_GABOR),
                              None if template is None else np.asarray(template, np.float64))
        if template is not None and md.get("single_template_warp") is not None:
            # The template's shape-free warp as trained (without it, SciPy computes it at the first face).
            try:
                warp = TemplateWarp.from_json(md["single_template_warp"], len(template) + len(SHAPE_FREE_BORDER))
            except (ValueError, TypeError, AttributeError) as exc:
                raise ModelError(f"the model's shape-free warp is damaged ({exc})") from None
            remember_warp(self._single_input[1], warp)
        # Whether its faces need the expression CNN's crop (models before the CNN don't).
        self._reads_cnn = model is None or bool(set(expression_cnn.BLOCKS) & set(self._single_input[0]))
        # The regional AU stage's columns of the single stage's features, by the regions the model
        # was trained with (its metadata), not by this emrec's definitions.
        regions = md.get("regional_regions") or {}
        try:
            self._regional_columns = {roi: regional.region_columns(self._single_input[0], regions[roi])
                                      for roi in ROIS if f"{roi}_regional" in (model.svms if model else {})}
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelError(f"the model's regional AU stage names no region it can read ({exc!r})") from None
        # The temperature of each SVM whose scores become probabilities: the single and regional
        # stages' as fitted in training (models trained before it have none); the fusion stage's
        # scores are a multinomial logistic regression's log-odds already (emrec.confidence).
        self._temperatures = {"fusion": 1.0} if model is not None and "fusion" in model.svms else {}
        for name, fitted in (md.get("confidence") or {}).items():
            t = fitted.get("temperature") if isinstance(fitted, dict) else None
            if name not in stage_confidence.CALIBRATED or isinstance(t, bool) or not isinstance(t, (int, float)) or not t > 0:
                raise ModelError(f"the model's confidence names {name!r} with {fitted!r}, not a positive temperature "
                                 f"of one of {', '.join(stage_confidence.CALIBRATED)}")
            self._temperatures[name] = float(t)

    def _interpret(self, roi1_code: int, roi2_code: int) -> tuple[str, dict]:
        """The emotion SVM on the AU vector of equation 5.4, with its per-emotion scores.

        Its input takes one of 7 x 7 values, so each answer is computed once per model and kept.
        """
        key = (roi1_code, roi2_code)
        if key not in self._emotion_cache:
            svm = self._require_model().svms["emotion"]
            v = facs.au_vector(roi1_code, roi2_code)
            scores = _per_class(svm.classes, svm.scores(v)[0])
            self._emotion_cache[key] = (str(svm.predict(v)[0]), scores)
        return self._emotion_cache[key]

    @property
    def emotion_stage(self) -> str:
        if self._stage is not None:
            return self._stage
        return self.model.metadata.get("emotion_stage", "thesis") if self.model is not None else "thesis"

    def _require_model(self) -> EmrecModel:
        if self.model is None:
            raise ModelError("no model: train one first (Recognizer.train or 'emrec train')")
        return self.model

    def classify(self, parameters: Parameters) -> Classification:
        """AU codes per ROI and the emotion, for distance and for angle parameters, and the answers of
        the emotion stages beyond the thesis the model has (emrec.emotion)."""
        model = self._require_model()
        scaled = model.metadata.get("scaled", True)
        averaged = model.metadata.get("symmetric", "separate") == "averaged"
        au_codes, emotions, scores, raw, probabilities, au_probabilities = {}, {}, {}, {}, {}, {}
        for kind in PARAMETER_TYPES:
            au_codes[kind], scores[kind] = {}, {}
            for roi in ROIS:
                svm = model.svms[f"{roi}_{kind}"]
                x = parameters.vector(kind, roi, scaled=scaled, averaged=averaged)
                label, values = svm.predict_with_scores(x)
                raw[f"{roi}_{kind}"] = values
                au_codes[kind][roi] = int(label[0])
                scores[kind][roi] = _per_class(svm.classes, values[0])
            emotions[kind], scores[kind]["emotion"] = self._interpret(au_codes[kind]["roi1"], au_codes[kind]["roi2"])
        single_blocks, template = self._single_input
        parts = None  # the single stage's features, which the regional AU stage reads too
        if parameters.canonical is not None and ("single" in model.svms or self._regional_columns):
            parts = emotion_stages.single_parts(parameters.canonical, single_blocks, template)
        inputs = {"fusion": lambda: emotion_stages.fusion_vector(raw, emotion_stages.wrinkle_states(parameters)),
                  "single": lambda: np.concatenate(parts)[None, :]}
        for stage, make_input in inputs.items():
            if stage in model.svms and (stage != "single" or parts is not None):
                svm = model.svms[stage]
                label, values = svm.predict_with_scores(make_input())
                emotions[stage] = str(label[0])
                scores[stage] = {"emotion": _per_class(svm.classes, values[0])}
                if (p := self._probabilities(stage, svm, values[0])) is not None:
                    probabilities[stage] = p
        if parts is not None and self._regional_columns:
            au_codes["regional"], scores["regional"] = {}, {}
            for roi, columns in self._regional_columns.items():
                svm = model.svms[f"{roi}_regional"]
                label, values = svm.predict_with_scores(regional.regional_vector(parts, columns)[None, :])
                au_codes["regional"][roi] = int(label[0])
                scores["regional"][roi] = _per_class(svm.classes, values[0])
                if (p := self._probabilities(f"{roi}_regional", svm, values[0])) is not None:
                    au_probabilities[roi] = p
        key = emotion_stages.published_key(self.emotion_stage)
        if key not in emotions:
            raise ModelError(f"the model gives no {self.emotion_stage!r} emotion for this face")
        return Classification(au_codes, emotions, scores, emotions[key], probabilities, au_probabilities)

    def _probabilities(self, name: str, svm: TrainedSVM, scores: np.ndarray) -> dict[str, float] | None:
        """{class: probability} of one face's scores by the model's SVM `name`, at its temperature
        (emrec.confidence); None where the model has none for it."""
        t = self._temperatures.get(name)
        return None if t is None else _per_class(svm.classes, stage_confidence.probabilities(scores, t))

    def recognize(self, image: ImageInput, *, steps: bool = False, max_faces: int | None = None) -> Result:
        """Recognise the emotion of every face in an image or image file, the closest first.

        The top-level fields of the Result are the closest face's (Algorithm 2), Result.faces
        every face's, largest first. The closest face's failure raises StepError naming the
        failed step and the file, as with one face; another face's failure is its FaceResult's
        error. ModelError without a model.
        max_faces : recognise at most this many faces, the largest (1: the closest face only,
            the thesis's system); None: all the detector found.
        With steps=True the Result carries the image of every step of the closest face (the
        detailed view).
        """
        if max_faces is not None and max_faces < 1:
            raise ValueError(f"max_faces must be at least 1, not {max_faces}")
        t0 = time.perf_counter()
        source = a_source(image)
        a = self.analyse(image)
        timings = dict(a.timings)
        closest = self._face_result(a, self._classify(a, source, timings))
        faces = [closest]
        # detection.faces is sorted by area and the closest face is its first (closest_face keeps
        # the earlier of equal areas), so the others are the rest.
        others = a.detection.faces[1:] if a.detection is not None else ()
        for box in others[: None if max_faces is None else max_faces - 1]:
            faces.append(self._recognize_other(a, box, source, timings))
        timings["total"] = _ms(t0)
        step_imgs = None
        if steps:
            from .steps import step_images

            step_imgs = step_images(a.image, a.face, a.contours, a.points)
        return Result(source=source, **{k: getattr(closest, k) for k in FACE_FIELDS}, faces=faces,
                      faces_found=len(a.detection.faces) if a.detection is not None else 1,
                      detectors=(tuple(a.detection.detector_of(b) for b in a.detection.faces)
                                 if a.detection is not None else (a.face.found_by,)),
                      timings_ms=timings, emotion_stage=self.emotion_stage, steps=step_imgs, image=a.image)

    def _recognize_other(self, first: Analysis, box: Box, source: str | None, timings: dict) -> FaceResult:
        """A face other than the closest: its FaceResult, with its error where a step failed.
        Its stages' times are added to `timings`."""
        try:
            a = self._analyse_other(first, box)
            _add_timings(timings, a.timings)
            return self._face_result(a, self._classify(a, source, timings))
        except StepError as exc:
            detection = first.detection
            log.debug("%s: face %s: %s", source or "image", detection.input_box(box).to_list(), exc)
            return FaceResult(face=_face_dict(detection, box),
                              error=(exc.with_source(source) if source and not exc.source else exc).to_dict())

    def _classify(self, a: Analysis, source: str | None, timings: dict) -> Classification:
        """classify, its time added to timings["classification"]; a model whose SVMs don't fit
        these parameters is a StepError of the classification."""
        t = time.perf_counter()
        try:
            c = self.classify(a.parameters)
        except EmrecError:
            raise
        except Exception as exc:
            raise StepError(STEP_CLASSIFICATION, str(exc), source) from exc
        _add_timings(timings, {"classification": _ms(t)})
        return c

    def _face_result(self, a: Analysis, c: Classification) -> FaceResult:
        pts_face = a.points.as_array()
        probabilities = c.probabilities.get(emotion_stages.published_key(self.emotion_stage))
        pts_input = a.face.to_input(pts_face)
        return FaceResult(
            face=_face_dict(a.face),
            points={pid: [round(float(x), 2), round(float(y), 2)] for pid, (x, y) in zip(POINT_IDS, pts_input)},
            points_face={pid: [round(float(x), 2), round(float(y), 2)] for pid, (x, y) in zip(POINT_IDS, pts_face)},
            wrinkles=dict(a.contours.wrinkles),
            distances={k: round(v, 3) for k, v in a.parameters.as_dict()["distances"].items()},
            angles={k: round(v, 3) for k, v in a.parameters.as_dict()["angles"].items()},
            au_codes=c.au_codes,
            au_probabilities=c.au_probabilities or None,
            emotion=c.emotion,
            probabilities=probabilities,
            confidence=None if probabilities is None else probabilities[c.emotion],
            emotions=dict(c.emotions),
            emotion_by_angles=c.emotions["angles"],
            scores=c.scores,
        )

    # --- training and evaluation (section 6.2.1) ------------------------------------------------

    def extract_all(
        self, samples: Iterable[Sample], progress: Callable[[Iterable], Iterable] | None = None, *,
        canonical: bool | None = None,
    ) -> Iterator[tuple[Sample, Parameters | StepError]]:
        """Parameters of each sample, or the StepError that stopped it (never raised).
        canonical : as analyse's."""
        items = list(samples)
        for sample in progress(items) if progress else items:
            try:
                yield sample, self.parameters(sample.path, canonical=canonical)
            except StepError as exc:
                log.info("%s", exc)
                yield sample, exc

    def train(
        self,
        dataset: Dataset,
        *,
        grouped: bool = False,
        folds: int = 10,
        seed: int = 0,
        extra_combinations: bool = True,
        scaled: bool = True,
        symmetric: str = "separate",
        fixed_parameters: bool | dict[str, tuple[float, float]] = False,
        n_jobs: int | None = None,
        progress: Callable[[Iterable], Iterable] | None = None,
        features: dict[str, Parameters] | None = None,
        stages: Iterable[str] = ("fusion", "single"),
        emotion_stage: str = "thesis",
        fit_progress: Callable[[Iterable[str]], Iterable[str]] | None = None,
        confidence: bool = True,
    ) -> TrainingReport:
        """Train the five SVMs on a labelled dataset (the training mode of Figure 6.3), and the
        emotion stages beyond the thesis (emrec.emotion).

        grouped : person-grouped cross-validation folds (needs the person of every image).
        scaled : divide distances by 250 and angles by 360 (6.2.4, "Parameter Scaling").
        symmetric : "separate" keeps right and left parameters apart (the thesis's choice),
            "averaged" replaces each pair by its mean (its comparison, 6.2.4).
        fixed_parameters : skip the grid search: True uses the thesis's Table 6.5 values, a dict
            {svm name: (C, gamma)} the given ones (SVMs it doesn't name are searched).
        features : precomputed {path: Parameters} (e.g. cached by an experiment); others are extracted.
        stages : the emotion stages to train beside the thesis's ("fusion", "single"); with
            "single" comes the regional AU stage (emrec.regional), which reads its features.
        emotion_stage : the stage whose answer is the model's Result.emotion.
        confidence : with the single stage, fit the temperatures that turn its and the regional
            stage's scores into probabilities (Result.probabilities, au_probabilities) on folds of
            held-out persons (grouped) or faces (emrec.confidence): five more trainings of both.
            False where only the answers are wanted (the experiments and accuracy benchmarks):
            they are the same.
        progress : wraps the images as their features are extracted (e.g. tqdm); fit_progress
            wraps the names of the model's parts as each is fitted in turn (the four ROI SVMs,
            the emotion SVM, then the stages, "regional" last): the grid searches take most of a
            training's time.
        Images where a step fails are left out of training and listed in the report.
        """
        t0 = time.perf_counter()
        stages_wanted = tuple(stages)
        for name in stages_wanted + (emotion_stage,):
            if name not in EMOTION_STAGES:
                raise ValueError(f"unknown emotion stage {name!r}; one of {', '.join(EMOTION_STAGES)}")
        if emotion_stage != "thesis" and emotion_stage not in stages_wanted:
            raise ValueError(f"emotion_stage {emotion_stage!r} is not among the trained stages {stages_wanted}")
        if symmetric not in ("separate", "averaged"):
            raise ValueError(f"symmetric must be 'separate' or 'averaged', not {symmetric!r}")
        averaged = symmetric == "averaged"
        samples = list(dataset.samples)
        missing = [e for e in facs.EMOTIONS if e not in {s.emotion for s in samples}]
        if missing:
            raise DatasetError(f"training needs images of all seven emotions; none of: {', '.join(missing)}")
        rows: list[tuple[Sample, Parameters]] = []
        failures = []
        todo = [s for s in samples if not features or s.path not in features]
        # The canonical face where the single stage is trained, whatever the current model has.
        extracted = dict(self.extract_all(todo, progress, canonical="single" in stages_wanted))
        for s in samples:
            p = features[s.path] if features and s.path in features else extracted[s]
            if isinstance(p, StepError):
                failures.append(p.to_dict())
            else:
                rows.append((s, p))
        if not rows:
            raise DatasetError("no training image got through feature extraction" + _failure_summary(failures))
        got = {s.emotion for s, _ in rows}
        lost = [e for e in facs.EMOTIONS if e not in got]
        if lost:
            raise DatasetError(f"after feature extraction no image of: {', '.join(lost)} is left to train on"
                               + _failure_summary(failures))
        emotions = np.array([s.emotion for s, _ in rows])
        groups = np.array(group_labels([s for s, _ in rows])) if grouped else None
        if "single" in stages_wanted and any(p.canonical is None or p.canonical.expression_crop is None
                                             for _, p in rows):
            raise ValueError("the single-phase stage needs the canonical face and its expression CNN crop; features "
                             "extracted with a model without that stage, or from before the CNN, have none")
        svms: dict[str, TrainedSVM] = {}
        single_blocks, template, table, regions = None, None, None, None
        roi_svms = [f"{roi}_{kind}" for kind in PARAMETER_TYPES for roi in ROIS]
        # The regional AU stage reads the single stage's features, so it comes with that stage.
        parts = [*roi_svms, "emotion", *(s for s in ("fusion", "single") if s in stages_wanted),
                 *(["regional"] if "single" in stages_wanted else []),
                 *(["confidence"] if "single" in stages_wanted and confidence else [])]
        confidences = {}
        for name in (fit_progress or iter)(parts):
            if name in roi_svms:
                roi, kind = name.split("_")
                codes = facs.ROI_CODES[roi]
                X = np.vstack([p.vector(kind, roi, scaled=scaled, averaged=averaged) for _, p in rows])
                y = np.array([codes[e] for e in emotions])
                svms[name] = self._fit(name, X, y, groups, folds, seed, n_jobs, fixed_parameters)
            elif name == "emotion":
                X, labels = facs.emotion_training_table(extra_combinations)
                # Its table has seven rows per emotion with the extra combinations (one without), so
                # at most seven folds; that is the table's size, not a small set worth a warning.
                svms[name] = self._fit(name, X, np.array(labels), None, min(folds, 7), seed, n_jobs, fixed_parameters)
            elif name == "fusion":
                svms[name] = self._fit_fusion(svms, rows, emotions, groups, seed, scaled, averaged)
            elif name == "single":
                faces = [p.canonical for _, p in rows]
                single_blocks = emotion_stages.single_blocks(len(faces[0].points))
                template = emotion_stages.single_template(faces, single_blocks)
                # The faces and their mirror images (emotion.single_table), the regional stage's too.
                table = emotion_stages.single_table(faces, single_blocks, template)
                table_emotions = np.concatenate([emotions, emotions])
                svms[name] = emotion_stages.fit_blocks(table, single_blocks, table_emotions, ", with mirrored faces")
            elif name == "regional":
                regions = {roi: regional.region(len(faces[0].points), roi) for roi in ROIS}
                svms.update(regional.train_regional(table, single_blocks, table_emotions, regions))
            else:
                confidences = stage_confidence.fit_confidence(faces, emotions, groups, seed, regions)
                if not confidences:
                    log.warning("too few images per emotion to hold any out: the single stage gives no probabilities")
        counts = {e: int((emotions == e).sum()) for e in facs.EMOTIONS}
        self.model = EmrecModel(svms, {
            "points": self.points,
            "align": self.align,
            "scaled": scaled,
            "symmetric": symmetric,
            "extra_combinations": extra_combinations,
            "adaptive_lines": self.adaptive_lines,
            "emotion_stage": emotion_stage,
            "single_features": None if single_blocks is None else list(single_blocks),
            "single_template": None if template is None else template.tolist(),
            "regional_regions": regions,
            "confidence": confidences,
            "trained_on": {"root": dataset.root, "source": dataset.source, "n_images": len(rows),
                           "n_failed": len(failures), "per_emotion": counts,
                           "n_persons": len({s.subject for s, _ in rows if s.subject})},
            "cross_validation": {"folds": folds, "grouped": grouped, "seed": seed},
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        })
        return TrainingReport(len(rows), len(failures), failures,
                              [{"file": u.path, "reason": u.reason} for u in dataset.unlabelled],
                              {n: s.info() for n, s in svms.items()}, round(time.perf_counter() - t0, 3))

    @staticmethod
    def _fit_fusion(svms, rows, emotions, groups, seed, scaled, averaged) -> TrainedSVM:
        """The fusion stage on each ROI SVM's scores for faces it was not trained on."""
        held_out = {}
        for name in emotion_stages.FUSED_SVMS:
            roi, kind = name.split("_")
            codes = facs.ROI_CODES[roi]
            X = np.vstack([p.vector(kind, roi, scaled=scaled, averaged=averaged) for _, p in rows])
            y = np.array([codes[e] for e in emotions])
            try:
                held_out[name] = emotion_stages.held_out_scores(svms[name], X, y, groups, seed)
            except ValueError:  # a person-grouped fold without some class: plain stratified folds
                held_out[name] = emotion_stages.held_out_scores(svms[name], X, y, None, seed)
        wrinkles = np.vstack([emotion_stages.wrinkle_states(p) for _, p in rows])
        return emotion_stages.train_fusion(emotion_stages.fusion_vector(held_out, wrinkles), emotions)

    @staticmethod
    def _fit(name, X, y, groups, folds, seed, n_jobs, fixed_parameters) -> TrainedSVM:
        if isinstance(fixed_parameters, dict):
            fixed = fixed_parameters.get(name)
        else:
            fixed = FIXED_PARAMETERS[name] if fixed_parameters else None
        _, counts = np.unique(y, return_counts=True)
        if fixed is None and counts.min() < 2:
            log.warning("%s: fewer than 2 images in a class; using the thesis's fixed C and gamma (Table 6.5)", name)
            fixed = FIXED_PARAMETERS[name]
        if fixed is None and groups is not None and len(np.unique(groups)) < 2:
            log.warning("%s: one person only; person-grouped folds impossible, using fixed C and gamma", name)
            fixed = FIXED_PARAMETERS[name]
        return train_svm(X, y, groups=groups, folds=folds, fixed=fixed, seed=seed, n_jobs=n_jobs, name=name)

    def evaluate(
        self,
        dataset: Dataset,
        *,
        progress: Callable[[Iterable], Iterable] | None = None,
        features: dict[str, Parameters] | None = None,
    ) -> EvaluationReport:
        """The evaluation mode of Figure 6.4: recognise every image, compare with its label.

        Images where a step fails are scored as errors (the "failed" column), never dropped.
        """
        t0 = time.perf_counter()
        samples = list(dataset.samples)
        todo = [s for s in samples if not features or s.path not in features]
        extracted = dict(self.extract_all(todo, progress))
        model = self._require_model()
        answers = PARAMETER_TYPES + tuple(s for s in ("fusion", "single") if s in model.svms)
        truth, predicted = [], {k: [] for k in answers}
        # The AU codes' kinds: the thesis's ROI SVMs per parameter type, and the regional stage's.
        au_kinds = PARAMETER_TYPES + (("regional",) if "roi1_regional" in model.svms else ())
        # (true class, probabilities or None) per face of each answer that may give probabilities:
        # the stages' emotions, the regional stage's codes (the ROI's code of the emotion, Table 5.3).
        rated = {k: [] for k in (*answers, *(f"{roi}_regional" for roi in ROIS if "regional" in au_kinds))}
        roi_hits = {k: {r: 0 for r in ROIS} for k in au_kinds}
        failures = []
        for s in samples:
            p = features[s.path] if features and s.path in features else extracted[s]
            truth.append(s.emotion)
            right = {k: s.emotion for k in answers} | {f"{roi}_regional": str(facs.ROI_CODES[roi][s.emotion]) for roi in ROIS}
            if isinstance(p, StepError):
                failures.append(p.to_dict())
                for k in answers:
                    predicted[k].append(FAILED)
                for k, faces in rated.items():
                    faces.append((right[k], None))
                continue
            c = self.classify(p)
            for k in answers:
                predicted[k].append(c.emotions.get(k, FAILED))
            given = c.probabilities | {f"{roi}_regional": v for roi, v in c.au_probabilities.items()}
            for k, faces in rated.items():
                faces.append((right[k], given.get(k)))
            for k in au_kinds:
                for roi in ROIS:
                    roi_hits[k][roi] += c.au_codes.get(k, {}).get(roi) == facs.ROI_CODES[roi][s.emotion]
        n = len(samples)
        evaluations = {k: evaluate(truth, predicted[k]) for k in answers}
        roi_accuracy = {k: {r: (roi_hits[k][r] / n if n else 0.0) for r in ROIS} for k in au_kinds}
        calibrations = {k: calibration([t for t, _ in faces], [p for _, p in faces])
                        for k, faces in rated.items() if any(p for _, p in faces)}
        return EvaluationReport(evaluations, roi_accuracy, failures,
                                [{"file": u.path, "reason": u.reason} for u in dataset.unlabelled],
                                round(time.perf_counter() - t0, 3), n, calibrations)


def _failure_summary(failures: list[dict], shown: int = 10) -> str:
    """'; 3 images failed: a.jpg: face detection failed: no face found; ...' for error messages."""
    if not failures:
        return ""
    lines = [f"{f['file']}: {f['step']} failed: {f['reason']}" for f in failures[:shown]]
    more = f"; and {len(failures) - shown} more" if len(failures) > shown else ""
    return f"; {len(failures)} images failed: " + "; ".join(lines) + more


def a_source(image: ImageInput) -> str | None:
    return os.fspath(image) if isinstance(image, (str, os.PathLike)) else None
