"""Contour-based feature detection (section 5.2.2): Canny + closing, findContours, permitted
contours (Algorithm 3), facial components and wrinkles."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .constants import (
    BORDER_TRIM, COMPONENT_MIN_POINTS, COMPONENT_MIN_WIDTH, FACE_WIDTH, DOMINANT_REACH, LIP_GAP, MOUTH_HALF_WIDTH, NASOLABIAL_MIN_HEIGHT,
    PERMITTED_SHARE, WRINKLE_MIN_POINTS, LIP_BAND, MIN_LIP_WIDTH,
)
from .errors import StepError
from .regions import REGIONS, ROI1_COMPONENTS, ROI2_COMPONENTS, Rect, Regions

if TYPE_CHECKING:  # points builds on this module: imported for the annotation only
    from .points import FeaturePoints


@dataclass(frozen=True)
class EdgeOptions:
    """Edge detection of the ROIs. The thesis names Canny and closing but no numbers.

    blur : Gaussian kernel before Canny (0 = none). A light blur stops skin texture and JPEG
        blocks from becoming contours that merge with brows and lips. 7 rather than 5: pores,
        stubble and the commissure's shadow no longer join the lips and lids (mouth corners
        nearer dlib's on taiwanese). With the fallback below: taiwanese accuracy by distances
        36.04% -> 36.95% (3 seeds), ROI1 AU 26.5% -> 29.8%, failures 19 -> 13; frl_london NME
        0.123 -> 0.110 (6 of 102 fail rather than 3: faint eyes fade). 7 without the fallback
        36.23% (and wrong mouths on faint lips), 3 NME 0.145, 9 accuracy 34.84%.
    blur_roi2 : ROI2's kernel where it differs from blur (None: the same). 7 in ROI1 and 5 in
        ROI2 kept the ROI1 gain but lost emotion accuracy (35.20%): ROI2 gains most from 7.
    fallback_blur_roi2 : ROI2's kernel for a second pass where the first pass's lips are
        doubtful (detect_contours); 0 = none.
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
    roi2_passes : (blur, closing) of further ROI2 passes; the points are the median of every
        pass's points (ContourResult.passes, points.contour_points). Not in the thesis's words,
        which take the median of the corresponding parameters of the two facial halves "to avoid
        detecting errors" (5.2.2); here the median is over edge passes: a lip, lip corner or nose
        edge that one pass loses, or merges with a fold or shadow, is outvoted by the two others.
        Taiwanese accuracy by distances (3 seeds / 10 seeds), with the first pass's blur 7 and
        closing 3: none 38.10% / 37.60%; blurs 5 and 9 (closing 3) 39.00% / 38.79%; (5, 5) and
        (9, 1), the lighter blur with the larger closing and the stronger without one, 39.42% / 40.13% (by
        angles 36.03% -> 38.84%, 10 seeds); ROI2 points against dlib's on taiwanese 0.095 ->
        0.089 NME. Blurs 3, 5, 9, 11 erred less against dlib (0.087) but gave 37.85% (3 seeds);
        choosing one pass by a plausibility score 37.6-38.6%; the wrinkle state by a majority
        of the passes 38.94% (3 seeds; the first pass's is kept).
    tail_blur, tail_share, tail_from : a second Canny over the brows' outer parts (from tail_from
        of the face width either side of the centre line out to the brow zones' sides, above the
        brow / eye line), blur tail_blur, its high threshold at the tail_share of that zone's
        pixels, its edges or'ed into ROI1's (0 = none). A brow's tail fades into the skin: only
        12% of frl_london's manual outer brow ends had an edge pixel within 3 px at ROI1's own
        thresholds. The division lines are placed on ROI1's own edges first, so the extra edges
        move no line (an earlier whole-zone attempt moved them and lost the eyes); where the
        brows then fail points.roi1_points's checks (a tail joined to a lid crease puts the brow
        "not above the eye") the pass is redone without them (_tails_kept). Outer brow ends on
        the 97 frl_london faces measured either way 0.198 / 0.155 -> 0.149 / 0.107 of the
        inter-ocular distance, all 19 points 0.1043 -> 0.0980; against dlib's on taiwanese
        0.0920 -> 0.0904, failing faces 5 -> 3 of 1,222 (docs/points.md, "Seventh session").
        Blur 7 / 11 / 15: frl_london 0.0979 / 0.0993 / 0.0996, taiwanese (a third) 0.0901 /
        0.0892 / 0.0897 against 9's 0.0894 (11 and over: more failures); shares 0.07-0.2 and
        tail_from 0.15-0.25 no better on both.
    """

    blur: int = 7
    blur_roi2: int | None = None
    fallback_blur_roi2: int = 5
    roi2_passes: tuple[tuple[int, int], ...] = ((5, 5), (9, 1))
    low: int = 40
    high: int = 110
    closing: int = 3
    edge_share: float = 0.07
    low_ratio: float = 0.36
    min_high: float = 12.0
    tail_blur: int = 9
    tail_share: float = 0.12
    tail_from: float = 0.2


@dataclass(frozen=True)
class ContourResult:
    """Everything the contour step found on one face (face pixels).

    edges : {"roi1", "roi2"} Canny + closing images of each ROI (Figures 5.11, 5.12).
    contours : {"roi1", "roi2"} every contour of findContours, (N, 2) int arrays (Figures 5.13, 5.14).
    permitted : {"roi1", "roi2"} the contours Algorithm 3 keeps (Figures 5.15, 5.16).
    components : {component name: (N, 2) points} clipped to its zone (Figures 5.17, 5.18);
        empty where detect_contours stopped at the wrinkles (components=False).
    wrinkle_contours : {"roi1", "roi2"} contours classified as wrinkles.
    wrinkles : {"roi1": 0/1, "roi2": 0/1} the wrinkle states (Table 5.4).
    regions : the zones used, division lines placed on this face.
    sources : {component name: indices (in contours[roi]) of the contours its main piece comes from}.
    passes : the further ROI2 passes (EdgeOptions.roi2_passes), each a whole result with
        the same ROI1; points.contour_points takes the median of their points and this one's.
    located : this pass's 19 points (points.FeaturePoints) where the lip check of
        detect_contours already located them, so that points.contour_points doesn't again;
        None where it didn't or they failed.
    """

    edges: dict[str, np.ndarray]
    contours: dict[str, list[np.ndarray]]
    permitted: dict[str, list[np.ndarray]]
    components: dict[str, np.ndarray]
    wrinkle_contours: dict[str, list[np.ndarray]]
    wrinkles: dict[str, int]
    regions: Regions
    sources: dict[str, frozenset[int]] = field(default_factory=dict)
    passes: tuple[ContourResult, ...] = ()
    located: FeaturePoints | None = field(default=None, compare=False, repr=False)


def _thresholds(src: np.ndarray, options: EdgeOptions, zone: Rect | None) -> tuple[float, float]:
    """Canny's (low, high): fixed, or from the gradient of the zone (EdgeOptions.edge_share)."""
    if options.edge_share <= 0:
        return float(options.low), float(options.high)
    # The magnitude Canny itself thresholds: 3x3 Sobel, L1 norm (integers up to 2040).
    if zone is not None:
        x, y, w, h = zone.as_int()
        # One pixel of margin so the Sobel kernel sees the zone's neighbours.
        sub = src[max(y - 1, 0) : y + h + 1, max(x - 1, 0) : x + w + 1]
        src = sub if sub.size else src
    dx = cv2.Sobel(src, cv2.CV_16S, 1, 0, ksize=3)
    dy = cv2.Sobel(src, cv2.CV_16S, 0, 1, ksize=3)
    mag = (np.abs(dx) + np.abs(dy)).ravel()  # at most 2 x 1020: int16 holds it
    # The largest t with more than edge_share of the pixels at magnitude >= t: the k-th largest
    # magnitude, k = floor(edge_share * n) + 1 (a partial sort, a third of a histogram's time).
    k = int(options.edge_share * mag.size) + 1
    high = max(float(np.partition(mag, mag.size - k)[mag.size - k]) if k <= mag.size else 0.0, options.min_high)
    # Only ever lower the fixed thresholds: a face of ordinary contrast keeps the numbers the
    # thesis's experiments chose (raising them on high-contrast faces lost taiwanese accuracy).
    if high >= options.high:
        return float(options.low), float(options.high)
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
    # findContours shifts the points itself (its offset), so each contour is a view, not a copy.
    found, _ = cv2.findContours(edges, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE, offset=(0, int(offset_y)))
    return [c.reshape(-1, 2) for c in found]


