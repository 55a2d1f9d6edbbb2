"""The canonical face: the face warped so that its eye centres and nose base sit at fixed spots.

Not in the thesis; the input of the emotion stages beyond it (emrec.emotion). The thesis's
270x300 normalisation stretches the Haar box, so a face's proportions in it depend on the box and
on how the image was made: the taiwanese images are squeezed vertically (their vertical
distances, in eye distances, are ~0.75 of the frl_london faces'), and a classifier trained on them
reads every London face as surprised. Three anchors (both eye centres and the nose base, rigid
parts that expressions hardly move) fix an affine map that undoes roll, scale and such a squeeze,
so that what is left in the points and the texture is the expression.

Works with the 19 MPEG-4 points of either backend; the landmark backend adds its 68 points, which
also place the wrinkle zones' jets and the shape-free face (the end of this module).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from . import jsonarrays
from .acquisition import area_shrink
from .points import POINT_IDS

#: Side of the canonical face image, pixels.
CANONICAL_SIZE = 128
#: Where the anchors go, as shares of the side: the eye centres 0.36 sides apart, and the nose base
#: 0.70 eye distances below them (the median of the 102 frl_london neutral faces, whose images keep
#: their true proportions), which leaves room for the chin.
CANONICAL_ANCHORS = np.array([[0.32, 0.28], [0.68, 0.28], [0.50, 0.28 + 0.70 * 0.36]]) * CANONICAL_SIZE
#: Inter-ocular distance in the canonical face, pixels (the unit of the shape features).
CANONICAL_IOD = 0.36 * CANONICAL_SIZE
#: HOG of the canonical face: 8x8-pixel cells, 2x2-cell blocks, 9 orientations (Dalal and Triggs).
HOG = dict(win_size=(CANONICAL_SIZE, CANONICAL_SIZE), block_size=(16, 16), block_stride=(8, 8), cell_size=(8, 8), nbins=9)
#: Gabor jets at the points (the classic expression features of Lyons et al. 1998 and Zhang et al.
#: 1998): 5 wavelengths in half-octave steps from 4 px (the finest furrow the 128 px face
#: shows) to 16 px (a brow or lip), 8 orientations, sigma 0.56 wavelengths (about one
#: octave of bandwidth), in a 31x31 window.
GABOR = dict(wavelengths=(4.0, 5.66, 8.0, 11.3, 16.0), orientations=8, sigma_per_wavelength=0.56, half=15)

#: MPEG-4 points and their mirror images (a face flipped left to right), for training on mirrored
#: faces: an expression of the right half is the same expression of the left half.
MPEG4_MIRROR = {"4.1": "4.2", "4.3": "4.4", "4.5": "4.6", "3.1": "3.2", "3.3": "3.4", "3.7": "3.12", "3.8": "3.11",
                "8.3": "8.4", "8.1": "8.1", "8.2": "8.2", "9.15": "9.15"}
MPEG4_MIRROR.update({v: k for k, v in MPEG4_MIRROR.items()})
#: The same for dlib's 68 iBUG points.
IBUG_MIRROR = np.array(
    list(range(16, -1, -1)) + list(range(26, 16, -1)) + [27, 28, 29, 30] + [35, 34, 33, 32, 31]
    + [45, 44, 43, 42, 47, 46, 39, 38, 37, 36, 41, 40]
    + [54, 53, 52, 51, 50, 49, 48, 59, 58, 57, 56, 55, 64, 63, 62, 61, 60, 67, 66, 65]
)
_MPEG4_MIRROR_INDEX = np.array([POINT_IDS.index(MPEG4_MIRROR[p]) for p in POINT_IDS])

_hog = None
_gabor_bank: np.ndarray | None = None


@dataclass(frozen=True)
class CanonicalFace:
    """image: CANONICAL_SIZE square, equalised grey uint8. points: (N, 2) canonical pixels (the 19
    MPEG-4 points in POINT_IDS order, or the 68 iBUG landmarks). transform: 2x3 input -> canonical.
    expression_crop: the Haar face as the expression CNN reads it (expression_cnn.face_crop), where
    made; it is not warped by the anchors, the network having learnt from whole, unwarped faces."""

    image: np.ndarray
    points: np.ndarray
    transform: np.ndarray
    expression_crop: np.ndarray | None = None

    def mirrored(self) -> "CanonicalFace":
        """The face flipped left to right, its points renumbered to their mirror images."""
        pts = self.points.copy()
        pts[:, 0] = CANONICAL_SIZE - 1 - pts[:, 0]
        order = IBUG_MIRROR if len(pts) == 68 else _MPEG4_MIRROR_INDEX
        crop = None if self.expression_crop is None else np.ascontiguousarray(self.expression_crop[:, ::-1])
        return CanonicalFace(np.ascontiguousarray(self.image[:, ::-1]), pts[order], self.transform, crop)


def anchors(mpeg4: np.ndarray) -> np.ndarray:
    """(3, 2): the right and left eye centres (mean of each eye's corners and lid middles) and the
    nose base 9.15, from the 19 MPEG-4 points (POINT_IDS order, any pixel frame)."""
    i = {p: k for k, p in enumerate(POINT_IDS)}
    right = mpeg4[[i["3.12"], i["3.8"], i["3.2"], i["3.4"]]].mean(axis=0)
    left = mpeg4[[i["3.11"], i["3.7"], i["3.1"], i["3.3"]]].mean(axis=0)
    return np.vstack([right, left, mpeg4[i["9.15"]]])


def canonical_face(grey: np.ndarray, mpeg4: np.ndarray, points: np.ndarray | None = None) -> CanonicalFace:
    """Warp the face of a grey input image (uint8) to the canonical face.

    mpeg4 : the 19 MPEG-4 points in input pixels (POINT_IDS order), which give the anchors.
    points : the points to carry into the canonical face (default: mpeg4; the 68 landmarks where
        there are). A face much larger than the canonical one is first shrunk by area averaging
        around it, so that the warp doesn't alias (a 1350 px photo's face is ~5x the size).
    """
    src = anchors(np.asarray(mpeg4, np.float64))
    pts = np.asarray(mpeg4 if points is None else points, np.float64)
    iod = float(np.hypot(*(src[1] - src[0])))
    scale = CANONICAL_IOD / max(iod, 1e-6)
    offset = np.zeros(2)
    if scale < 0.7:
        # The input area the canonical square comes from: its corners lie within 0.88 sides of
        # the eyes' centre (0.5 across, 0.72 down), 1.1 leaves room for a squeezed face's
        # stretch.
        centre = src[:2].mean(axis=0)
        half = 1.1 * CANONICAL_SIZE / scale
        x0, y0 = np.maximum(np.floor(centre - half), 0).astype(int)
        x1, y1 = np.minimum(np.ceil(centre + half), (grey.shape[1], grey.shape[0])).astype(int)
        # Shrunk by a whole factor, which leaves the warp a scale of about 0.55-1.4: area
        # averaging by a whole factor takes OpenCV's fast path, 0.03-0.3 ms where shrinking
        # to exactly 1.2x the canonical scale took ~0.9 ms on a 1024x681 image's face (a large
        # photo's area is halved first: area_shrink).
        factor = max(2, round(1.0 / (1.2 * scale)))
        shrink = 1.0 / factor
        grey = area_shrink(grey[y0:y1, x0:x1], scale=shrink)
        offset = np.array([x0, y0], np.float64)
        src = (src - offset) * shrink
        to_local = np.array([[shrink, 0, -x0 * shrink], [0, shrink, -y0 * shrink]])
    else:
        to_local = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    warp = cv2.getAffineTransform(src.astype(np.float32), CANONICAL_ANCHORS.astype(np.float32))
    image = cv2.warpAffine(np.ascontiguousarray(grey), warp, (CANONICAL_SIZE, CANONICAL_SIZE), flags=cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REPLICATE)
    # Equalised in the canonical face itself: lighting and background of the whole image don't count.
    image = cv2.equalizeHist(image)
    transform = np.vstack([warp, [0, 0, 1]]) @ np.vstack([to_local, [0, 0, 1]])
    transform = transform[:2]
    return CanonicalFace(image, pts @ transform[:, :2].T + transform[:, 2], transform)


def shape_vector(face: CanonicalFace) -> np.ndarray:
    """The points in eye distances from their centre of gravity: invariant to where the face was
    and how large, and (by the anchors) to its proportions. Flattened x0, y0, x1, ..."""
    p = face.points / CANONICAL_IOD
    return (p - p.mean(axis=0)).ravel()


def texture_vector(face: CanonicalFace) -> np.ndarray:
    """HOG of the canonical face (8,100 values): the wrinkles, furrows and teeth the points miss."""
    global _hog
    if _hog is None:
        h = HOG
        _hog = cv2.HOGDescriptor(h["win_size"], h["block_size"], h["block_stride"], h["cell_size"], h["nbins"])
    return _hog.compute(face.image).ravel().astype(np.float64)


def _gabor_kernels() -> np.ndarray:
    """(2 x filters, window pixels): each filter's even (cosine) and odd (sine) kernel, flattened;
    the even one made zero-mean so that flat brightness gives no response."""
    global _gabor_bank
    if _gabor_bank is None:
        g = GABOR
        size = 2 * g["half"] + 1
        kernels = []
        for wavelength in g["wavelengths"]:
            for k in range(g["orientations"]):
                theta = np.pi * k / g["orientations"]
                for phase in (0.0, np.pi / 2):
                    kernel = cv2.getGaborKernel((size, size), g["sigma_per_wavelength"] * wavelength, theta, wavelength,
                                                1.0, phase, ktype=cv2.CV_64F)
                    kernels.append((kernel - kernel.mean()) if phase == 0.0 else kernel)
        _gabor_bank = np.array(kernels, np.float32).reshape(len(kernels), -1)
    return _gabor_bank


def gabor_vector(face: CanonicalFace) -> np.ndarray:
    """Gabor jets: at each point, the magnitude of the response of each Gabor filter (GABOR), of
    the face image scaled to zero mean and unit variance (68 x 40 values with the landmark backend,
    19 x 40 with the contour backend). Local and oriented where HOG is pooled over fixed cells: it
    reads the texture around each feature where the points moved it (a furrowed brow, a raised cheek)."""
    return gabor_jets(face, face.points).ravel()


def gabor_jets(face: CanonicalFace, points: np.ndarray) -> np.ndarray:
    """(len(points), 40): the Gabor jets (as gabor_vector) of the face image at the given canonical
    points. Computed only at the points (a window per point times the bank, in float32), not as
    whole filtered images: ~0.2 ms instead of ~25 ms for 80 filterings of the face."""
    kernels = _gabor_kernels()
    half = GABOR["half"]
    img = face.image.astype(np.float32)
    img = (img - img.mean()) / (img.std() + 1e-6)
    img = cv2.copyMakeBorder(img, half, half, half, half, cv2.BORDER_REFLECT)
    size = 2 * half + 1
    # Every window of the padded image as a view (no copy), then the points' windows: the window
    # of point (x, y) is centred on it.
    windows = np.lib.stride_tricks.sliding_window_view(img, (size, size))
    xy = np.clip(np.rint(points).astype(int), 0, CANONICAL_SIZE - 1)
    responses = windows[xy[:, 1], xy[:, 0]].reshape(len(xy), -1) @ kernels.T
    return np.hypot(responses[:, 0::2], responses[:, 1::2]).astype(np.float64)


# --- The wrinkle zones' Gabor jets (68-point faces) -------------------------------------------

#: Where the wrinkles and bulges of the AUs show, placed from the 68 landmarks, in eye distances:
#: the thesis's list of where transient features appear (2.1.2, Figure 2.2: forehead, outer eye
#: regions, between the brows, around the nose, outer mouth regions, chin), of which its own
#: wrinkle zones (Figure 5.8) are two, between the brows and between nose and mouth. Per side, the
#: forehead above the brow's middle and above its inner end (AU1/2), the crow's feet beside the
#: outer eye corner and the cheek below the lower lid (AU6), the nasolabial fold between nostril and
#: lip corner (AU9/10/12), beside the lip corner (AU14) and the side of the nose (AU9); in the
#: middle, the root of the nose between the brows (AU4), the forehead above it and the chin (AU17).
#: The jets at the 68 points sit on the features' edges, where the furrows between them don't show.
#: Each side's entries: (iBUG points averaged, outward shift, downward shift).
_WRINKLE_ZONES_RIGHT = (((19,), 0.0, -0.30), ((21,), 0.0, -0.25), ((36,), 0.15, 0.0), ((41, 40), 0.0, 0.30),
                        ((31, 48), 0.0, 0.0), ((48,), 0.12, 0.0), ((39, 28), 0.0, 0.0))
_WRINKLE_ZONES_MIDDLE = (((21, 22), 0.0, 0.0), ((21, 22), 0.0, -0.25), ((57, 8), 0.0, 0.0))


def _wrinkle_zone_rules() -> tuple[np.ndarray, np.ndarray]:
    """The zones as a (17, 68) averaging matrix and (17, 2) shifts in eye distances: the right
    side's zones, the left side's (the same rules on the mirror points) and the middle's."""
    rules = []
    for side, outward in ((0, -1.0), (1, 1.0)):
        for ids, across, down in _WRINKLE_ZONES_RIGHT:
            rules.append((ids if side == 0 else tuple(int(IBUG_MIRROR[i]) for i in ids), outward * across, down))
    rules += list(_WRINKLE_ZONES_MIDDLE)
    weights, shifts = np.zeros((len(rules), 68)), np.zeros((len(rules), 2))
    for k, (ids, across, down) in enumerate(rules):
        weights[k, list(ids)] = 1.0 / len(ids)
        shifts[k] = (across, down)
    return weights, shifts


