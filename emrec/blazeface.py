"""The fallback face detector: BlazeFace, where the thesis's Haar cascade finds no face.

Not in the thesis; used only where the cascade (section 5.2.1, its retry, and with the rotation
alignment its rotated search) has found nothing, so every face the cascade finds is acquired as
before (or, with DetectorOptions.both_detectors, beside the cascade, for the faces it missed in
a group: docs/occlusion.md). The cascade misses faces it was never
trained on: a surgical mask hides most faces from it (docs/occlusion.md: 1-7% of the masked
faces found), and 2 of the 1,232 taiwanese images. BlazeFace (Bazarevsky et al. 2019, "BlazeFace:
Sub-millisecond Neural Face Detection on Mobile GPUs"), MediaPipe's short-range model (Apache-2.0,
a copy in emrec/data, ATTRIBUTION.md), finds all of them, masked or not (a 128x128 input, ~2 ms on
one thread with LiteRT).

Its box is not the cascade's (tighter, centred lower), and every later step was measured on the
cascade's boxes (the normalisation's chin extension, the expression CNN's crop), so each
detection is turned into the box the cascade would give, from its eye and mouth keypoints
(haar_box). Even so, as the detector of every image (~5 ms faster than the cascade) it cost the
single stage 0.8 points on taiwanese and frl_london's neutral vs happy 89.2% -> 86.8%
(docs/accuracy.md, sixteenth session): so it is the fallback, not the detector.

Its look at an image (look: the network's outputs on each window) also screens the images where
the cascade's first search finds nothing: where it sees no face, the cascade's further searches
are skipped (emrec.acquisition.Glance, DetectorOptions.screen), and the fallback's detections
are decoded from the same look (detect's `seen`).

Its faces may lie on their side or upside down (a photo turned, a person lying down), which the
cascade never finds: `upright` looks at each in four quarter turns, the orientation it is most
confidently a face in giving how it is turned (`roll`), and the Recognizer turns such a face
upright before normalisation (DetectorOptions.upright). Where two looks that disagree on the way
up score alike, the Haar cascade, trained on upright faces, tells them apart (upright's confirm).
For the same reason a verified face must be the right way up (`upright_score`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Callable, NamedTuple

import cv2
import numpy as np

from . import litert
from .acquisition import Box, area_shrink, crop_padded

MODEL_FILE = "face_detection_short_range.tflite"
#: Side of the network's square input, pixels.
INPUT_SIZE = 128
#: MediaPipe's face_detection_short_range_common.pbtxt: the SSD anchors' strides, the smallest
#: score kept and the overlap above which detections are merged (weighted non-maximum suppression).
STRIDES = (8, 16, 16, 16)
MIN_SCORE = 0.5
MERGE_IOU = 0.3
#: The smallest face BlazeFace finds, as a share of its input square's side (the Haar box's side):
#: London faces placed at 0.16 all found, at 0.15 98%, at 0.12 15%, at 0.10 none (bench_groups.py).
#: A whole 1024x681 photo letterboxed into the square holds the default smallest face (0.2 of its
#: shorter side) at 0.13, so detect searches squares of the image where smaller faces are asked for.
SMALLEST_SHARE = 0.16
#: The most squares of one size detect searches (~2.5 ms each): a 1600x400 group at a smallest face
#: of 0.1 takes 29 in all; only a strip many times longer than high would take more.
MAX_WINDOWS = 64
#: The cascade's box from the keypoints, fitted by least squares to the Haar boxes of the 1,432
#: taiwanese and frl_london images both detectors find (exploration, sixteenth session): its side
#: is SIDE_PER_EYES eye distances plus SIDE_PER_MOUTH eye-to-mouth distances, its centre
#: CENTRE_TOWARDS_MOUTH of the way from the eyes' midpoint to the mouth. The remaining
#: difference, 1.5-2.6% of the side in the centre and 6% in the side, is mostly the cascade's
#: own: its scale steps of 1.2 quantise the side.
SIDE_PER_EYES = 1.597
SIDE_PER_MOUTH = 0.906
CENTRE_TOWARDS_MOUTH = 0.240
#: face_score's square around a face, in the face box's sides: the face fills half of it. The
#: cascade's faces of the 1,436 taiwanese and frl_london photos score 0.82 or more so, at 1.5
#: sides 0.75, at 2.5 0.81 (exploration, twenty-first session).
VERIFY_SQUARE = 2.0
#: BlazeFace's keypoints follow a face's roll to about 90 degrees either way and no further: an
#: upside-down frl_london face is scored 0.81 with its keypoints laid out as an upright face's
#: (the eye line level, the "mouth" below the "eyes"), and one turned by 135 degrees read as
#: turned by 22 (exploration, twenty-second session). So the face is looked at in all four
#: quarter turns and the turn it is most confidently a face in gives the orientation.
QUARTER_TURNS = (0, 1, 2, 3)
#: A quarter turn is taken for the face's orientation only where BlazeFace scores it this much
#: over the unturned look. Of frl_london's 204 faces (exploration, twenty-second session): turned
#: by 90, -90 and 180 degrees, 189, 191 and 199 score so much more turned back upright; upright,
#: none scores a turned look higher at all, but a masked upright face (bench_occlusion's mask)
#: is hardly more of a face to it one way up than the other: upside down up to 0.109 higher.
TURN_MARGIN = 0.12
#: upright_score's largest roll of a face, degrees: the cascade finds faces turned by up to about
#: 25 (section 6.2.2), BlazeFace's keypoints put a face's roll within about 10 of the truth.
UPRIGHT_MAX_ROLL = 45.0
#: A detection's keypoints put the Haar box at under this share of its own box's side only where
#: they are misread, most often on a face on its side: frl_london, its masked faces and taiwanese
#: turned by up to 45 degrees, 1.04 or more; on their side down to 0.31 (twenty-fourth session).
KEYPOINTS_MIN_SHARE = 0.8
#: upright's looks disagree on which way is up where their rolls are this far apart, degrees: a
#: look of the face upside down reads it turned by about 180 degrees from the truth, one of it on
#: its side within about 45 (frl_london turned by 45-180 degrees, twenty-fourth session).
DISAGREE_DEGREES = 90.0
#: upright's looks that agree on the way up read the face's roll differently where their rolls
#: are this far apart, degrees: two readings 20 degrees apart can't both be within 10 of the
#: truth (UPRIGHT_MAX_ROLL's), and the more confident look is the one nearer the truth. A face
#: on its side is read by its unturned look as turned by 40-60 degrees, by the look turned a
#: quarter back at about 90, and that look scores higher by less than TURN_MARGIN. Of the looks
#: scoring higher so (frl_london and taiwanese turned by ±45, ±60, ±75 and ±90 degrees; 4 and
#: 137 of them), the more confident one's roll was the nearer the truth in each; at ±45 and ±60
#: on London none are so far apart (twenty-fifth session, docs/bench_way_up.txt).
ROLL_APART_DEGREES = 20.0


@dataclass(frozen=True)
class Detection:
    """One face BlazeFace found, in the input's pixels.

    corners : (2, 2) its own box, top left and bottom right.
    keypoints : (6, 2) the eyes (the one on the viewer's left first), the nose tip, the mouth's
        centre and the two ear tragions.
    score : the network's confidence, in (MIN_SCORE, 1].
    """

    corners: np.ndarray
    keypoints: np.ndarray
    score: float

    def haar_box(self) -> tuple[int, int, int]:
        """(x, y, side) of the square box the Haar cascade would give this face (see SIDE_PER_EYES)."""
        eyes = (self.keypoints[0] + self.keypoints[1]) / 2.0
        mouth = self.keypoints[3]
        side = (SIDE_PER_EYES * float(np.linalg.norm(self.keypoints[0] - self.keypoints[1]))
                + SIDE_PER_MOUTH * float(np.linalg.norm(mouth - eyes)))
        centre = eyes + CENTRE_TOWARDS_MOUTH * (mouth - eyes)
        return int(round(centre[0] - side / 2)), int(round(centre[1] - side / 2)), int(round(side))

    def upright_box(self) -> tuple[int, int, int]:
        """(x, y, side) of the square upright looks about: the Haar box, or where the keypoints
        put that under KEYPOINTS_MIN_SHARE of the detection's own box's side (misread), a square
        of its own box's side about that box's centre. A face on its side found with its eyes
        and mouth misread gives a Haar box of half the face or less, whose surroundings don't hold
        the face (5 of the 6 of frl_london's 102 neutral faces lost at ±90 degrees, bench_rotation)."""
        box = self.haar_box()
        own = float((self.corners[1] - self.corners[0]).max())
        if box[2] >= KEYPOINTS_MIN_SHARE * own:
            return box
        centre = self.corners.mean(axis=0)
        return int(round(centre[0] - own / 2)), int(round(centre[1] - own / 2)), int(round(own))


@lru_cache(maxsize=1)
def anchors() -> np.ndarray:
    """(896, 2) the SSD anchor centres in [0, 1] (MediaPipe's SsdAnchorsCalculator with the
    short-range options: layers of the same stride share a grid, two anchors per layer a cell)."""
    centres = []
    i = 0
    while i < len(STRIDES):
        same = sum(1 for s in STRIDES[i:] if s == STRIDES[i])
        cells = INPUT_SIZE // STRIDES[i]
        grid = (np.arange(cells) + 0.5) / cells
        xy = np.stack(np.meshgrid(grid, grid), axis=-1).reshape(-1, 2)
        centres.append(np.repeat(xy, 2 * same, axis=0))
        i += same
    return np.vstack(centres).astype(np.float32)


def _interpreter():
    """The network, its input's and its two outputs' indices (boxes, scores; emrec.litert)."""
    net = litert.network(MODEL_FILE)
    boxes, scores = sorted(net.outputs, key=lambda o: -o["shape"][-1])  # 16 values, then 1
    return net.interpreter, net.input_index, boxes["index"], scores["index"]


def network_input(grey: np.ndarray) -> tuple[np.ndarray, float, tuple[float, float]]:
    """The image padded to a square (black, centred, as MediaPipe letterboxes), shrunk to
    INPUT_SIZE, grey in all three channels, scaled to [-1, 1]; with the square's side and the
    padding (x, y) to map the network's coordinates back."""
    h, w = grey.shape[:2]
    side = max(h, w)
    top, left = (side - h) // 2, (side - w) // 2
    square = cv2.copyMakeBorder(grey, top, side - h - top, left, side - w - left, cv2.BORDER_CONSTANT, value=0)
    small = area_shrink(square, (INPUT_SIZE, INPUT_SIZE))
    x = small.astype(np.float32) / 127.5 - 1.0
    return np.repeat(x[:, :, None], 3, axis=2)[None], float(side), (float(left), float(top))


def _probabilities(raw_scores: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-np.clip(raw_scores, -80.0, 80.0)))  # MediaPipe clips at 100; 80 fits float32


def _iou(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    top_left = np.maximum(box[:2], boxes[:, :2])
    bottom_right = np.minimum(box[2:], boxes[:, 2:])
    inter = np.prod(np.clip(bottom_right - top_left, 0, None), axis=1)
    area = lambda b: np.prod(b[..., 2:] - b[..., :2], axis=-1)  # noqa: E731
    return inter / (area(box) + area(boxes) - inter)


def decode(raw_boxes: np.ndarray, raw_scores: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """The network's outputs, (896, 16) and (896,), as detections in [0, 1] of its input: (corners
    (4,) x0 y0 x1 y1, keypoints (6, 2), score), the overlapping ones merged by their scores'
    weights (MediaPipe's weighted non-maximum suppression), best first."""
    scores = _probabilities(raw_scores)
    keep = np.flatnonzero(scores > MIN_SCORE)
    if not len(keep):
        return []
    values = raw_boxes[keep].reshape(len(keep), -1, 2) / INPUT_SIZE
    centre = values[:, 0] + anchors()[keep]
    size = values[:, 1]
    corners = np.hstack([centre - size / 2, centre + size / 2])
    keypoints = values[:, 2:] + anchors()[keep][:, None]
    scores = scores[keep]
    order = np.argsort(-scores)
    merged, left = [], np.ones(len(order), bool)
    for i, k in enumerate(order):
        if not left[i]:
            continue
        group = left & (_iou(corners[k], corners[order]) > MERGE_IOU)
        left &= ~group
        members = order[group]
        weights = scores[members] / scores[members].sum()
        merged.append((weights @ corners[members], np.tensordot(weights, keypoints[members], axes=1), float(scores[k])))
    return merged


def windows(height: int, width: int, min_side: float | None = None) -> list[tuple[int, int, int]]:
    """The squares (x, y, side) of the image that detect searches: the whole image letterboxed,
    and, where a face of min_side pixels would be under SMALLEST_SHARE of it, squares inside the
    image small enough to hold that face at SMALLEST_SHARE, each size twice the one before up to
    the shorter side. The squares of a size overlap so that every face too small for the next
    size (under SMALLEST_SHARE of it) lies wholly in one of them."""
    found = [(0, 0, max(height, width))]
    if min_side is None or min_side >= SMALLEST_SHARE * max(height, width):
        return found
    short = min(height, width)
    sides = [min(short, int(np.ceil(min_side / SMALLEST_SHARE)))]
    while sides[-1] < short:
        sides.append(min(short, 2 * sides[-1]))
    for side, larger in zip(sides, [*sides[1:], max(height, width)]):
        # Faces up to `reach` must fit whole in a square; larger ones the next size finds. (A
        # panorama's shorter-side squares would need to overlap wholly: a quarter step at least.)
        step = side - min(0.75 * side, SMALLEST_SHARE * larger)
        nx, ny = (int(np.ceil((length - side) / step)) + 1 for length in (width, height))
        if nx * ny > MAX_WINDOWS:  # a strip of an image: fewer squares, further apart, not minutes
            nx, ny = max(1, MAX_WINDOWS // ny), min(ny, MAX_WINDOWS)

        def starts(length: int, n: int) -> list[int]:  # evenly spaced, the last at the end
            return sorted({int(round(v)) for v in np.linspace(0, length - side, n)})

        found += [(x, y, side) for y in starts(height, ny) for x in starts(width, nx)]
    return found


class Square(NamedTuple):
    """The network's outputs on one square of an image: the square (x, y, side) in the image,
    the side and (left, top) padding of its letterboxed input, the raw boxes (896, 16) and
    scores (896,)."""

    window: tuple[int, int, int]
    padded_side: float
    padding: tuple[float, float]
    raw_boxes: np.ndarray
    raw_scores: np.ndarray


@dataclass(frozen=True)
class Look:
    """The network's outputs on each square of an image that detect searches (windows)."""

    squares: tuple[Square, ...]

    @property
    def best_score(self) -> float:
        """The highest score of any anchor in any square, a probability (0: no square)."""
        return max((float(_probabilities(sq.raw_scores.max())) for sq in self.squares), default=0.0)


def look(grey: np.ndarray, min_side: float | None = None) -> Look:
    """The network run once on each of the image's windows (min_side as detect's)."""
    interpreter, x_index, boxes_index, scores_index = _interpreter()
    squares = []
    for x, y, side in windows(*grey.shape[:2], min_side):
        net_input, padded_side, padding = network_input(grey[y:y + side, x:x + side])
        interpreter.set_tensor(x_index, net_input)
        interpreter.invoke()
        squares.append(Square((x, y, side), padded_side, padding, interpreter.get_tensor(boxes_index)[0],
                              interpreter.get_tensor(scores_index)[0, :, 0]))
    return Look(tuple(squares))


def detect(grey: np.ndarray, min_side: float | None = None, seen: Look | None = None) -> list[Detection]:
    """Every face BlazeFace finds in a grey image, input pixels, most confident first.

    min_side : the smallest face searched, pixels (the Haar box's side): the image's windows
        (one network run each); None or a face large enough for the whole image: one run.
        Where the windows overlap, a face found twice keeps its most confident detection.
    seen : the look at this image with this min_side already taken, if any.
    """
    h, w = grey.shape[:2]
    found: list[Detection] = []
    for (x, y, side), padded_side, (left, top), raw_boxes, raw_scores in (seen or look(grey, min_side)).squares:
        padding = np.array([left, top])
        square = [Detection(corners=c.reshape(2, 2) * padded_side - padding, keypoints=k * padded_side - padding, score=sc)
                  for c, k, sc in decode(raw_boxes, raw_scores)]
        if side >= max(h, w):
            found += square
            continue
        # A face cut by a window's edge inside the image is whole in an overlapping window: only
        # detections wholly inside are kept (a half face would be a second, wrong box). At the
        # image's own edges there is no other window: a face running off the image stays.
        low = np.array([-np.inf if x == 0 else x, -np.inf if y == 0 else y])
        high = np.array([np.inf if x + side == w else x + side, np.inf if y + side == h else y + side])
        offset = np.array([x, y], float)
        for d in square:
            corners = d.corners + offset
            if (corners[0] >= low).all() and (corners[1] <= high).all():
                found.append(Detection(corners, d.keypoints + offset, d.score))
    found.sort(key=lambda d: -d.score)
    kept: list[Detection] = []
    for d in found:
        if not kept or (_iou(d.corners.ravel(), np.array([k.corners.ravel() for k in kept])) <= MERGE_IOU).all():
            kept.append(d)
    return kept


def face_score(grey: np.ndarray, box: tuple[int, int, int]) -> float:
    """BlazeFace's confidence that the square box (x, y, side) of a grey image holds a face: the
    score of its most confident detection centred inside the box, looking at a square of
    VERIFY_SQUARE box sides about the box's centre (mid-grey where the square runs off the image,
    as the screen's bordered look, emrec.acquisition.Glance); 0 where it detects none there.
    emrec.acquisition verifies the cascade's faces so (DetectorOptions.verify)."""
    about = _Surroundings.of(grey, box)
    seen = about.centred(0)
    return seen.score if seen else 0.0


def upright_score(grey: np.ndarray, box: tuple[int, int, int],
                  confirm: Callable[[Detection], bool] | None = None) -> float:
    """face_score, but 0 where the face is not the right way up: where its keypoints say it is
    turned by more than UPRIGHT_MAX_ROLL, or where the box's surroundings turned by a quarter
    turn, or upside down, hold a face BlazeFace is TURN_MARGIN more confident of (QUARTER_TURNS),
    or less but disagreeing on the way up, where confirm holds that look and not the unturned
    one (upright's second opinion). The cascade finds faces in turned faces (a face on its side
    searched turned by 40 degrees, one turned by 135 degrees: false faces, or the face the wrong
    way up) that the unturned look alone confirms; an upside-down taiwanese face in 1 of 10 is
    scored alike both ways up (docs/bench_way_up.txt, the looks alone at ±180)."""
    about = _Surroundings.of(grey, box)
    seen = about.centred(0)
    if seen is None or abs(roll(seen.keypoints)) > UPRIGHT_MAX_ROLL:
        return 0.0
    best = about.best_turn()
    if best is not None and best[0].score > seen.score and (
            best[0].score > seen.score + TURN_MARGIN
            or _the_other_way_up(about.unturned(*best), about.unturned(seen, 0), confirm)):
        return 0.0
    return seen.score


def roll(keypoints: np.ndarray) -> float:
    """Degrees a face is turned by, counter-clockwise on screen (the rotation that levels it, as
    emrec.acquisition.acquire_face's), from its eye keypoints (the person's right eye first):
    the angle of its eye line, in (-180, 180]."""
    d = keypoints[1] - keypoints[0]
    return float(np.degrees(np.arctan2(d[1], d[0])))


def upright(grey: np.ndarray, detection: Detection,
            confirm: Callable[[Detection], bool] | None = None) -> tuple[Detection, int]:
    """The detection as BlazeFace sees it in the quarter turn of its surroundings it scores
    highest (QUARTER_TURNS), in the input's pixels, and that quarter turn (0-3, counter-clockwise).

    Looks at the square about its upright_box that face_score looks at, turned by each quarter; a
    detection centred in it is the face. A turn is taken where it scores TURN_MARGIN over the
    unturned look, or where it scores higher and reads the roll ROLL_APART_DEGREES or more
    otherwise while agreeing on the way up (a face on its side, which the look as it lies reads
    turned by 40-60 degrees); else the detection is returned as given (its keypoints from the
    look that found it), so a face the right way up keeps the box it had. ~8 ms for the four looks.

    confirm : where the best turned look scores over the unturned one by less than TURN_MARGIN
        and the two disagree on which way is up (their rolls DISAGREE_DEGREES or more apart), a
        second opinion (emrec.acquisition.cascade_sees_upright, the Haar cascade on the face
        levelled by each look's roll): the turned look is taken where it holds that look and
        not the detection as given. A face turned by 135 degrees is read by its unturned look as
        one turned by about 45 the wrong way up, and on a fifth of frl_london's the right way up
        scores less than TURN_MARGIN higher: the right way up 77.7% -> 97.8% of them, taiwanese
        81.1% -> 98.7%, upside down 97.1% -> 100% and 89.9% -> 98.4% (docs/bench_way_up.txt).
    """
    about = _Surroundings.of(grey, detection.upright_box())
    # Where the unturned look misses the face (a small one: it was found in another look),
    # its own score stands for it: a turn must beat a face that is there.
    score = (about.centred(0) or detection).score
    best = about.best_turn()
    if best is None or best[0].score <= score:
        return detection, 0
    seen, turn = best
    turned = about.unturned(seen, turn)
    if best[0].score > score + TURN_MARGIN:
        return turned, turn
    apart = angle_between(roll(turned.keypoints), roll(detection.keypoints))
    if ROLL_APART_DEGREES <= apart < DISAGREE_DEGREES:
        return turned, turn
    if _the_other_way_up(turned, detection, confirm):
        return turned, turn
    return detection, 0


def _the_other_way_up(turned: Detection, as_found: Detection, confirm: Callable[[Detection], bool] | None) -> bool:
    """The second opinion on two looks that score alike: they disagree on which way is up (rolls
    DISAGREE_DEGREES or more apart), and confirm holds the turned look and not the face as found."""
    return (confirm is not None and angle_between(roll(turned.keypoints), roll(as_found.keypoints)) >= DISAGREE_DEGREES
            and confirm(turned) and not confirm(as_found))


def angle_between(a: float, b: float) -> float:
    """The smaller angle between two directions given in degrees, in [0, 180]."""
    return abs((a - b + 180.0) % 360.0 - 180.0)


@dataclass(frozen=True)
class _Surroundings:
    """The square of VERIFY_SQUARE box sides about a Haar box, shrunk to the network's input once
    (each quarter turn's input is then the same pixels turned): `small`, its top left corner
    (x0, y0) in the image, input pixels per `small` pixel, and how far from its centre a
    detection's centre may lie (half the box's side, in `small` pixels)."""

    small: np.ndarray
    x0: int
    y0: int
    scale: float
    reach: float

    @classmethod
    def of(cls, grey: np.ndarray, box: tuple[int, int, int]) -> "_Surroundings":
        x, y, side = box
        square = int(round(VERIFY_SQUARE * side))
        x0, y0 = int(round(x + (side - square) / 2)), int(round(y + (side - square) / 2))
        window = crop_padded(grey, Box(x0, y0, square, square), fill=128)
        scale = square / INPUT_SIZE
        return cls(area_shrink(window, (INPUT_SIZE, INPUT_SIZE)), x0, y0, scale, side / scale / 2)

    def centred(self, turn: int) -> Detection | None:
        """The most confident detection centred in the square turned by `turn` quarter turns
        (counter-clockwise), in the turned square's pixels; None where there is none."""
        view = np.ascontiguousarray(np.rot90(self.small, turn))
        near = [d for d in detect(view) if (np.abs(d.corners.mean(axis=0) - INPUT_SIZE / 2) < self.reach).all()]
        return near[0] if near else None

    def best_turn(self) -> tuple[Detection, int] | None:
        """The most confident detection of the turned looks (QUARTER_TURNS but the first), with
        its turn; None where none of them holds a face."""
        looks = [(seen, turn) for turn in QUARTER_TURNS[1:] if (seen := self.centred(turn)) is not None]
        return max(looks, key=lambda st: st[0].score, default=None)

    def unturned(self, seen: Detection, turn: int) -> Detection:
        """A detection of the square turned by `turn` in the image's pixels."""
        def back(points: np.ndarray) -> np.ndarray:
            return _unturned(points, INPUT_SIZE, turn) * self.scale + (self.x0, self.y0)

        corners = back(seen.corners)
        return Detection(np.vstack([corners.min(axis=0), corners.max(axis=0)]), back(seen.keypoints), seen.score)


def _unturned(points: np.ndarray, side: int, turns: int) -> np.ndarray:
    """Points of a square of `side` pixels turned by np.rot90 `turns` times (counter-clockwise)
    back in the unturned square's pixels: each quarter turn undone, (x', y') -> (side - y', x')."""
    pts = np.asarray(points, np.float64).reshape(-1, 2)
    for _ in range(turns % 4):
        pts = np.column_stack([side - pts[:, 1], pts[:, 0]])
    return pts