def permitted_contours(contours: list[np.ndarray], zone: Rect, share: float = PERMITTED_SHARE) -> list[np.ndarray]:
    """Algorithm 3: the contours with more than `share` of their points inside the zone.

    The thesis compares with `contours.size * 0.5`, the number of contours; the text ("the
    majority of its points") means the contour's own size, which is used here.
    """
    return [c for c in contours if np.count_nonzero(zone.contains(c)) > share * len(c)]


def _row_counts(edges: np.ndarray) -> np.ndarray:
    """The number of edge (non-zero) pixels of each row, as floats. OpenCV's row sums of the
    0/255 mask: a few times faster than numpy's count_nonzero along an axis (3 calls a pass)."""
    if edges.size == 0:
        return np.zeros(edges.shape[0])
    mask = cv2.compare(edges, 0, cv2.CMP_GT)
    return cv2.reduce(mask, 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S).ravel() / 255.0


def _gap_row(edges: np.ndarray, x0: float, x1: float, lo: float, hi: float, reach: int = 18) -> float | None:
    """The row between two features: few edges on it, many within `reach` above and below.

    Used to place the brow / eye and nose / mouth division lines on this face rather than at a
    fixed half height: a fixed line cuts the eyes of faces whose eyes sit high in the Haar box and
    puts the upper lip among the nose (section 6.2.3). None where no row has edges on both sides.
    """
    rows = _row_counts(edges[:, int(x0) : int(x1)])
    cum = np.concatenate(([0.0], np.cumsum(rows)))  # cum[a] = rows[:a].sum()
    ys = np.arange(max(int(lo), reach), min(int(hi), len(rows) - reach))
    if len(ys) == 0:
        return None
    above = cum[ys - 2] - cum[ys - reach]
    below = cum[ys + reach + 1] - cum[ys + 3]
    score = np.minimum(above, below) - 3.0 * (cum[ys + 3] - cum[ys - 2])
    i = int(np.argmax(score))  # the first of equal scores, as the row-by-row search
    return float(ys[i]) if score[i] > 0 else None