_WRINKLE_WEIGHTS, _WRINKLE_SHIFTS = _wrinkle_zone_rules()


def wrinkle_zone_points(points: np.ndarray) -> np.ndarray:
    """(17, 2): the wrinkle zones' points (see _WRINKLE_ZONES_RIGHT) of a face's 68 canonical points,
    the right side's, the left side's and the middle's, so that a mirrored face's zones are the
    mirror images of the face's."""
    return _WRINKLE_WEIGHTS @ points + CANONICAL_IOD * _WRINKLE_SHIFTS


# --- The shape-free face (68-point faces) -----------------------------------------------------

#: The canonical square's border points, which the shape-free warp keeps in place.
SHAPE_FREE_BORDER = np.array([[0, 0], [0.5, 0], [1, 0], [0, 0.5], [1, 0.5], [0, 1], [0.5, 1], [1, 1]]) * (CANONICAL_SIZE - 1)
_warps: dict = {}


def shape_template(faces: list[CanonicalFace]) -> np.ndarray:
    """(N, 2): the median of the faces' canonical points and of their mirror images', the shape the
    shape-free face is warped onto (symmetric, so that a mirrored face's shape-free face is the
    mirror image of the face's)."""
    return np.median(np.stack([f.points for f in faces] + [f.mirrored().points for f in faces]), axis=0)


