"""Regional AU codes: each ROI's AU combination read from that region of the canonical face.

Not in the thesis; beside its ROI SVMs, never instead of them. The thesis's ROI SVMs (section
5.2.3, "AU Recognition using SVMs") give each region's AU-combination code of Table 5.3 from the
distance or angle parameters of Table 5.2: a dozen numbers per region, which hold only what the
points caught. The regional stage gives the same codes, the same classes, from the part of the
single-phase stage's features (emrec.emotion, emrec.canonical) that lies in the region: the
region's canonical points, the HOG cells over it, the Gabor jets at its points and at its
wrinkle zones. Where the single stage answers the emotion, these are the Action Units a user
reads as the reason ("why"): on taiwanese the regional codes are right on 63% (ROI1) and 59%
(ROI2) of the faces of unseen persons, the thesis's ROI SVMs on 44% (docs/accuracy.md).

The features are the single stage's, column subsets of the parts it has made already: the
regional codes cost two linear SVMs more per face (0.1-0.35 ms, README "Measured").
"""

from __future__ import annotations

import numpy as np

from . import expression_cnn
from .canonical import CANONICAL_SIZE, GABOR, HOG
from .classifier import TrainedSVM
from .emotion import fit_blocks
from .facs import ROI_CODES
from .parameters import ROIS
from .points import POINT_IDS, ROI1_POINTS

#: The region's points among dlib's 68 (iBUG order): ROI1 the brows (17-26) and eyes (36-47);
#: ROI2 the nose (27-35), the mouth (48-67) and the jaw (0-16), which the mouth's opening moves.
REGION_LANDMARKS = {"roi1": tuple(range(17, 27)) + tuple(range(36, 48)),
                    "roi2": tuple(range(27, 36)) + tuple(range(48, 68)) + tuple(range(0, 17))}
#: The same for the 19 MPEG-4 points (the thesis's split of Table 5.1, points.ROI1_POINTS).
REGION_MPEG4 = {"roi1": tuple(i for i, p in enumerate(POINT_IDS) if p in ROI1_POINTS),
                "roi2": tuple(i for i, p in enumerate(POINT_IDS) if p not in ROI1_POINTS)}
#: The wrinkle zones of each region (canonical.wrinkle_zone_points: per side the forehead above
#: the brow's middle and inner end, the crow's feet, the cheek below the lid, the nasolabial
#: fold, beside the lip corner, the side of the nose; then the root of the nose, the forehead
#: above it, the chin). ROI1's codes include AU6 (cheek raiser, happy) and AU9 (nose wrinkler,
#: disgusted), Table 5.3, so the cheeks and the nose's sides are ROI1's.
REGION_WRINKLE_ZONES = {"roi1": (0, 1, 2, 3, 6, 7, 8, 9, 10, 13, 14, 15), "roi2": (4, 5, 11, 12, 16)}
#: The rows of HOG blocks over each region (blocks of 16 px at 8 px steps of the 128 px canonical
#: face: row r covers y 8r to 8r + 16). The eye line is at y 36 and the nose base at y 68, so ROI1
#: reaches the nose base (AU9's wrinkles lie on the nose) and ROI2 starts below the eyes (AU6's
#: raised cheeks and the nasolabial folds); the two overlap between y 48 and 80. Measured
#: against a split without overlap (rows 0-6 / 7-14): 63.2% / 59.1% against 61.0% / 58.7%.
REGION_HOG_ROWS = {"roi1": tuple(range(0, 8)), "roi2": tuple(range(6, 15))}

_GABOR_VALUES = len(GABOR["wavelengths"]) * GABOR["orientations"]  # per point: 5 x 8
_HOG_BLOCKS = (CANONICAL_SIZE - HOG["block_size"][0]) // HOG["block_stride"][0] + 1  # 15 per row and column
_HOG_VALUES = (HOG["block_size"][0] // HOG["cell_size"][0]) ** 2 * HOG["nbins"]  # per block: 2 x 2 cells x 9


def region(n_points: int, roi: str) -> dict[str, list[int]]:
    """The definition of a region, as a model's metadata "regional_regions" keeps it (so that a
    model is read with the regions it was trained on): its points (68: iBUG indices, 19: indices
    into POINT_IDS), its HOG block rows and its wrinkle zones."""
    points = REGION_LANDMARKS[roi] if n_points == 68 else REGION_MPEG4[roi]
    return {"points": list(points), "hog_rows": list(REGION_HOG_ROWS[roi]), "wrinkle_zones": list(REGION_WRINKLE_ZONES[roi])}


def region_columns(blocks: tuple[str, ...], definition: dict[str, list[int]]) -> list[np.ndarray]:
    """For each single-phase block (emotion.single_blocks, in order), the columns of that block's
    vector (emotion.single_parts) that lie in the region (a definition of region())."""
    columns = []
    for block in blocks:
        if block == "shape":  # x, y per point
            columns.append(np.array([c for i in definition["points"] for c in (2 * i, 2 * i + 1)]))
        elif block in ("hog", "shape_free_hog"):
            # OpenCV orders the blocks column by column: index (x block, y block, value).
            index = np.arange(_HOG_BLOCKS * _HOG_BLOCKS * _HOG_VALUES).reshape(_HOG_BLOCKS, _HOG_BLOCKS, _HOG_VALUES)
            columns.append(index[:, definition["hog_rows"], :].ravel())
        elif block in ("gabor", "wrinkle_jets"):
            at = definition["points"] if block == "gabor" else definition["wrinkle_zones"]
            columns.append(np.concatenate([np.arange(_GABOR_VALUES * i, _GABOR_VALUES * (i + 1)) for i in at]))
        elif block in expression_cnn.BLOCKS:
            # The whole face's emotion, no region's: none of its columns.
            columns.append(np.arange(0))
        else:
            raise ValueError(f"no region is defined for the single-phase block {block!r}")
    return columns


def regional_vector(parts: list[np.ndarray], columns: list[np.ndarray]) -> np.ndarray:
    """The region's features of one face: its single-phase parts (emotion.single_parts), cut to the
    region's columns (region_columns)."""
    return np.concatenate([part[cols] for part, cols in zip(parts, columns)])


def train_regional(parts: list[np.ndarray], blocks: tuple[str, ...], emotions: np.ndarray,
                   regions: dict[str, dict[str, list[int]]]) -> dict[str, TrainedSVM]:
    """{"roi1_regional": ..., "roi2_regional": ...}: per ROI a linear SVM (emotion.fit_blocks, as
    the single stage's) from the region's columns of the single stage's training table (parts,
    emotion.single_table: the faces and their mirror images; emotions: one per row) to the AU
    code of the face's emotion (Table 5.3, the thesis's labelling of its ROI SVMs' training faces)."""
    out = {}
    for roi in ROIS:
        codes = ROI_CODES[roi]
        columns = region_columns(blocks, regions[roi])
        what = f", the {roi.upper()} region's features, with mirrored faces"
        out[f"{roi}_regional"] = fit_blocks([p[:, c] for p, c in zip(parts, columns)], blocks,
                                            np.array([codes[e] for e in emotions]), what)
    return out