def _densest_edge_row(edges: np.ndarray, x0: float, x1: float, lo: float, hi: float) -> float:
    """The row of most edge pixels (smoothed over 5 rows) between lo and hi: the mouth's lip line."""
    rows = _row_counts(edges[int(lo) : int(hi), int(x0) : int(x1)])
    smooth = np.convolve(rows, np.ones(5), mode="same")
    return float(int(lo) + int(np.argmax(smooth)))


def adapt_regions(edges_face: np.ndarray, regions: Regions = REGIONS, brow_eye_y: float | None = None) -> Regions:
    """The regions with the brow / eye and nose / mouth lines moved to this face's gaps.

    The lines may move within +-8% of the face height of the thesis's half-zone lines
    (Figure 5.5); the ROI split and the permitted zones stay where the thesis puts them.
    The nose / mouth gap is searched above the mouth only: the mouth is the widest horizontal
    feature of ROI2, its lip line the row of most edges; a gap below it (between the lips of an
    open mouth, or the lower lip and the chin) would put the upper lip among the nose, the
    thesis's error on 9.15 (section 6.2.3).
    brow_eye_y : the brow / eye line where it is known already (a further ROI2 pass keeps the
        first pass's, _detect_contours): only the nose / mouth line is searched.
    """
    h, w = edges_face.shape
    p1, p2 = regions.permitted["roi1"], regions.permitted["roi2"]
    band = 0.08 * h
    brow_eye = brow_eye_y if brow_eye_y is not None else _gap_row(
        edges_face, p1.x, p1.x1, regions.brow_eye_y - band, regions.brow_eye_y + band)
    centre_w = 0.15 * w
    lip_line = _densest_edge_row(
        edges_face, regions.centre_x - MOUTH_HALF_WIDTH * w, regions.centre_x + MOUTH_HALF_WIDTH * w,
        regions.nose_mouth_y - band, p2.y1,
    )
    nose_mouth = _gap_row(
        edges_face, regions.centre_x - centre_w, regions.centre_x + centre_w,
        regions.nose_mouth_y - band, min(regions.nose_mouth_y + band, lip_line - LIP_GAP), reach=12,
    )
    return regions.with_lines(brow_eye or regions.brow_eye_y, nose_mouth or regions.nose_mouth_y)


