"""The 19 MPEG-4 feature points (section 5.2.2, Figures 5.9, 5.10; Algorithm 4, equation 5.1).

MPEG-4 names sides from the person's view: odd numbers are the person's left (the image's
right), even numbers the person's right. Eye corners: 3.7 / 3.11 outer / inner corner of the left
eye, 3.12 / 3.8 outer / inner corner of the right eye.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .constants import CORNER_GAP, CORNER_MIN_SHARE, EYE_CORNER_SPREAD, MIDDLE_TOLERANCE
from .contours import ContourResult
from .errors import STEP_FEATURE_DETECTION, StepError
from .regions import ROI1_COMPONENTS, ROI2_COMPONENTS

#: The 19 points of the thesis, in MPEG-4 numbering.
POINT_IDS: tuple[str, ...] = (
    "4.1", "4.2", "4.3", "4.4", "4.5", "4.6",  # brows: inner, middle (top), outer; left odd, right even
    "3.1", "3.2", "3.3", "3.4",  # eyelids: top left, top right, bottom left, bottom right
    "3.7", "3.8", "3.11", "3.12",  # eye corners: left outer, right inner, left inner, right outer
    "8.1", "8.2", "8.3", "8.4",  # mouth: upper lip middle, lower lip middle, left corner, right corner
    "9.15",  # nose: bottom of the nose, in the middle
)
ROI1_POINTS = POINT_IDS[:14]
ROI2_POINTS = POINT_IDS[14:]


@dataclass(frozen=True)
class FeaturePoints:
    """The 19 points in face pixels (270x300), keyed by MPEG-4 id."""

    coords: dict[str, tuple[float, float]]

    def __getitem__(self, point_id: str) -> np.ndarray:
        return np.asarray(self.coords[point_id], dtype=np.float64)

    def as_array(self) -> np.ndarray:
        """(19, 2) array in POINT_IDS order."""
        return np.array([self.coords[i] for i in POINT_IDS], dtype=np.float64)

    @classmethod
    def from_located(cls, located: dict[str, np.ndarray]) -> "FeaturePoints":
        """FeaturePoints of {point id: (x, y) array} (all 19 ids), in POINT_IDS order."""
        return cls({pid: (float(located[pid][0]), float(located[pid][1])) for pid in POINT_IDS})

    @classmethod
    def from_array(cls, array: np.ndarray) -> "FeaturePoints":
        a = np.asarray(array, dtype=np.float64).reshape(len(POINT_IDS), 2)
        return cls({pid: (float(x), float(y)) for pid, (x, y) in zip(POINT_IDS, a)})


def middle_extreme(points: np.ndarray, x_middle: float, upper: bool, tolerance: float = MIDDLE_TOLERANCE) -> np.ndarray:
    """Algorithm 4 generalised: the upper- (or lower-) most point within `tolerance` of x_middle.

    Where no point lies within the tolerance (a gap in the contour) the tolerance widens to the
    nearest points, so that a point is always found, as the thesis intends ("ensures that at
    least one point is found").
    """
    dx = np.abs(points[:, 0] - x_middle)
    band = points[dx <= max(tolerance, dx.min())]
    return band[np.argmin(band[:, 1])] if upper else band[np.argmax(band[:, 1])]


def _horizontal_extremes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Leftmost and rightmost points of a component (image x), the mean y where several tie."""
    xs = points[:, 0]
    left = points[xs == xs.min()]
    right = points[xs == xs.max()]
    return np.array([xs.min(), left[:, 1].mean()]), np.array([xs.max(), right[:, 1].mean()])


#: How far above and below the corner line the eye's points count as its lids, in eye widths (the
#: corners and the upper lid are found among them; the lower lid within LOWER_LID_OPENING). On
#: frl_london's manual points the upper lid lies ~0.26 widths from the corner line, the lower
#: ~0.12; further away is the brow's underside or an under-eye fold (the thesis's error on point
#: 3.3, 6.2.3).
#: 0.25 rather than 0.35: the lower lids were ~8 px low (on the fold) and the upper ~4 px high;
#: a lowered brow's underside no longer counts as the upper lid ("brow not above the eye"):
#: taiwanese failures 13 -> 11, accuracy by distances 36.95% -> 37.13% (3 seeds), ROI1 AU
#: 29.8% -> 29.7%; frl_london NME of the four lids 0.090 -> 0.082 (all points 0.1103 -> 0.1091).
EYE_OPENING = 0.25
#: The lower lid lies nearer the corner line than the upper: 0.12 eye widths (95th percentile
#: 0.16, 99th 0.17) on frl_london's manual points, against 0.26 for the upper lid; so the lower
#: lid is searched within LOWER_LID_OPENING, the upper within EYE_OPENING. Beyond 0.18 lie the
#: under-eye fold and shadow (section 6.2.3's error on 3.3): the lower lids were ~0.04
#: inter-ocular distances low on both frl_london and taiwanese (against dlib's). frl_london
#: NME of 3.3 / 3.4 0.085 / 0.078 -> 0.072 / 0.068, all points 0.1051 -> 0.1039; taiwanese
#: against dlib's 0.094 / 0.092 -> 0.082 / 0.080, all 0.0924 -> 0.0912 (0.12: taiwanese 0.0909
#: but frl_london 0.1050; 0.15: 0.0910 and 0.1042; 0.2: within 0.0001 of 0.18).
LOWER_LID_OPENING = 0.18
#: How far from the lip line a mouth corner may lie, face pixels (10 gave the smaller corner error
#: on frl_london's manual points than 14, taiwanese accuracy unchanged): smile folds run beyond the corners
#: at other heights (section 6.2.3, "the left wrinkle ... stretches to the sides of the mouth").
#: 7 since the blur of 7 (contours.EdgeOptions), which keeps the lip line itself narrower:
#: taiwanese accuracy by distances 5 / 6 / 7 / 10 / 14 px: 37.80% / 37.98% / 38.10% / 37.32% /
#: 37.14% (3 seeds); frl_london NME 0.1091 -> 0.1090.
MOUTH_CORNER_BAND = 7
#: How far from the lip line the lips may lie, in mouth widths (a dropped jaw opens ~0.7 widths);
#: chin folds lie further down and were the thesis's lost lower lip.
MOUTH_OPENING = 0.7


def _near_line(points: np.ndarray, y: float, reach: float) -> np.ndarray:
    """The points within `reach` rows of the row y; all points if none are."""
    near = points[np.abs(points[:, 1] - y) <= reach]
    return near if len(near) else points


def _converging_extremes(points: np.ndarray, x_middle: float, min_spread: float, max_gap: int) -> tuple[np.ndarray, np.ndarray]:
    """The corners where the two lids (or lips) meet: from x_middle outwards, the last column
    whose points span at least min_spread rows, passing gaps of up to max_gap such columns.

    Beyond the corner only one line runs on (a lid crease past the outer eye corner, shadow at the
    nose side, the crease beyond a closed mouth's corner, section 6.2.3); findContours traces it on
    both sides, a span of two or three rows. The corner is the mean row of its column's points.
    """
    xs = points[:, 0].astype(int)
    x0 = xs.min()
    cols = xs - x0
    # Each column's top and bottom row: the points sorted by column, then row.
    order = np.lexsort((points[:, 1], cols))
    by_col, rows = cols[order], points[order, 1]
    starts = np.ones(len(by_col), dtype=bool)
    np.not_equal(by_col[1:], by_col[:-1], out=starts[1:])
    first = np.flatnonzero(starts)
    top = np.full(cols.max() + 1, np.inf)
    bottom = np.full(cols.max() + 1, -np.inf)
    top[by_col[first]] = rows[first]
    bottom[by_col[first]] = rows[np.concatenate((first[1:] - 1, [len(rows) - 1]))]
    wide = (bottom - top) >= min_spread
    start = int(min(max(round(x_middle) - x0, 0), len(wide) - 1))
    ends = []
    for sign, run in ((-1, wide[start::-1]), (1, wide[start:])):
        # The last wide column before the first max_gap + 1 narrow ones in a row, walking out
        # from the middle; the middle itself where no column is wide before such a run.
        at = np.flatnonzero(run)
        if not len(at) or at[0] > max_gap:
            last = 0
        else:
            breaks = np.flatnonzero(at[1:] - at[:-1] > max_gap + 1)
            last = int(at[breaks[0]] if len(breaks) else at[-1])
        ends.append(start + sign * last)
    out = []
    for c in ends:
        ys = points[cols == c, 1]
        out.append(np.array([float(c + x0), float(ys.sum() / len(ys)) if len(ys) else float(points[:, 1].mean())]))
    return out[0], out[1]


def _densest_row(points: np.ndarray) -> float:
    """The row holding most of the points (smoothed over 5 rows): the mouth's lip line."""
    ys = points[:, 1].astype(int)
    counts = np.bincount(ys - ys.min())
    smooth = np.convolve(counts, np.ones(5), mode="same")
    return float(ys.min() + int(np.argmax(smooth)))


def contour_points(result: ContourResult) -> FeaturePoints:
    """Locate the 19 points on the components of the contour step.

    Where the result has further ROI2 passes (ContourResult.passes), each pass's ROI2 points are
    located and the median of those found is returned: the thesis's median of corresponding
    measurements "to avoid detecting errors" (5.2.2), taken over edge passes rather than facial
    halves (see contours.EdgeOptions.roi2_passes). ROI1 is the same in every pass, so its points
    are located once. A pass whose points fail is left out; where all fail, the first pass's
    error is raised.

    Raises StepError (feature detection) naming each component that has no contour.
    """
    if result.located is not None and not result.passes:
        return result.located
    if not result.passes:
        return _points(result)
    first = replace(result, passes=(), located=None)
    if result.located is not None:  # located by detect_contours's lip check: ROI1 and this pass's ROI2
        upper = {pid: np.array(result.located[pid]) for pid in POINT_IDS if pid not in LOWER_POINT_IDS}
        found = [np.array([result.located[pid] for pid in LOWER_POINT_IDS], dtype=np.float64)]
        others = result.passes
    else:
        try:
            upper = roi1_points(first.components)
        except StepError:
            return _points(first)  # ROI1 fails in every pass: raises the first pass's whole error
        found, others = [], (first, *result.passes)
    for r in others:
        try:
            lower = roi2_points(r.components)
        except StepError:
            continue
        found.append(np.array([lower[pid] for pid in LOWER_POINT_IDS], dtype=np.float64))
    if not found:
        return _points(first)  # raises the first pass's error
    return FeaturePoints.from_located({**upper, **dict(zip(LOWER_POINT_IDS, np.median(np.stack(found), axis=0)))})


#: The points of ROI2 (nose and mouth), the ones the further ROI2 passes vary.
LOWER_POINT_IDS = ("8.1", "8.2", "8.3", "8.4", "9.15")


def _points(result: ContourResult) -> FeaturePoints:
    """contour_points on one pass, every component's problem named at once."""
    p = _checked(result.components, tuple(result.components),
                 lambda c: {**_locate_upper(c), **_locate_lower(c)},
                 lambda c, p: _upper_problems(c, p) + _lower_problems(p))
    return FeaturePoints.from_located(p)


def roi1_points(c: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The brow and eye points {point id: (x, y)} of a contour result's components; StepError
    where a component is missing or they are implausible."""
    return _checked(c, ROI1_COMPONENTS, _locate_upper, _upper_problems)


def roi2_points(c: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The mouth and nose points {point id: (x, y)}; StepError where a component is missing or
    they are implausible."""
    return _checked(c, ROI2_COMPONENTS, _locate_lower, lambda _, p: _lower_problems(p))


def _checked(c: dict[str, np.ndarray], names: tuple[str, ...], locate, problems) -> dict[str, np.ndarray]:
    missing = [name.replace("_", " ") for name in names if len(c[name]) == 0]
    if missing:
        raise StepError(STEP_FEATURE_DETECTION, "no contour found for the " + ", ".join(missing))
    p = locate(c)
    found = problems(c, p)
    if found:
        raise StepError(STEP_FEATURE_DETECTION, "; ".join(found))
    return p


def _locate_upper(c: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    p: dict[str, np.ndarray] = {}
    # Brows: the outer and inner ends, then the top at the middle (Algorithm 4 and equation 5.1:
    # 4.4.x = (4.2.x + 4.6.x) / 2, not the brow's highest point, which in sad faces is the inner end).
    p["4.6"], p["4.2"] = _horizontal_extremes(c["right_brow"])
    p["4.1"], p["4.5"] = _horizontal_extremes(c["left_brow"])
    p["4.4"] = middle_extreme(c["right_brow"], (p["4.2"][0] + p["4.6"][0]) / 2, upper=True)
    p["4.3"] = middle_extreme(c["left_brow"], (p["4.1"][0] + p["4.5"][0]) / 2, upper=True)
    # Eyes: the corners, then the lids above and below the middle of the corners.
    p["3.12"], p["3.8"] = _horizontal_extremes(c["right_eye"])
    p["3.11"], p["3.7"] = _horizontal_extremes(c["left_eye"])
    for top, bottom, inner, outer, eye in (("3.2", "3.4", "3.8", "3.12", "right_eye"), ("3.1", "3.3", "3.11", "3.7", "left_eye")):
        mid = (p[inner][0] + p[outer][0]) / 2
        # The lids lie within EYE_OPENING eye widths of the corner line: what is further away is
        # the brow's underside or an under-eye fold (the thesis's error on point 3.3, 6.2.3).
        reach = EYE_OPENING * abs(p[inner][0] - p[outer][0])
        lids = _near_line(c[eye], (p[inner][1] + p[outer][1]) / 2, reach)
        # The corners are where the lids meet, not the ends of the creases, nose-side shadow and
        # bright inner-corner skin that join the eye's contour (section 6.2.3: points shifted
        # by shadow). The lids keep the middle of the first corners: the refined middle moved
        # them onto the iris's edge (frl_london NME of the lids +0.01).
        left, right = _converging_extremes(lids, mid, EYE_CORNER_SPREAD, CORNER_GAP)
        if right[0] - left[0] < CORNER_MIN_SHARE * abs(p[inner][0] - p[outer][0]):
            pass  # the lids do not part (a squinting or closed eye is one line): the extremes stay
        elif p[inner][0] < p[outer][0]:
            p[inner], p[outer] = left, right
        else:
            p[outer], p[inner] = left, right
        p[top] = middle_extreme(lids, mid, upper=True)
        # The lower lid lies nearer the (refined) corners' line than the upper: LOWER_LID_OPENING.
        lower = _near_line(lids, (p[inner][1] + p[outer][1]) / 2, LOWER_LID_OPENING * abs(p[inner][0] - p[outer][0]))
        p[bottom] = middle_extreme(lower, mid, upper=False)
    return p


def _locate_lower(c: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    p: dict[str, np.ndarray] = {}
    # Mouth: the corners on the lip line, then the upper and lower lip in the middle of the corners.
    mouth = c["mouth"]
    lip_line = _densest_row(mouth)
    corner_band = _near_line(mouth, lip_line, MOUTH_CORNER_BAND)
    p["8.4"], p["8.3"] = _horizontal_extremes(corner_band)
    mid = (p["8.3"][0] + p["8.4"][0]) / 2
    lips = _near_line(mouth, lip_line, MOUTH_OPENING * abs(p["8.3"][0] - p["8.4"][0]))
    p["8.1"] = middle_extreme(lips, mid, upper=True)
    p["8.2"] = middle_extreme(lips, mid, upper=False)
    p["9.15"] = nose_bottom(c["nose"], mid)
    return p


#: The nose wings' reach either side of the middle line, face pixels (a nose is ~50 px wide on the
#: 270 px face): the nose base is the lowest row where the nose's contours reach this far on both
#: sides. NOSE_WING_MARGIN: how much further out a point may lie and still count (cheek folds lie
#: beyond). NOSE_WING_ROWS: rows either side of a row that count as that row.
NOSE_WING_REACH = 24
NOSE_WING_MARGIN = 6
NOSE_WING_ROWS = 2


def nose_bottom(nose: np.ndarray, x_middle: float) -> np.ndarray:
    """9.15, the bottom of the nose in the middle: on the row where the nose wings end.

    The thesis takes the nose component's lowest point (Algorithm 4). Below the nostrils the two
    ridges of the philtrum run down to the upper lip, and their contours join the nostrils'.
    Their lowest point then lies ~9 px below the nose on frl_london's manual points (the thesis's
    error on 9.15, section 6.2.3). The ridges are narrow and the nose base is as wide as the wings.
    So the point is on the lowest row where the nose reaches NOSE_WING_REACH on both sides, at
    the x of the lowest point near the middle line. frl_london error of 9.15: 0.117 -> 0.080 of
    the inter-ocular distance. Where no row is that wide, the lowest point is kept.
    """
    lowest = middle_extreme(nose, x_middle, upper=False, tolerance=6)
    dx = nose[:, 0] - x_middle
    near = np.abs(dx) <= NOSE_WING_REACH + NOSE_WING_MARGIN
    rows = np.zeros(int(nose[:, 1].max()) + NOSE_WING_ROWS + 2, dtype=bool)
    sides = []
    for outer in (near & (dx <= -NOSE_WING_REACH), near & (dx >= NOSE_WING_REACH)):
        side = rows.copy()
        side[nose[outer, 1].astype(int)] = True
        sides.append(np.convolve(side, np.ones(2 * NOSE_WING_ROWS + 1), mode="same") > 0)
    wide = np.flatnonzero(sides[0] & sides[1])
    if not len(wide) or wide[-1] >= lowest[1]:
        return lowest
    return np.array([lowest[0], float(wide[-1])])


#: Smallest height of a brow's middle (4.3, 4.4) above its upper lid (3.1, 3.2), face pixels
#: (taiwanese and London faces: median 27, 1st percentile 7). Less means the "brow" is the lid
#: itself, cut off by the division line where the brow is hidden (hair, shadow): a wrong answer.
MIN_BROW_ABOVE_LID = 6
#: Smallest eye and mouth widths, shares of the face width: narrower "components" are a mole or
#: a strand of hair, not the feature (eyes are ~16%, mouths ~40% of a Haar face).
MIN_EYE_WIDTH = 0.035
MIN_MOUTH_WIDTH = 0.15
#: How far below the upper lip the nose's lowest point may be found (face pixels) before the two
#: are taken to be one contour (the upper lip counted among the nose, section 6.2.3).
NOSE_LIP_OVERLAP = 3


def _upper_problems(c: dict[str, np.ndarray], p: dict[str, np.ndarray]) -> list[str]:
    """Why brow and eye points can't be the features (never a silent wrong answer)."""
    from .constants import FACE_WIDTH

    problems = []
    for side, brow, lid in (("right", "4.4", "3.2"), ("left", "4.3", "3.1")):
        if p[lid][1] - p[brow][1] < MIN_BROW_ABOVE_LID:
            problems.append(f"the {side} brow is not above the {side} eye (hidden, or merged with the lid)")
        width = np.ptp(c[f"{side}_eye"][:, 0])
        if width < MIN_EYE_WIDTH * FACE_WIDTH:
            problems.append(f"the {side} eye is {width:.0f} px wide, too narrow for an eye")
    return problems


def _lower_problems(p: dict[str, np.ndarray]) -> list[str]:
    """Why mouth and nose points can't be the features."""
    from .constants import FACE_WIDTH

    problems = []
    width = abs(p["8.3"][0] - p["8.4"][0])
    if width < MIN_MOUTH_WIDTH * FACE_WIDTH:
        problems.append(f"the mouth is {width:.0f} px wide, too narrow for a mouth")
    if p["9.15"][1] > p["8.1"][1] + NOSE_LIP_OVERLAP:
        problems.append("the nose's lowest point is below the upper lip")
    return problems
