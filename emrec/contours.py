"""Contour-based feature detection (section 5.2.2): Canny + closing, findContours, permitted
contours (Algorithm 3), facial components and wrinkles."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .constants import COMPONENT_MIN_POINTS, DOMINANT_REACH, PERMITTED_SHARE, WRINKLE_MIN_POINTS
from .regions import REGIONS, ROI1_COMPONENTS, ROI2_COMPONENTS, Rect, Regions


@dataclass(frozen=True)
class EdgeOptions:
    """Edge detection of the ROIs. The thesis names Canny and closing but no numbers.

    blur : Gaussian kernel before Canny (0 = none). A light blur stops skin texture and JPEG
        blocks from becoming contours that merge with brows and lips.
    low, high : Canny's hysteresis thresholds on the equalised face (used as they are when
        edge_share is 0).
    closing : side of the square kernel of the morphological closing that links broken edges.
    edge_share : the high threshold is set per ROI so that this share of the permitted zone's
        pixels has a stronger gradient; low = low_ratio * high. The thesis "chose thresholds by
        experiments" on one database (5.2.2); fixed numbers fail on faces of other contrast (a
        face before a white background is dark after the global equalisation and gives almost
        no edges: most frl_london faces lost brows and mouth), a share adapts to each face.
    low_ratio : low / high (40 / 110 of the fixed thresholds).
    min_high : the high threshold never drops below this, so a flat ROI does not turn its noise into contours.
    """

    blur: int = 5
    low: int = 40
    high: int = 110
    closing: int = 3
    edge_share: float = 0.07
    low_ratio: float = 0.36
    min_high: float = 12.0


@dataclass(frozen=True)
class ContourResult:
    """Everything the contour step found on one face (face pixels).

    edges : {"roi1", "roi2"} Canny + closing images of each ROI (Figures 5.11, 5.12).
    contours : {"roi1", "roi2"} every contour of findContours, (N, 2) int arrays (Figures 5.13, 5.14).
    permitted : {"roi1", "roi2"} the contours Algorithm 3 keeps (Figures 5.15, 5.16).
    components : {component name: (N, 2) points} clipped to its zone (Figures 5.17, 5.18).
    wrinkle_contours : {"roi1", "roi2"} contours classified as wrinkles.
    wrinkles : {"roi1": 0/1, "roi2": 0/1} the wrinkle states (Table 5.4).
    regions : the zones used, division lines placed on this face.
    """

    edges: dict[str, np.ndarray]
    contours: dict[str, list[np.ndarray]]
    permitted: dict[str, list[np.ndarray]]
    components: dict[str, np.ndarray]
    wrinkle_contours: dict[str, list[np.ndarray]]
    wrinkles: dict[str, int]
    regions: Regions


def _thresholds(src: np.ndarray, options: EdgeOptions, zone: Rect | None) -> tuple[float, float]:
    """Canny's (low, high): fixed, or from the gradient of the zone (EdgeOptions.edge_share)."""
    if options.edge_share <= 0:
        return float(options.low), float(options.high)
    # The magnitude Canny itself thresholds: 3x3 Sobel, L1 norm.
    f = src.astype(np.float32)
    mag = np.abs(cv2.Sobel(f, cv2.CV_32F, 1, 0, ksize=3)) + np.abs(cv2.Sobel(f, cv2.CV_32F, 0, 1, ksize=3))
    if zone is not None:
        x, y, w, h = zone.as_int()
        y0, x0 = max(y, 0), max(x, 0)
        sub = mag[y0 : y + h, x0 : x + w]
        mag = sub if sub.size else mag
    high = max(float(np.percentile(mag, 100.0 * (1.0 - options.edge_share))), options.min_high)
    return options.low_ratio * high, high


def edge_map(roi: np.ndarray, options: EdgeOptions = EdgeOptions(), zone: Rect | None = None) -> np.ndarray:
    """OpenCV Canny, then morphological closing (Figures 5.11, 5.12).

    zone : the permitted zone in the ROI's own pixels, where adaptive thresholds are measured
        (hair and background outside it would otherwise set them).
    """
    src = cv2.GaussianBlur(roi, (options.blur, options.blur), 0) if options.blur > 1 else roi
    low, high = _thresholds(src, options, zone)
    edges = cv2.Canny(src, low, high)
    if options.closing > 1:
        kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (options.closing, options.closing))
        edges = cv2.morphologyEx(edges, cv2.MORPH_CLOSE, kernel)
    return edges