def _touches_outer(name: str, box: tuple[int, int, int, int], zone: Rect) -> bool:
    """Does the piece (bounding box x, y, x1, y1) reach a side of its zone, or the brow zone's top?

    The face outline, ears and hair at the temples and on the forehead enter the permitted zone
    from outside and run to its border; brows and eyes lie inside it (Figure 5.5). At the centre
    line a piece that reaches it is the nose bridge or the frown between the brows: no eye and
    (but for its contour running on across) no brow reaches the face's middle. Section 6.2.3:
    the outline became the outer eye corner and brow end, hair merged with the brows, shadow
    between the brows and eyes shifted the inner points.
    """
    x0, y0, x1, _ = box
    side = 1.5
    if x0 <= zone.x + side or x1 >= zone.x1 - side:
        return True
    return name.endswith("brow") and y0 <= zone.y + side


def _box(piece: np.ndarray) -> tuple[int, int, int, int]:
    x, y, w, h = cv2.boundingRect(piece)
    return x, y, x + w - 1, y + h - 1


def _component(name: str, parts: list[tuple[int, np.ndarray]], regions: Regions) -> tuple[np.ndarray, frozenset[int]]:
    """One brow or eye from the contour pieces clipped to its zone (nose and mouth: _components).

    The thesis takes every point of the zone (5.2.2); a zone also holds what lies beside the
    component: the nose bridge and under-eye folds in the eye zones, hair in the brow zones
    (6.2.3). For brows and eyes the pieces reaching the zone's outer border are dropped (outline
    and hair), and the component is the dominant piece, the one of the largest horizontal extent
    (brows and eyes are wide, folds and the nose bridge steep), with the pieces that overlap it
    horizontally and lie within DOMINANT_REACH of its width above or below it. Where every piece
    touches the border the zone's points are used as the thesis does.
    """
    if not parts:
        return np.empty((0, 2), dtype=np.int32), frozenset()
    sources = [i for i, _ in parts]
    pieces = [p for _, p in parts]
    zone = regions.components[name]
    boxes = [_box(p) for p in pieces]
    inner = [i for i, b in enumerate(boxes) if not _touches_outer(name, b, zone)]
    if not inner or max(boxes[i][2] - boxes[i][0] for i in inner) < COMPONENT_MIN_WIDTH * FACE_WIDTH:
        # No piece inside the zone is wide enough to be the feature: the brow or eye itself runs
        # to the border (a brow joined to the frown lines at the centre, lid creases of a
        # squinting eye running out to the face outline, section 6.2.3). Drop only the points
        # near the border, where the outline, the nose bridge and the frown lie, and keep the rest
        # of every piece; the widest remainder is then the feature.
        trimmed = _trimmed(name, pieces, zone)
        if any(len(p) for p in trimmed):
            keep_src = [(s, p) for s, p in zip(sources, trimmed) if len(p)]
            sources, pieces = [s for s, _ in keep_src], [p for _, p in keep_src]
            boxes = [_box(p) for p in pieces]
            inner = list(range(len(pieces)))
    inner = inner or list(range(len(pieces)))
    main = max(inner, key=lambda i: boxes[i][2] - boxes[i][0])
    x0, y0, x1, y1 = boxes[main]
    reach = DOMINANT_REACH * (x1 - x0)
    keep = [
        i for i in inner
        if boxes[i][0] <= x1 and boxes[i][2] >= x0 and boxes[i][1] <= y1 + reach and boxes[i][3] >= y0 - reach
    ]
    return np.vstack([pieces[i] for i in keep]), frozenset(sources[i] for i in keep)


