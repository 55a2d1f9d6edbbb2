"""Facial feature representation (section 5.2.2, Table 5.2, equation 5.2; scaling of 6.2.4).

Two parameter types, each one vector per ROI: distances between feature points, or angles at
feature-point triples; each vector ends with the ROI's wrinkle state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .canonical import CanonicalFace
from .constants import ANGLE_SCALE, DISTANCE_SCALE
from .points import FeaturePoints

#: Table 5.2. (name, axis, point, point): D_x(p1, p2) = |p1.x - p2.x|, D_y likewise. Both sides
#: are kept as separate parameters: the thesis found that better than averaging them (6.2.4).
DISTANCES: dict[str, tuple[tuple[str, str, str, str], ...]] = {
    "roi1": (
        ("d01", "y", "4.2", "3.8"),  # AU1, AU4: inner brow above the inner eye corner (right)
        ("d02", "y", "4.1", "3.11"),  # the same, left
        ("d11", "x", "4.4", "3.8"),  # AU4: brow middle to the inner eye corner, across (right)
        ("d12", "x", "4.3", "3.11"),
        ("d21", "y", "4.6", "3.12"),  # AU2: outer brow above the outer eye corner (right)
        ("d22", "y", "4.5", "3.7"),
        ("d31", "y", "3.4", "3.2"),  # AU5, AU6, AU7: eye height (right)
        ("d32", "y", "3.3", "3.1"),
    ),
    "roi2": (
        ("d41.x", "x", "8.4", "9.15"),  # AU12: right mouth corner to the nose, across
        ("d41.y", "y", "8.4", "9.15"),  # AU9, AU12, AU15: right mouth corner below the nose
        ("d42.x", "x", "8.3", "9.15"),
        ("d42.y", "y", "8.3", "9.15"),
        ("d51", "y", "8.1", "9.15"),  # AU10: upper lip below the nose
        ("d61", "y", "8.2", "8.1"),  # AU24, AU25, AU26: mouth height
        ("d71", "y", "8.2", "9.15"),  # AU17, AU20, AU25, AU26: lower lip below the nose
        ("d81", "x", "8.4", "8.3"),  # AU20, AU23: mouth width
    ),
}

#: Angles (Figure 5.23, equation 5.2): (name, vertex P1, P2, P3), the angle at P1 between P1->P2
#: and P1->P3. The figure is missing from the text; these triples follow its words:
#: a01/a02 are Esau's A2 (brow against the eye: at the inner eye corner between the inner brow and
#: the outer eye corner, opens with AU1/AU2 and closes with AU4); a11/a12 the brow's arch at its
#: middle point; a21/a22 and a31/a32 the eye opening at the outer and inner corner (AU5/AU7, the
#: open eyes of surprise, which Esau lacked); a41/a42 Esau's A4, the mouth opening at each corner;
#: a51 Esau's A0, at the nose between the mouth corners (high when happy, low when sad); a61 the
#: additional angle, at the lower lip between the corners (mouth open or stretched without AU26).
#: Six basic angles (a01, a11, a21, a31, a41, a51), one additional (a61), five on the second half.
ANGLES: dict[str, tuple[tuple[str, str, str, str], ...]] = {
    "roi1": (
        ("a01", "3.8", "4.2", "3.12"),
        ("a02", "3.11", "4.1", "3.7"),
        ("a11", "4.4", "4.2", "4.6"),
        ("a12", "4.3", "4.1", "4.5"),
        ("a21", "3.12", "3.2", "3.4"),
        ("a22", "3.7", "3.1", "3.3"),
        ("a31", "3.8", "3.2", "3.4"),
        ("a32", "3.11", "3.1", "3.3"),
    ),
    "roi2": (
        ("a41", "8.4", "8.1", "8.2"),
        ("a42", "8.3", "8.1", "8.2"),
        ("a51", "9.15", "8.4", "8.3"),
        ("a61", "8.2", "8.4", "8.3"),
    ),
}

#: Name of the wrinkle-state entry ending each vector.
WRINKLE = "wrinkle"

#: Pairs of the person's right and left side (for the averaging ablation of 6.2.4).
SYMMETRIC_PAIRS = (
    ("d01", "d02"), ("d11", "d12"), ("d21", "d22"), ("d31", "d32"), ("d41.x", "d42.x"), ("d41.y", "d42.y"),
    ("a01", "a02"), ("a11", "a12"), ("a21", "a22"), ("a31", "a32"), ("a41", "a42"),
)

PARAMETER_TYPES = ("distances", "angles")
ROIS = ("roi1", "roi2")


def distance(points: FeaturePoints, axis: str, p1: str, p2: str) -> float:
    """D_x or D_y of section 3.3.3: |p1.x - p2.x| or |p1.y - p2.y|, face pixels."""
    k = 0 if axis == "x" else 1
    return float(abs(points[p1][k] - points[p2][k]))


def angle(p1: np.ndarray, p2: np.ndarray, p3: np.ndarray) -> float:
    """The angle at p1 between p1->p2 and p1->p3, degrees (equation 5.2, Figure 5.24).

    Equation 5.2 is printed as arccos(cos(a.b / |a||b|)), which would return the absolute cosine,
    not an angle; the thesis's angles range to 360 (6.2.4), so the intended arccos(a.b / |a||b|),
    in degrees, is used. Coincident points give 0.
    """
    a, b = np.asarray(p2, float) - p1, np.asarray(p3, float) - p1
    na, nb = np.hypot(*a), np.hypot(*b)
    if na == 0 or nb == 0:
        return 0.0
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b) / (na * nb), -1.0, 1.0))))


@dataclass(frozen=True)
class Parameters:
    """Raw (unscaled) parameters of one face: names and values per type and ROI.

    values[type][roi] is a float vector ending with the wrinkle state as 0/1. canonical: the
    canonical face (emrec.canonical), the input of the single-phase emotion stage.
    """

    names: dict[str, dict[str, tuple[str, ...]]]
    values: dict[str, dict[str, np.ndarray]]
    canonical: CanonicalFace | None = None

    def vector(self, kind: str, roi: str, scaled: bool = True, averaged: bool = False) -> np.ndarray:
        """The SVM input of section 6.2.4: distances / 250 and angles / 360; the wrinkle state is
        0 or 1 scaled (0 or 250 / 360 unscaled, as the thesis stores it). `averaged` replaces each
        right/left pair by its mean (the thesis's "symmetric parameters" comparison)."""
        v = self.values[kind][roi].astype(np.float64).copy()
        scale = DISTANCE_SCALE if kind == "distances" else ANGLE_SCALE
        if scaled:
            v[:-1] /= scale
        else:
            v[-1] *= scale
        return average_symmetric(v, self.names[kind][roi]) if averaged else v

    def as_dict(self) -> dict[str, dict[str, float]]:
        """{type: {name: value}} with both ROIs together; wrinkle states as wrinkle_roi1/2."""
        out: dict[str, dict[str, float]] = {}
        for kind in PARAMETER_TYPES:
            d = {}
            for roi in ROIS:
                for n, v in zip(self.names[kind][roi], self.values[kind][roi]):
                    d[f"{n}_{roi}" if n == WRINKLE else n] = float(v)
            out[kind] = d
        return out


def extract_parameters(points: FeaturePoints, wrinkles: dict[str, int]) -> Parameters:
    """Distances (Table 5.2) and angles (equation 5.2) of both ROIs, with the wrinkle states."""
    names: dict[str, dict[str, tuple[str, ...]]] = {"distances": {}, "angles": {}}
    values: dict[str, dict[str, np.ndarray]] = {"distances": {}, "angles": {}}
    for roi in ROIS:
        w = float(wrinkles[roi])
        d = [distance(points, axis, a, b) for _, axis, a, b in DISTANCES[roi]]
        names["distances"][roi] = tuple(n for n, *_ in DISTANCES[roi]) + (WRINKLE,)
        values["distances"][roi] = np.array(d + [w])
        a = [angle(points[v], points[p2], points[p3]) for _, v, p2, p3 in ANGLES[roi]]
        names["angles"][roi] = tuple(n for n, *_ in ANGLES[roi]) + (WRINKLE,)
        values["angles"][roi] = np.array(a + [w])
    return Parameters(names, values)


def average_symmetric(vector: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """The ablation of 6.2.4: each right/left pair replaced by its mean (fewer parameters)."""
    index = {n: i for i, n in enumerate(names)}
    out, used = [], set()
    for i, n in enumerate(names):
        if i in used:
            continue
        pair = next((p for p in SYMMETRIC_PAIRS if n in p and all(m in index for m in p)), None)
        if pair:
            j, k = index[pair[0]], index[pair[1]]
            out.append((vector[j] + vector[k]) / 2)
            used.update((j, k))
        else:
            out.append(vector[i])
            used.add(i)
    return np.array(out)