@dataclass(frozen=True, eq=False)
class TemplateWarp:
    """The shape-free warp of a template: pixel p of the shape-free face comes from
    sum over k of weights[p, k] * node[indices[p, k]], the nodes being the face's points and the
    border, and the weights p's barycentric coordinates in its Delaunay triangle of the template
    (each pixel's three nodes in ascending order)."""

    indices: np.ndarray  # (pixels, 3) int32
    weights: np.ndarray  # (pixels, 3) float32, the precision of cv2.remap's maps

    def positions(self, nodes: np.ndarray) -> np.ndarray:
        """(pixels, 2) float32: where each pixel comes from. Summed from zero term by term in
        float32, in ascending node order, as scipy's sparse product summed it (the warp was a CSR
        matrix until the twenty-sixth session): the same bits, without importing SciPy (~0.45 s)."""
        x = np.asarray(nodes, np.float32)
        out = np.empty((2, len(self.indices)), np.float32)
        term = np.empty(len(self.indices), np.float32)
        for c in range(2):
            coordinate = np.ascontiguousarray(x[:, c])
            np.multiply(self._weights[0], np.take(coordinate, self._indices[0]), out=out[c])
            out[c] += 0.0  # 0 + a: a, but +0 where a is -0, as the sum from zero gives
            for k in (1, 2):
                np.multiply(self._weights[k], np.take(coordinate, self._indices[k]), out=term)
                out[c] += term
        return out.T

    @functools.cached_property
    def _indices(self) -> np.ndarray:
        return np.ascontiguousarray(self.indices.T)

    @functools.cached_property
    def _weights(self) -> np.ndarray:
        return np.ascontiguousarray(self.weights.T)

    def to_json(self) -> dict:
        return {"indices": jsonarrays.to_json(self.indices), "weights": jsonarrays.to_json(self.weights)}

    @classmethod
    def from_json(cls, entry: dict, n_nodes: int) -> "TemplateWarp":
        """The warp of a model's metadata; ValueError where it isn't one of a template of n_nodes - 8 points."""
        indices, weights = (jsonarrays.from_json(entry.get(k), k) for k in ("indices", "weights"))
        shape = (CANONICAL_SIZE * CANONICAL_SIZE, 3)
        if (indices is None or weights is None or indices.shape != shape or weights.shape != shape
                or indices.dtype != np.int32 or weights.dtype != np.float32
                or indices.min() < 0 or indices.max() >= n_nodes):
            raise ValueError(f"not the warp of a {CANONICAL_SIZE} px face from {n_nodes} nodes")
        return cls(indices, weights)