def _trimmed(name: str, pieces: list[np.ndarray], zone: Rect) -> list[np.ndarray]:
    """The pieces without their points within BORDER_TRIM of the zone's sides (and of a brow
    zone's top): what _touches_outer tests, as a margin to cut off rather than a reason to drop."""
    m = BORDER_TRIM * FACE_WIDTH
    out = []
    for p in pieces:
        ok = (p[:, 0] > zone.x + m) & (p[:, 0] < zone.x1 - m)
        if name.endswith("brow"):
            ok &= p[:, 1] > zone.y + m
        out.append(p[ok])
    return out


def _components(
    contours: dict[str, list[np.ndarray]], candidates: dict[str, tuple[np.ndarray, ...]], regions: Regions
) -> dict[str, tuple[np.ndarray, frozenset[int]]]:
    """Every component from the used contours (indices into contours[roi]) of each ROI, split
    point by point at the division lines (the brow / eye one sloping down at the sides,
    Regions.brow_eye_line) and the centre line into brows / eyes or nose / mouth (Figures 5.6,
    5.7)."""
    parts: dict[str, list[tuple[int, np.ndarray]]] = {name: [] for name in ROI1_COMPONENTS}
    whole: dict[str, tuple[np.ndarray, frozenset[int]]] = {}
    for roi, (pts, sizes, starts, used) in candidates.items():
        # The used contours' points, each with the index of its contour; a component's pieces are
        # the runs of its zone's points of one contour, in the contour's order.
        owner = np.repeat(np.arange(len(sizes)), sizes)
        is_used = np.zeros(len(sizes), dtype=bool)
        is_used[used] = True
        keep = is_used[owner]
        used_pts, used_owner = pts[keep], owner[keep]
        names = ROI1_COMPONENTS if roi == "roi1" else ROI2_COMPONENTS
        for name, mask in regions.component_masks(names, used_pts).items():
            sel = np.flatnonzero(mask)
            if not len(sel):
                continue
            who = used_owner[sel]
            if name in ROI2_COMPONENTS:
                # Nose and mouth keep the thesis's whole zone, its points in the contours' order: the
                # widest piece of the mouth zone was no better a mouth on taiwanese (the lower lip
                # of an open mouth is a piece of its own).
                whole[name] = (used_pts[sel], frozenset(np.unique(who).tolist()))
                continue
            cuts = np.flatnonzero(np.diff(who)) + 1
            parts[name].extend(zip(who[np.concatenate(([0], cuts))].tolist(), np.split(used_pts[sel], cuts)))
    empty = (np.empty((0, 2), dtype=np.int32), frozenset())
    return {name: _component(name, parts[name], regions) if name in parts else whole.get(name, empty)
            for name in regions.components}


def _shifted(zone: Rect, dy: float) -> Rect:
    return Rect(zone.x, zone.y - dy, zone.w, zone.h)


