"""The regional AU stage (emrec.regional): which of the single stage's features each ROI reads."""

import numpy as np
import pytest

from emrec import Recognizer
from emrec import emotion as emotion_stages
from emrec import regional
from emrec.errors import ModelError
from emrec.model import EmrecModel
from emrec.recognizer import default_model_path
from emrec.canonical import CANONICAL_SIZE, IBUG_MIRROR, CanonicalFace, texture_vector, wrinkle_zone_points
from emrec.points import POINT_IDS, ROI1_POINTS

ROIS = ("roi1", "roi2")


def _face(image: np.ndarray, points: np.ndarray) -> CanonicalFace:
    return CanonicalFace(image, points, np.eye(2, 3))


def test_hog_columns_are_the_rows_of_blocks_over_the_region():
    """OpenCV orders the HOG blocks column by column; the region's columns must be the blocks of
    its rows. A face textured only below y 88 has no gradient in any of ROI1's blocks (rows 0-7
    reach y 80), and ROI2's blocks hold all of the texture's HOG but its top."""
    rng = np.random.default_rng(0)
    image = np.zeros((CANONICAL_SIZE, CANONICAL_SIZE), np.uint8)
    image[88:] = rng.integers(0, 256, (CANONICAL_SIZE - 88, CANONICAL_SIZE))
    hog = texture_vector(_face(image, np.zeros((68, 2))))
    (roi1,), (roi2,) = (regional.region_columns(("hog",), regional.region(68, roi)) for roi in ROIS)
    assert len(roi1) == 15 * 8 * 36 and len(roi2) == 15 * 9 * 36
    assert not hog[roi1].any()
    assert np.count_nonzero(hog[roi2]) > 0.9 * np.count_nonzero(hog)
    # Flipped upside down, the texture is in ROI1's rows only.
    flipped = texture_vector(_face(np.ascontiguousarray(image[::-1]), np.zeros((68, 2))))
    assert flipped[roi1].any() and not flipped[np.setdiff1d(roi2, roi1)].any()


def test_point_blocks_take_the_regions_points():
    """The shape and jet columns of a region are its points' own: brows and eyes in ROI1, nose,
    mouth and jaw in ROI2 (all 68 between them, none twice), the thesis's split of the 19 points."""
    points = np.random.default_rng(1).uniform(20, 100, (68, 2))
    face = _face(np.full((CANONICAL_SIZE, CANONICAL_SIZE), 128, np.uint8), points)
    blocks = ("shape", "gabor", "wrinkle_jets")
    parts = emotion_stages.single_parts(face, blocks)
    centred = parts[0].reshape(68, 2)
    jets = parts[1].reshape(68, 40)
    zones = parts[2].reshape(17, 40)
    for roi in ROIS:
        ids = regional.REGION_LANDMARKS[roi]
        shape, gabor, wrinkles = regional.region_columns(blocks, regional.region(68, roi))
        np.testing.assert_array_equal(parts[0][shape].reshape(-1, 2), centred[list(ids)])
        np.testing.assert_array_equal(parts[1][gabor].reshape(-1, 40), jets[list(ids)])
        np.testing.assert_array_equal(parts[2][wrinkles].reshape(-1, 40), zones[list(regional.REGION_WRINKLE_ZONES[roi])])
    assert sorted(regional.REGION_LANDMARKS["roi1"] + regional.REGION_LANDMARKS["roi2"]) == list(range(68))
    assert [POINT_IDS[i] for i in regional.REGION_MPEG4["roi1"]] == list(ROI1_POINTS)
    assert sorted(regional.REGION_MPEG4["roi1"] + regional.REGION_MPEG4["roi2"]) == list(range(19))


def test_regions_are_their_own_mirror_images():
    """The stage is trained on the faces and their mirror images, so each region must hold the
    mirror image of each of its points and wrinkle zones (a left brow's partner is the right brow)."""
    for roi in ROIS:
        ids = set(regional.REGION_LANDMARKS[roi])
        assert {int(IBUG_MIRROR[i]) for i in ids} == ids
    # The wrinkle zones' mirror images: a face's zones of its mirror image's points.
    points = np.random.default_rng(2).uniform(20, 100, (68, 2))
    mirrored = points.copy()
    mirrored[:, 0] = CANONICAL_SIZE - 1 - mirrored[:, 0]
    zones, zones_of_mirror = wrinkle_zone_points(points), wrinkle_zone_points(mirrored[IBUG_MIRROR])
    partner = [int(np.argmin(np.abs(zones_of_mirror - [CANONICAL_SIZE - 1 - x, y]).sum(1))) for x, y in zones]
    for roi in ROIS:
        zone_ids = set(regional.REGION_WRINKLE_ZONES[roi])
        assert {partner[z] for z in zone_ids} == zone_ids


def test_a_block_without_a_region_is_refused():
    with pytest.raises(ValueError, match="no region is defined for the single-phase block 'lbp'"):
        regional.region_columns(("shape", "lbp"), regional.region(68, "roi1"))


def test_a_model_whose_regional_stage_names_no_regions_is_refused(tmp_path):
    """A model is read with the regions it was trained on (its metadata); without them its regional
    SVMs can't be read, which is the model's error, not a wrong column later."""
    shipped = EmrecModel.load(default_model_path())
    assert shipped.metadata["regional_regions"] == {roi: regional.region(68, roi) for roi in ROIS}
    metadata = {k: v for k, v in shipped.metadata.items() if k != "regional_regions"}
    path = EmrecModel(shipped.svms, metadata).save(tmp_path / "no_regions.json")
    with pytest.raises(ModelError, match="regional AU stage names no region it can read"):
        Recognizer(path)