def find_contours(edges: np.ndarray, offset_y: int = 0) -> list[np.ndarray]:
    """Suzuki's boundary tracing (cv2.findContours), as (N, 2) arrays in face pixels.

    CHAIN_APPROX_NONE keeps every boundary pixel: the thesis lost points on contours approximated
    as straight lines (section 6.2.3, the lower lip), which extreme-point searches need. The point
    thresholds of section 5.2.2 then count boundary pixels.
    """
    found, _ = cv2.findContours(edges, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    out = []
    for c in found:
        pts = c.reshape(-1, 2).astype(np.int32)
        if offset_y:
            pts = pts + np.array([0, offset_y], dtype=np.int32)
        out.append(pts)
    return out


def permitted_contours(contours: list[np.ndarray], zone: Rect, share: float = PERMITTED_SHARE) -> list[np.ndarray]:
    """Algorithm 3: the contours with more than `share` of their points inside the zone.

    The thesis compares with `contours.size * 0.5`, the number of contours; the text ("the
    majority of its points") means the contour's own size, which is used here.
    """
    return [c for c in contours if np.count_nonzero(zone.contains(c)) > share * len(c)]


def _majority_in(contour: np.ndarray, zones: tuple[Rect, ...]) -> bool:
    inside = np.zeros(len(contour), dtype=bool)
    for z in zones:
        inside |= z.contains(contour)
    return np.count_nonzero(inside) > PERMITTED_SHARE * len(contour)


def _gap_row(edges: np.ndarray, x0: float, x1: float, lo: float, hi: float, reach: int = 18) -> float | None:
    """The row between two features: few edges on it, many within `reach` above and below.

    Used to place the brow / eye and nose / mouth division lines on this face rather than at a
    fixed half height: a fixed line cuts the eyes of faces whose eyes sit high in the Haar box and
    puts the upper lip among the nose (section 6.2.3). None where no row has edges on both sides.
    """
    rows = edges[:, int(x0) : int(x1)].astype(bool).sum(axis=1).astype(np.float64)
    best, best_score = None, 0.0
    for y in range(max(int(lo), reach), min(int(hi), len(rows) - reach)):
        above = rows[y - reach : y - 2].sum()
        below = rows[y + 3 : y + reach + 1].sum()
        score = min(above, below) - 3.0 * rows[y - 2 : y + 3].sum()
        if score > best_score:
            best, best_score = float(y), score
    return best


def adapt_regions(edges_face: np.ndarray, regions: Regions = REGIONS) -> Regions:
    """The regions with the brow / eye and nose / mouth lines moved to this face's gaps.

    The lines may move within +-8% of the face height of the thesis's half-zone lines
    (Figure 5.5); the ROI split and the permitted zones stay where the thesis puts them.
    """
    h = edges_face.shape[0]
    p1, p2 = regions.permitted["roi1"], regions.permitted["roi2"]
    band = 0.08 * h
    brow_eye = _gap_row(edges_face, p1.x, p1.x1, regions.brow_eye_y - band, regions.brow_eye_y + band)
    centre_w = 0.15 * edges_face.shape[1]
    nose_mouth = _gap_row(
        edges_face, regions.centre_x - centre_w, regions.centre_x + centre_w,
        regions.nose_mouth_y - band, regions.nose_mouth_y + band, reach=12,
    )
    return regions.with_lines(brow_eye or regions.brow_eye_y, nose_mouth or regions.nose_mouth_y)


def _touches_outer(name: str, piece: np.ndarray, zone: Rect) -> bool:
    """Does the piece reach the zone's side towards the face outline (or the brow zone's top)?

    The face outline, ears and hair at the temples and on the forehead enter the permitted zone
    from outside and run to its border; brows, eyes, nose and mouth lie inside it (Figure 5.5).
    Section 6.2.3: the outline became the outer eye corner and brow end, hair merged with brows.
    """
    x, y = piece[:, 0], piece[:, 1]
    side = 1.5
    if name.startswith("right_"):
        if x.min() <= zone.x + side:
            return True
    elif name.startswith("left_"):
        if x.max() >= zone.x1 - side:
            return True
    else:
        if x.min() <= zone.x + side or x.max() >= zone.x1 - side:
            return True
    return name.endswith("brow") and y.min() <= zone.y + side


def _component(name: str, parts: list[np.ndarray], regions: Regions) -> np.ndarray:
    """One facial component from the contour pieces clipped to its zone.

    The thesis takes every point of the zone (5.2.2); a zone also holds what lies beside the
    component: the nose bridge and under-eye folds in the eye zones, hair in the brow zones,
    smile folds and the chin in the mouth zone (6.2.3). Here the pieces reaching the zone's outer
    border are dropped (outline and hair), and the component is the dominant piece, the one of
    the largest horizontal extent (brows, eyes and lips are wide, folds and the nose bridge
    steep), with the pieces that overlap it horizontally and lie within its reach vertically.
    Where nothing is left the zone's points are used as the thesis does.
    """
    if not parts:
        return np.empty((0, 2), dtype=np.int32)
    zone = regions.components[name]
    inner = [p for p in parts if not _touches_outer(name, p, zone)] or parts
    if name == "nose":
        return np.vstack(inner)
    extent = [int(p[:, 0].max() - p[:, 0].min()) for p in inner]
    main = inner[int(np.argmax(extent))]
    x0, x1 = main[:, 0].min(), main[:, 0].max()
    y0, y1 = main[:, 1].min(), main[:, 1].max()
    reach = DOMINANT_REACH * (x1 - x0)
    keep = [
        p for p in inner
        if p[:, 0].min() <= x1 and p[:, 0].max() >= x0 and p[:, 1].min() <= y1 + reach and p[:, 1].max() >= y0 - reach
    ]
    return np.vstack(keep)


def _shifted(zone: Rect, dy: float) -> Rect:
    return Rect(zone.x, zone.y - dy, zone.w, zone.h)


def detect_contours(
    face_grey: np.ndarray, regions: Regions = REGIONS, options: EdgeOptions = EdgeOptions(), adaptive: bool = True
) -> ContourResult:
    """Run section 5.2.2's contour steps on a normalised 270x300 face.

    adaptive : place the component division lines at this face's gaps (adapt_regions); False
        keeps the thesis's fixed lines.
    """
    split = int(round(regions.split_y))
    rois = {"roi1": (face_grey[:split], 0), "roi2": (face_grey[split:], split)}
    edges = {
        roi: edge_map(pixels, options, _shifted(regions.permitted[roi], offset)) for roi, (pixels, offset) in rois.items()
    }
    if adaptive:
        regions = adapt_regions(np.vstack([edges["roi1"], edges["roi2"]]), regions)
    contours, permitted, wrinkle_contours, wrinkles = {}, {}, {}, {}
    components: dict[str, list[np.ndarray]] = {name: [] for name in regions.components}
    for roi, (pixels, offset) in rois.items():
        contours[roi] = find_contours(edges[roi], offset)
        permitted[roi] = permitted_contours(contours[roi], regions.permitted[roi])
        zones = regions.wrinkles[roi]
        # Wrinkles: over 40 points and located in a wrinkle zone; they are not components.
        wrinkle_contours[roi] = [c for c in contours[roi] if len(c) > WRINKLE_MIN_POINTS and _majority_in(c, zones)]
        wrinkles[roi] = int(bool(wrinkle_contours[roi]))
        wrinkle_ids = {id(c) for c in wrinkle_contours[roi]}
        # Components: permitted contours of over nine points, split point by point at the
        # half-height and centre lines into brows / eyes or nose / mouth (Figures 5.6, 5.7).
        for c in permitted[roi]:
            if len(c) <= COMPONENT_MIN_POINTS or id(c) in wrinkle_ids:
                continue
            for name in ROI1_COMPONENTS if roi == "roi1" else ROI2_COMPONENTS:
                inside = c[regions.components[name].contains(c)]
                if len(inside):
                    components[name].append(inside)
    merged = {name: _component(name, parts, regions) for name, parts in components.items()}
    return ContourResult(edges, contours, permitted, merged, wrinkle_contours, wrinkles, regions)