def _lip_band_width(mouth: np.ndarray) -> float:
    """Width of the mouth's points within LIP_BAND rows of its densest row (smoothed over 5):
    what points.contour_points measures the mouth corners on."""
    if len(mouth) == 0:
        return 0.0
    ys = mouth[:, 1].astype(int)
    smooth = np.convolve(np.bincount(ys - ys.min()), np.ones(5), mode="same")
    line = ys.min() + int(np.argmax(smooth))
    band = mouth[np.abs(mouth[:, 1] - line) <= LIP_BAND]
    return float(np.ptp(band[:, 0])) if len(band) else 0.0


def detect_contours(
    face_grey: np.ndarray, regions: Regions = REGIONS, options: EdgeOptions = EdgeOptions(), adaptive: bool = True,
    components: bool = True,
) -> ContourResult:
    """Run section 5.2.2's contour steps on a normalised 270x300 face.

    adaptive : place the component division lines at this face's gaps (adapt_regions); False
        keeps the thesis's fixed lines.
    components : False stops at the wrinkles (Table 5.4), for a backend whose feature points
        come from elsewhere (the landmark backend): one pass of the edges and contours of each
        ROI, no components (ContourResult.components is empty), no lip check and no further ROI2
        passes, which all serve the contour points only. The wrinkle zones are fixed (Figure 5.8),
        so the wrinkle states are the first pass's of components=True without its fallback and
        its brow tails.
    Where the ROI2 blur leaves doubtful lips (_check_lips: faint lips fade under it), ROI2 is
    run again with options.fallback_blur_roi2, kept where its lips are not doubtful.
    ROI2 is then run with each of options.roi2_passes (ContourResult.passes), ROI1's results
    reused: the points are the median of the passes' (points.contour_points).
    """
    if not components:
        return _detect_contours(face_grey, regions, options, False, components=False)
    result, upper = _detect_contours(face_grey, regions, options, adaptive), None
    if options.tail_blur:
        result, upper = _tails_kept(face_grey, regions, options, adaptive, result)
    first = result
    fallback = options.fallback_blur_roi2
    if fallback and fallback != (options.blur_roi2 or options.blur):
        doubtful, located = _check_lips(result, upper)
        if doubtful:
            again = _detect_contours(face_grey, regions, replace(options, blur_roi2=fallback), adaptive, first)
            doubtful_again, located_again = _check_lips(again, upper)
            if not doubtful_again:
                result, located = again, located_again
        result = replace(result, located=located)
    if options.roi2_passes:
        passes = tuple(
            _detect_contours(face_grey, regions, replace(options, blur_roi2=b, closing=k), adaptive, first)
            for b, k in options.roi2_passes
        )
        result = replace(result, passes=passes)
    return result


def _with_brow_tails(roi1: np.ndarray, edges: np.ndarray, regions: Regions, options: EdgeOptions) -> np.ndarray:
    """ROI1's edges with the edges of a blurrier, lower-threshold Canny or'ed in over the brows'
    outer parts (EdgeOptions.tail_blur), above the brow / eye line already placed on ROI1's own
    edges, then closed again so that a tail links to its brow."""
    out = edges.copy()
    h, w = edges.shape
    margin = options.tail_blur // 2 + 2
    tail = replace(options, edge_share=options.tail_share)
    for name in ("right_brow", "left_brow"):
        z = regions.components[name]
        if name == "right_brow":
            x0, x1 = z.x, regions.centre_x - options.tail_from * FACE_WIDTH
        else:
            x0, x1 = regions.centre_x + options.tail_from * FACE_WIDTH, z.x1
        xs = np.arange(int(np.ceil(x0)), int(np.floor(x1)) + 1)
        if len(xs) < 2:
            continue  # tail_from reaches past the brow zone: no outer part
        line = regions.brow_eye_line(xs)
        y0, y1 = int(np.ceil(z.y)), min(int(np.floor(line.max())), h - 1)
        if y1 <= y0:
            continue
        # The blur and Canny run on the zone and a margin only (a fifth of ROI1).
        cx0, cy0 = max(xs[0] - margin, 0), max(y0 - margin, 0)
        crop = roi1[cy0 : min(y1 + margin, h - 1) + 1, cx0 : min(xs[-1] + margin, w - 1) + 1]
        src = cv2.GaussianBlur(crop, (options.tail_blur, options.tail_blur), 0)
        zone = Rect(xs[0] - cx0, y0 - cy0, xs[-1] - xs[0], y1 - y0)
        e = cv2.Canny(src, *_thresholds(src, tail, zone))
        sub = e[y0 - cy0 : y1 - cy0 + 1, xs[0] - cx0 : xs[-1] - cx0 + 1]
        above = np.arange(y0, y1 + 1)[:, None] <= line[None, :]  # above the sloped line only
        target = out[y0 : y1 + 1, xs[0] : xs[-1] + 1]
        target[above & (sub > 0)] = 255
    if options.closing > 1:
        kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (options.closing, options.closing))
        out = cv2.morphologyEx(out, cv2.MORPH_CLOSE, kernel)
    return out