def template_warp(template: np.ndarray) -> TemplateWarp:
    """The shape-free warp of a template, computed once per template (SciPy's Delaunay
    triangulation; a model keeps its template's warp, remember_warp, so that recognising with it
    needn't import SciPy). Its positions cost ~0.1-0.2 ms a face, as the sparse product did, where
    gathering each pixel's triangle cost ~0.8 ms."""
    key = np.asarray(template, np.float64).tobytes()
    if key not in _warps:
        from scipy.spatial import Delaunay

        nodes = np.vstack([template, SHAPE_FREE_BORDER])
        tri = Delaunay(nodes)
        grid = np.stack(np.meshgrid(np.arange(CANONICAL_SIZE), np.arange(CANONICAL_SIZE)), -1).reshape(-1, 2).astype(np.float64)
        simplex = tri.find_simplex(grid)
        # The border's corners are nodes, so every pixel lies in a triangle.
        if (simplex < 0).any():
            raise ValueError("the shape-free face's triangles don't cover the canonical square")
        affine = tri.transform[simplex]
        b = np.einsum("nij,nj->ni", affine[:, :2], grid - affine[:, 2])
        weights = np.c_[b, 1.0 - b.sum(axis=1)].astype(np.float32)
        indices = tri.simplices[simplex]
        order = np.argsort(indices, axis=1)
        remember_warp(template, TemplateWarp(np.take_along_axis(indices, order, 1).astype(np.int32),
                                             np.take_along_axis(weights, order, 1)))
    return _warps[key]


def remember_warp(template: np.ndarray, warp: TemplateWarp) -> None:
    """Keep a template's warp (template_warp's cache of the last four templates)."""
    _warps[np.asarray(template, np.float64).tobytes()] = warp
    if len(_warps) > 4:
        _warps.pop(next(iter(_warps)))


def shape_free_face(face: CanonicalFace, template: np.ndarray) -> CanonicalFace:
    """The face warped piecewise-affinely so that its points sit on the template's: the texture
    with the expression's shape taken out (the "canonical appearance" of Lucey et al. 2010), so
    that what HOG reads in it is what the shape doesn't tell (teeth, furrows, bulges)."""
    xy = template_warp(template).positions(np.vstack([face.points, SHAPE_FREE_BORDER]))
    xy = xy.reshape(CANONICAL_SIZE, CANONICAL_SIZE, 2)
    image = cv2.remap(face.image, xy, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return CanonicalFace(image, np.array(template, np.float64), face.transform)
