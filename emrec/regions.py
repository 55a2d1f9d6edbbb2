"""Region segmentation (section 5.2.1, Figures 5.2-5.8): the two ROIs, their permitted zones,
the component zones and the wrinkle zones, as rectangles of the 270x300 face.

Left and right are the person's, as in MPEG-4 and the thesis: the person's right eye is on the
left of the image.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .constants import FACE_HEIGHT, FACE_WIDTH, PERMITTED_ZONE_HEIGHT, ROI_SPLIT

#: Horizontal extent of the permitted zones, as shares of the face width. The thesis's zones span
#: the face; limiting them keeps the face outline, ears and hair at the temples out (the outline
#: otherwise becomes the outer brow or eye corner). The eyes and brows of a Haar box lie within
#: 10%-90% of its width, nose and mouth within 22%-78%.
ROI1_X = (0.11, 0.89)
ROI2_X = (0.20, 0.80)
#: Horizontal extent of the two brow zones (Figure 5.6), wider than the permitted zone: the brows'
#: outer ends reach past the eyes' outer corners, and on 80% of the taiwanese faces beyond 0.87 of
#: the face width (dlib's points), where the permitted zone cut them off. The brow contours still
#: have to lie mostly inside the permitted zone (Algorithm 3), and pieces reaching the brow zone's
#: side are still dropped (contours._touches_outer), so the outline and the temples' hair stay out.
#: Outer brow ends against dlib's on taiwanese 0.150 / 0.105 -> 0.112 / 0.088 of the inter-ocular
#: distance; frl_london's manual ones unchanged (0.205 / 0.168: there the faint tails give no edge
#: at ROI1's thresholds; contours.EdgeOptions.tail_blur, a second Canny, finds more of them).
BROW_X = (0.07, 0.93)
#: The brow / eye division line drops towards the sides: from BROW_EYE_DROP_FROM of the face width
#: either side of the centre line (about the eyes' middles) down to BROW_EYE_DROP of the face height
#: lower at the face's sides. The brows' outer ends descend below their middles, and on 61% of
#: frl_london's manual points the outer end lies below the level line, which cut the tail off (the
#: lid creases beyond the outer eye corners go to the brow zone too). Mean NME on frl_london
#: 0.1073 -> 0.1051 (4.5 / 4.6 0.205 / 0.168 -> 0.198 / 0.155; the eyes 0.094 -> 0.092), against
#: dlib's points on taiwanese 0.0929 -> 0.0924 (docs/points.md, "Sixth session"). A steeper or
#: earlier drop lost more taiwanese faces (a brow no longer above its eye: 0.06 of the height from
#: 0.15 of the width, 10 of a third of the faces against 1).
BROW_EYE_DROP = 0.04
BROW_EYE_DROP_FROM = 0.2

#: Wrinkle zones (Figure 5.8), shares of the face width and height: between the brows (vertical
#: frown lines of AU4/AU9) and beside the nose down to the mouth corners (nasolabial furrows of
#: AU6/AU9/AU10). The thesis gives no numbers; these frame those furrows on a Haar-normalised face
#: and stay clear of the eyes, the nose's own outline and the lips.
BROW_WRINKLE_ZONE = (0.43, 0.57, 0.20, 0.36)  # x0, x1, y0, y1
NASOLABIAL_ZONES = ((0.22, 0.36, 0.54, 0.72), (0.64, 0.78, 0.54, 0.72))


@dataclass(frozen=True)
class Rect:
    """A rectangle in face pixels: x, y of the top-left corner, width and height."""

    x: float
    y: float
    w: float
    h: float

    @property
    def x1(self) -> float:
        return self.x + self.w

    @property
    def y1(self) -> float:
        return self.y + self.h

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Boolean mask of the (N, 2) points inside, borders included (Algorithm 3's test)."""
        p = np.asarray(points).reshape(-1, 2)
        return (p[:, 0] >= self.x) & (p[:, 0] <= self.x1) & (p[:, 1] >= self.y) & (p[:, 1] <= self.y1)

    def as_int(self) -> tuple[int, int, int, int]:
        return int(round(self.x)), int(round(self.y)), int(round(self.w)), int(round(self.h))


#: Component names of ROI1 and ROI2, as used by the feature points (Algorithm 4).
ROI1_COMPONENTS = ("right_brow", "left_brow", "right_eye", "left_eye")
ROI2_COMPONENTS = ("nose", "mouth")


