"""Zones of section 5.2.1 (Figures 5.4-5.8) on the 270x300 face."""

import numpy as np

from emrec.constants import FACE_HEIGHT, FACE_WIDTH
from emrec.regions import REGIONS, ROI1_COMPONENTS, ROI2_COMPONENTS, Rect


def test_rois_split_at_half_height():
    assert REGIONS.split_y == FACE_HEIGHT / 2
    assert REGIONS.roi1.y == 0 and REGIONS.roi1.y1 == 150
    assert REGIONS.roi2.y == 150 and REGIONS.roi2.y1 == FACE_HEIGHT


def test_permitted_zones_reach_a_third_of_the_face_height():
    p1, p2 = REGIONS.permitted["roi1"], REGIONS.permitted["roi2"]
    assert (p1.y, p1.y1) == (50, 150)
    assert (p2.y, p2.y1) == (150, 250)
    # Horizontally limited so the face outline stays out (inside the face width).
    assert 0 < p1.x < FACE_WIDTH / 2 < p1.x1 < FACE_WIDTH
    assert p1.x <= p2.x and p2.x1 <= p1.x1


def test_components_split_at_half_zone_height_and_centre():
    c = REGIONS.components
    assert REGIONS.brow_eye_y == 100 and REGIONS.nose_mouth_y == 200
    assert c["right_brow"].y1 == c["right_eye"].y == 100
    assert c["nose"].y1 == c["mouth"].y == 200
    # The person's right is on the image's left.
    assert c["right_eye"].x1 == c["left_eye"].x == FACE_WIDTH / 2
    assert set(c) == set(ROI1_COMPONENTS) | set(ROI2_COMPONENTS)


def test_brow_zones_reach_past_the_permitted_zone_to_the_sides():
    # The brows' outer ends lie beyond the eyes' (BROW_X); the eye zones keep the permitted zone's sides.
    c, p1 = REGIONS.components, REGIONS.permitted["roi1"]
    assert c["right_brow"].x < p1.x == c["right_eye"].x
    assert c["left_brow"].x1 > p1.x1 == c["left_eye"].x1
    assert c["right_brow"].x1 == c["left_brow"].x == FACE_WIDTH / 2


def test_brow_eye_line_drops_towards_the_sides_only():
    from emrec.regions import BROW_EYE_DROP

    line = REGIONS.brow_eye_line(np.array([FACE_WIDTH / 2, FACE_WIDTH * 0.35, FACE_WIDTH * 0.1, 0.0, FACE_WIDTH]))
    # Level between the eyes' middles, lower beyond them, BROW_EYE_DROP of the height at the sides.
    assert line[0] == line[1] == REGIONS.brow_eye_y
    assert REGIONS.brow_eye_y < line[2] < line[3] == line[4] == REGIONS.brow_eye_y + BROW_EYE_DROP * FACE_HEIGHT
    # A point just below the level line at the outer side is the brow's, in the middle the eye's.
    outer, inner = (40.0, REGIONS.brow_eye_y + 3), (110.0, REGIONS.brow_eye_y + 3)
    assert REGIONS.component_masks(("right_brow",), np.array([outer]))["right_brow"].all()
    assert not REGIONS.component_masks(("right_eye",), np.array([outer]))["right_eye"].any()
    assert REGIONS.component_masks(("right_eye",), np.array([inner]))["right_eye"].all()
    assert not REGIONS.component_masks(("right_brow",), np.array([inner]))["right_brow"].any()
    # Nose and mouth keep their rectangles.
    pts = np.array([[135.0, 190.0], [135.0, 210.0]])
    assert (REGIONS.component_masks(("nose",), pts)["nose"] == REGIONS.components["nose"].contains(pts)).all()


def test_wrinkle_zones_lie_between_the_brows_and_beside_the_nose():
    (brows,) = REGIONS.wrinkles["roi1"]
    assert brows.x < FACE_WIDTH / 2 < brows.x1 and brows.y1 <= REGIONS.split_y
    for z in REGIONS.wrinkles["roi2"]:
        assert z.y >= REGIONS.split_y


def test_with_lines_moves_only_the_division_lines():
    moved = REGIONS.with_lines(110.0, 190.0)
    assert moved.components["right_brow"].y1 == 110 and moved.components["left_eye"].y == 110
    assert moved.components["nose"].y1 == 190 and moved.components["mouth"].y == 190
    assert moved.components["mouth"].y1 == REGIONS.components["mouth"].y1
    assert moved.permitted == REGIONS.permitted


def test_rect_contains_includes_borders():
    r = Rect(10, 10, 5, 5)
    pts = np.array([[10, 10], [15, 15], [16, 12], [12, 9]])
    assert r.contains(pts).tolist() == [True, True, False, False]