def _tails_kept(face_grey: np.ndarray, regions: Regions, options: EdgeOptions, adaptive: bool, result: ContourResult):
    """(result, ROI1 points): the result with the brow tails (EdgeOptions.tail_blur) where its brow
    and eye points pass points.roi1_points's checks, else the pass redone without them and None
    (a tail that joins a lid crease or the eye makes the brow "not above the eye")."""
    from .points import roi1_points  # points builds on this module

    try:
        return result, roi1_points(result.components)
    except StepError:
        return _detect_contours(face_grey, regions, replace(options, tail_blur=0), adaptive), None


def _check_lips(result: ContourResult, upper: dict[str, np.ndarray] | None = None):
    """(doubtful, points): doubtful where the lips are narrower than a mouth, or there is no nose
    above the upper lip (the upper lip counted among the nose, section 6.2.3), or the feature
    points fail (points.contour_points); points where they were located and didn't fail, else None.
    upper : the ROI1 points where they are located already (points.roi1_points); else they are
        located here."""
    from .points import FeaturePoints, roi1_points, roi2_points  # points builds on this module

    if _lip_band_width(result.components["mouth"]) < MIN_LIP_WIDTH * FACE_WIDTH:
        return True, None
    try:
        upper = roi1_points(result.components) if upper is None else upper
        p = FeaturePoints.from_located({**upper, **roi2_points(result.components)})
    except StepError:
        return True, None
    return bool(p["9.15"][1] >= p["8.1"][1]), p