@dataclass(frozen=True)
class Regions:
    """Every zone of Figures 5.4-5.8 for one normalised face.

    roi1, roi2 : the upper and lower half of the face (Figures 5.2, 5.3).
    permitted : {"roi1": zone of brows and eyes, "roi2": zone of nose and mouth} (Figure 5.4).
    components : the permitted zones split at half height and at the vertical centre (Figures 5.6,
        5.7); the brow zones wider (BROW_X). A brow's and its eye's rectangles meet at the level
        line brow_eye_y; which of the two a point is in, below it at the sides, is component_masks'.
    wrinkles : {"roi1": (between the brows,), "roi2": (beside the nose, both sides)} (Figure 5.8).
    """

    split_y: float
    centre_x: float
    roi1: Rect
    roi2: Rect
    permitted: dict[str, Rect]
    components: dict[str, Rect]
    wrinkles: dict[str, tuple[Rect, ...]]
    brow_eye_y: float
    nose_mouth_y: float

    def brow_eye_line(self, xs: np.ndarray) -> np.ndarray:
        """The brow / eye division line's row at each x: brow_eye_y in the middle, lower towards
        the sides (BROW_EYE_DROP)."""
        beyond = np.abs(np.asarray(xs, dtype=np.float64) - self.centre_x) / FACE_WIDTH - BROW_EYE_DROP_FROM
        return self.brow_eye_y + BROW_EYE_DROP * FACE_HEIGHT * np.clip(beyond / (0.5 - BROW_EYE_DROP_FROM), 0.0, 1.0)

    def component_masks(self, names: tuple[str, ...], points: np.ndarray) -> dict[str, np.ndarray]:
        """{name: boolean mask of the (N, 2) points in that component's zone} (Figures 5.6, 5.7):
        its rectangle, but the brow and eye zones divided by brow_eye_line rather than at one row
        (borders included in both, as Rect.contains). The line is computed once for all names."""
        p = np.asarray(points).reshape(-1, 2)
        line = None
        masks = {}
        for name in names:
            zone = self.components[name]
            if name not in ROI1_COMPONENTS:
                masks[name] = zone.contains(p)
                continue
            if line is None:
                line = self.brow_eye_line(p[:, 0])
            inside = (p[:, 0] >= zone.x) & (p[:, 0] <= zone.x1)
            if name.endswith("brow"):
                masks[name] = inside & (p[:, 1] >= zone.y) & (p[:, 1] <= line)
            else:
                masks[name] = inside & (p[:, 1] >= line) & (p[:, 1] <= zone.y1)
        return masks

    def with_lines(self, brow_eye_y: float, nose_mouth_y: float) -> "Regions":
        """The same regions with the brow / eye and nose / mouth division lines moved."""
        c = dict(self.components)
        for name in ("right_brow", "left_brow"):
            r = c[name]
            c[name] = Rect(r.x, r.y, r.w, brow_eye_y - r.y)
        for name in ("right_eye", "left_eye"):
            r = c[name]
            c[name] = Rect(r.x, brow_eye_y, r.w, r.y1 - brow_eye_y)
        n, m = c["nose"], c["mouth"]
        c["nose"] = Rect(n.x, n.y, n.w, nose_mouth_y - n.y)
        c["mouth"] = Rect(m.x, nose_mouth_y, m.w, m.y1 - nose_mouth_y)
        return replace(self, components=c, brow_eye_y=brow_eye_y, nose_mouth_y=nose_mouth_y)


def _zone(x0: float, x1: float, y0: float, y1: float) -> Rect:
    return Rect(x0 * FACE_WIDTH, y0 * FACE_HEIGHT, (x1 - x0) * FACE_WIDTH, (y1 - y0) * FACE_HEIGHT)


def segment_regions() -> Regions:
    """The zones of section 5.2.1 for a 270x300 face (model-based, da Vinci proportions).

    The face is split at half height; the permitted zones reach a third of the face height
    above and below that line; each zone is divided at half its height (brows above eyes, nose
    above mouth) and at the vertical centre (the person's right on the image's left). The brow
    zones reach further to the sides (BROW_X).
    """
    split = ROI_SPLIT * FACE_HEIGHT
    reach = PERMITTED_ZONE_HEIGHT * FACE_HEIGHT
    centre = FACE_WIDTH / 2.0
    top, bottom = split - reach, split + reach
    brow_eye = (top + split) / 2.0
    nose_mouth = (split + bottom) / 2.0
    x0, x1 = ROI1_X[0] * FACE_WIDTH, ROI1_X[1] * FACE_WIDTH
    u0, u1 = ROI2_X[0] * FACE_WIDTH, ROI2_X[1] * FACE_WIDTH
    b0, b1 = BROW_X[0] * FACE_WIDTH, BROW_X[1] * FACE_WIDTH
    components = {
        "right_brow": Rect(b0, top, centre - b0, brow_eye - top),
        "left_brow": Rect(centre, top, b1 - centre, brow_eye - top),
        "right_eye": Rect(x0, brow_eye, centre - x0, split - brow_eye),
        "left_eye": Rect(centre, brow_eye, x1 - centre, split - brow_eye),
        "nose": Rect(u0, split, u1 - u0, nose_mouth - split),
        "mouth": Rect(u0, nose_mouth, u1 - u0, bottom - nose_mouth),
    }
    return Regions(
        split_y=split,
        centre_x=centre,
        roi1=Rect(0, 0, FACE_WIDTH, split),
        roi2=Rect(0, split, FACE_WIDTH, FACE_HEIGHT - split),
        permitted={"roi1": Rect(x0, top, x1 - x0, split - top), "roi2": Rect(u0, split, u1 - u0, bottom - split)},
        components=components,
        wrinkles={
            "roi1": (_zone(*BROW_WRINKLE_ZONE),),
            "roi2": tuple(_zone(*z) for z in NASOLABIAL_ZONES),
        },
        brow_eye_y=brow_eye,
        nose_mouth_y=nose_mouth,
    )


#: The zones depend only on the fixed face size, so one instance serves every face.
REGIONS = segment_regions()