def _detect_contours(
    face_grey: np.ndarray, regions: Regions, options: EdgeOptions, adaptive: bool, first: ContourResult | None = None,
    components: bool = True,
) -> ContourResult:
    """One pass of the contour steps. first: an earlier pass whose ROI1 is reused (its edges,
    contours, permitted contours and wrinkles), for a further ROI2 pass of other ROI2 options;
    ROI1's rules do not depend on ROI2, so that redoing them would give the same.
    components: False stops at the wrinkles (detect_contours)."""
    split = int(round(regions.split_y))
    rois = {"roi1": (face_grey[:split], 0), "roi2": (face_grey[split:], split)}
    edges = {
        roi: edge_map(pixels, options if roi == "roi1" or options.blur_roi2 is None else replace(options, blur=options.blur_roi2),
                      _shifted(regions.permitted[roi], offset))
        for roi, (pixels, offset) in rois.items()
        if roi == "roi2" or first is None
    }
    if first is not None:
        edges = {"roi1": first.edges["roi1"], **edges}
    fixed = regions
    if adaptive:
        # A further pass keeps the first pass's brow / eye line: the same ROI1 edges give the same
        # line, and where a brow was missing the first pass went back to the fixed one (below).
        regions = adapt_regions(np.vstack([edges["roi1"], edges["roi2"]]), regions,
                                None if first is None else first.regions.brow_eye_y)
    if first is None and options.tail_blur and components:
        edges["roi1"] = _with_brow_tails(rois["roi1"][0], edges["roi1"], regions, options)
    contours, permitted, wrinkle_contours, wrinkles = {}, {}, {}, {}
    candidates: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
    for roi, (pixels, offset) in rois.items():
        if roi == "roi1" and first is not None:
            contours[roi], permitted[roi] = first.contours[roi], first.permitted[roi]
            wrinkle_contours[roi], wrinkles[roi] = first.wrinkle_contours[roi], first.wrinkles[roi]
            continue
        found = contours[roi] = find_contours(edges[roi], offset)
        if not found:
            permitted[roi], wrinkle_contours[roi], wrinkles[roi] = [], [], 0
            continue
        # Every zone test is done once on all points of the ROI, then counted per contour
        # (the same tests as Algorithm 3 per contour, a few times faster).
        pts = np.concatenate(found)
        sizes = np.array([len(c) for c in found])
        starts = np.concatenate(([0], np.cumsum(sizes)[:-1]))
        def share_in(mask: np.ndarray) -> np.ndarray:
            return np.add.reduceat(mask.astype(np.int32), starts) > PERMITTED_SHARE * sizes
        is_permitted = share_in(regions.permitted[roi].contains(pts))
        permitted[roi] = [c for c, ok in zip(found, is_permitted) if ok]
        in_wrinkle_zone = np.zeros(len(pts), dtype=bool)
        for z in regions.wrinkles[roi]:
            in_wrinkle_zone |= z.contains(pts)
        # Wrinkles: over 40 points and located in a wrinkle zone; they are not components.
        is_wrinkle = (sizes > WRINKLE_MIN_POINTS) & share_in(in_wrinkle_zone)
        if roi == "roi2":
            # The nasolabial furrow of AU9/AU10 and the smile (Table 5.4) runs down beside the
            # nose for several face pixels; a compact contour of 40 points there is skin texture, a
            # mole or the nose wing (section 6.2.3's birthmark), which fired on 40% of neutral faces.
            height = np.maximum.reduceat(pts[:, 1], starts) - np.minimum.reduceat(pts[:, 1], starts)
            is_wrinkle &= height >= NASOLABIAL_MIN_HEIGHT
        wrinkle_contours[roi] = [c for c, w in zip(found, is_wrinkle) if w]
        wrinkles[roi] = int(bool(wrinkle_contours[roi]))
        if not components:
            continue
        # Components: permitted contours of over nine points, split point by point at the
        # half-height and centre lines into brows / eyes or nose / mouth (Figures 5.6, 5.7).
        used = np.flatnonzero(is_permitted & ~is_wrinkle & (sizes > COMPONENT_MIN_POINTS))
        candidates[roi] = (pts, sizes, starts, used)
    if not components:
        return ContourResult(edges, contours, permitted, {}, wrinkle_contours, wrinkles, regions, {})
    built = _components(contours, candidates, regions)
    if first is not None:
        # ROI1's components are the first pass's, as its brow / eye line (above): there are no
        # ROI1 candidates in this pass, only ROI2's are built.
        built.update({name: (first.components[name], first.sources[name]) for name in ROI1_COMPONENTS})
    if first is None and adaptive and regions.brow_eye_y != fixed.brow_eye_y and any(
        len(built[b][0]) == 0 or np.ptp(built[b][0][:, 0]) < COMPONENT_MIN_WIDTH * FACE_WIDTH for b in ("right_brow", "left_brow")
    ):
        # A brow missing above the adapted line: where brows and eyes nearly touch (lowered
        # brows) the clearest gap is the forehead's above the brows, which puts them among the
        # eyes. The thesis's half-zone line (Figure 5.5) is then used for this face (the brow tails
        # stay those found above the adapted line).
        regions = regions.with_lines(fixed.brow_eye_y, regions.nose_mouth_y)
        built = _components(contours, candidates, regions)
    merged = {name: pts for name, (pts, _) in built.items()}
    sources = {name: src for name, (_, src) in built.items()}
    return ContourResult(edges, contours, permitted, merged, wrinkle_contours, wrinkles, regions, sources)
