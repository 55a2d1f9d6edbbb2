"""Contour steps (Canny + closing, findContours, Algorithm 3, components, wrinkles) and the 19
MPEG-4 points (Algorithm 4, equation 5.1), on real faces of the Face Research Lab London Set."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from emrec.acquisition import acquire_face
from emrec.constants import COMPONENT_MIN_POINTS, FACE_HEIGHT, FACE_WIDTH, WRINKLE_MIN_POINTS
from emrec.contours import detect_contours, edge_map, permitted_contours
from emrec.errors import StepError
from emrec.imageio import read_image
from emrec.points import POINT_IDS, contour_points, middle_extreme
from emrec.regions import REGIONS, Rect

FIXTURES = sorted((Path(__file__).parent / "fixtures").glob("london_*.jpg"))


@pytest.fixture(scope="module", params=FIXTURES, ids=lambda p: p.stem)
def analysed(request):
    face = acquire_face(read_image(request.param))
    result = detect_contours(face.grey)
    return face, result, contour_points(result)


def test_edges_are_binary_per_roi(analysed):
    face, result, _ = analysed
    assert result.edges["roi1"].shape == (150, FACE_WIDTH) and result.edges["roi2"].shape == (150, FACE_WIDTH)
    for e in result.edges.values():
        assert set(np.unique(e)) <= {0, 255} and e.any()


def test_permitted_contours_follow_algorithm_3(analysed):
    _, result, _ = analysed
    for roi in ("roi1", "roi2"):
        zone = result.regions.permitted[roi]
        assert result.permitted[roi], "some contours are permitted"
        ids = {id(c) for c in result.permitted[roi]}
        for c in result.contours[roi]:
            majority = np.count_nonzero(zone.contains(c)) > 0.5 * len(c)
            assert (id(c) in ids) == majority


def test_components_lie_in_their_zones(analysed):
    _, result, _ = analysed
    for name, pts in result.components.items():
        assert len(pts) > COMPONENT_MIN_POINTS, name
        assert result.regions.component_masks((name,), pts)[name].all(), name


def test_wrinkles_are_long_contours_in_wrinkle_zones(analysed):
    _, result, _ = analysed
    for roi, contours in result.wrinkle_contours.items():
        assert result.wrinkles[roi] == int(bool(contours))
        for c in contours:
            assert len(c) > WRINKLE_MIN_POINTS


def test_the_19_points_are_where_a_face_has_them(analysed):
    _, _, p = analysed
    assert tuple(p.coords) == POINT_IDS
    x = {k: v[0] for k, v in p.coords.items()}
    y = {k: v[1] for k, v in p.coords.items()}
    # Person's right on the image's left: outer < inner corner of the right eye < inner < outer of the left.
    assert x["3.12"] < x["3.8"] < FACE_WIDTH / 2 < x["3.11"] < x["3.7"]
    # A brow contour that runs on across the face's middle (brows close together, a frown) is
    # clipped at the centre line, so the inner brow ends may lie on it.
    assert x["4.6"] < x["4.2"] <= FACE_WIDTH / 2 <= x["4.1"] < x["4.5"]
    assert x["8.4"] < x["8.3"]
    # Brows above eyes, eyes above the split, nose above the mouth, upper lip above lower lip.
    for brow, eye in (("4.4", "3.2"), ("4.3", "3.1")):
        assert y[brow] < y[eye]
    assert max(y[k] for k in ("3.3", "3.4")) <= REGIONS.split_y
    assert y["9.15"] < y["8.1"] <= y["8.2"] < FACE_HEIGHT
    # Equation 5.1: 4.4 lies (within Algorithm 4's tolerance) at the middle of 4.2 and 4.6.
    assert abs(x["4.4"] - (x["4.2"] + x["4.6"]) / 2) <= 3


def test_algorithm_4_takes_the_top_point_at_the_middle():
    brow = np.array([[10, 50], [20, 42], [30, 40], [31, 39], [40, 45], [50, 52], [29, 60]])
    assert middle_extreme(brow, 30, upper=True).tolist() == [31, 39]
    assert middle_extreme(brow, 30, upper=False).tolist() == [29, 60]
    # No point within the tolerance: the nearest ones are used.
    assert middle_extreme(np.array([[0, 5], [100, 1]]), 40, upper=True).tolist() == [0, 5]


def test_algorithm_3_on_synthetic_contours():
    zone = Rect(0, 0, 10, 10)
    inside = np.array([[1, 1], [2, 2], [3, 3], [20, 20]])
    outside = np.array([[1, 1], [20, 20], [30, 30]])
    assert [len(c) for c in permitted_contours([inside, outside], zone)] == [4]


def test_a_long_furrow_in_a_wrinkle_zone_sets_the_wrinkle_state():
    face = np.full((FACE_HEIGHT, FACE_WIDTH), 170, np.uint8)
    (z,) = REGIONS.wrinkles["roi1"]
    cx = int(z.x + z.w / 2)
    cv2.line(face, (cx, int(z.y) + 2), (cx, int(z.y1) - 2), 40, 2)
    assert detect_contours(face, adaptive=False).wrinkles["roi1"] == 1
    blank = np.full((FACE_HEIGHT, FACE_WIDTH), 170, np.uint8)
    assert detect_contours(blank, adaptive=False).wrinkles == {"roi1": 0, "roi2": 0}


def test_a_face_without_components_names_them():
    blank = np.full((FACE_HEIGHT, FACE_WIDTH), 170, np.uint8)
    with pytest.raises(StepError) as err:
        contour_points(detect_contours(blank))
    assert err.value.step == "feature detection"
    assert "right brow" in err.value.reason and "mouth" in err.value.reason


def test_edge_map_closes_small_gaps():
    img = np.full((60, 60), 200, np.uint8)
    img[20:40, 20:40] = 30
    edges = edge_map(img)
    assert edges[20:41, 19:42].any() and not edges[:10].any()


def test_an_eye_running_into_the_nose_bridge_is_trimmed_not_dropped():
    # A squinting eye's lid line joined to the nose bridge reaches the centre line; beside it only
    # a fragment keeps clear of the border. The eye is the line without its points near the border.
    from emrec.constants import BORDER_TRIM, FACE_WIDTH
    from emrec.contours import _component
    from emrec.regions import REGIONS

    zone = REGIONS.components["right_eye"]
    line = np.array([(x, 115) for x in range(60, int(zone.x1) + 1)], dtype=np.int32)
    fragment = np.array([(90, 125), (91, 125), (92, 126)], dtype=np.int32)
    points, sources = _component("right_eye", [(0, line), (1, fragment)], REGIONS)
    assert 0 in sources
    assert points[:, 0].min() == 60 and points[:, 0].max() < zone.x1 - BORDER_TRIM * FACE_WIDTH


def test_eye_corners_are_where_the_lids_meet_not_the_crease_beyond():
    # An open eye (two lids from x 40 to 80, 12 rows apart in the middle) with a crease running on
    # as a two-row line from the outer corner to x 100: the corners are the lids' ends.
    from emrec.points import _converging_extremes

    xs = np.arange(40, 81)
    half = 6 * (1 - ((xs - 60) / 20.0) ** 2)
    lids = np.vstack([np.column_stack([xs, 100 - half]), np.column_stack([xs, 100 + half])])
    crease = np.vstack([np.column_stack([np.arange(81, 101), np.full(20, 100)]),
                        np.column_stack([np.arange(81, 101), np.full(20, 101)])])
    left, right = _converging_extremes(np.vstack([lids, crease]).round().astype(np.int32), 60, 3, 3)
    assert 36 <= left[0] <= 44 and 76 <= right[0] <= 84
    assert abs(left[1] - 100) <= 2 and abs(right[1] - 100) <= 2


def test_nose_bottom_is_where_the_wings_end_not_the_philtrum_below():
    # Two nose wings (circles of radius 8 centred 22 px either side of the middle line x 135,
    # lowest at row 190), the nose base between them on row 188, and the philtrum's two ridges
    # running on down to row 205 near the middle: 9.15 is on the wings' lowest row (give or take
    # the rows that count as it), at the middle, not at the ridges' end.
    from emrec.points import NOSE_WING_ROWS, nose_bottom

    t = np.linspace(0, 2 * np.pi, 100)
    wings = np.vstack([np.column_stack([135 + side * 22 + 8 * np.cos(t), 182 + 8 * np.sin(t)]) for side in (-1, 1)])
    base = np.column_stack([np.arange(123, 148), np.full(25, 188)])
    ridges = np.vstack([np.column_stack([np.full(18, x), np.arange(188, 206)]) for x in (131, 139)])
    nose = np.vstack([wings, base, ridges]).round().astype(np.int32)
    x, y = nose_bottom(nose, 135.0)
    assert abs(x - 135) <= 6 and 189 <= y <= 190 + NOSE_WING_ROWS
    # Without the ridges the lowest point near the middle is the nose base itself.
    x, y = nose_bottom(np.vstack([wings, base]).round().astype(np.int32), 135.0)
    assert abs(x - 135) <= 6 and y == 188


def test_the_lower_lid_is_the_lid_not_the_fold_below_it():
    # An eye 40 px wide (lids 6 px either side of the corner line, row 100) with an under-eye fold
    # 3 px below the lower lid (0.225 widths from the line, within the upper lid's reach): 3.3 / 3.4
    # is on the lid (points.LOWER_LID_OPENING), 3.1 / 3.2 on the upper lid.
    from emrec.points import EYE_OPENING, LOWER_LID_OPENING, _locate_upper

    xs = np.arange(40, 81)
    half = 6 * (1 - ((xs - 60) / 20.0) ** 2)
    fold = np.column_stack([np.arange(50, 71), np.full(21, 100 + 6 + 3)])
    eye = np.vstack([np.column_stack([xs, 100 - half]), np.column_stack([xs, 100 + half])]).round().astype(np.int32)
    assert 6 / 40 <= LOWER_LID_OPENING < 9 / 40 <= EYE_OPENING
    brow = np.column_stack([np.arange(35, 86), np.full(51, 70)]).astype(np.int32)
    c = {"right_brow": brow, "left_brow": brow + [120, 0], "right_eye": np.vstack([eye, fold]).astype(np.int32),
         "left_eye": eye + [120, 0]}
    p = _locate_upper(c)
    assert p["3.4"][1] == 106 and p["3.3"][1] == 106  # the right eye's fold is not its lower lid
    assert p["3.2"][1] == 94 and p["3.1"][1] == 94


def test_brow_tails_add_edges_only_over_the_brows_outer_parts(analysed):
    """The second, blurrier Canny (EdgeOptions.tail_blur) only adds edges, and only above the
    brow / eye line beyond tail_from of the width from the centre (the closing may link them one
    pixel further); ROI2 and the division lines are those without it."""
    from emrec.contours import EdgeOptions

    face, result, _ = analysed
    options = EdgeOptions()
    assert options.tail_blur > 0
    plain = detect_contours(face.grey, options=EdgeOptions(tail_blur=0))
    if result.regions.brow_eye_y != plain.regions.brow_eye_y:
        pytest.skip("the tails were redone without (the brows failed with them)")
    with_tails, without = result.edges["roi1"] > 0, plain.edges["roi1"] > 0
    assert not (without & ~with_tails).any()
    added = np.argwhere(with_tails & ~without)
    assert len(added), "no tail edges on this face"
    ys, xs = added[:, 0], added[:, 1]
    assert (np.abs(xs - result.regions.centre_x) >= options.tail_from * FACE_WIDTH - 1).all()
    assert (ys <= result.regions.brow_eye_line(xs) + 1).all()
    np.testing.assert_array_equal(result.edges["roi2"], plain.edges["roi2"])


def test_brows_failing_with_their_tails_are_redone_without():
    # A result whose brows are missing fails points.roi1_points: _tails_kept redoes the pass
    # without the tails and gives no ROI1 points; a result whose points pass is kept with them.
    from dataclasses import replace
    from emrec.contours import EdgeOptions, _detect_contours, _tails_kept

    face = acquire_face(read_image(FIXTURES[0]))
    options = EdgeOptions()
    tails = _detect_contours(face.grey, REGIONS, options, True)
    kept, upper = _tails_kept(face.grey, REGIONS, options, True, tails)
    assert kept is tails and set(upper) == set(POINT_IDS[:14])
    broken = replace(tails, components={**tails.components, "right_brow": np.empty((0, 2), np.int32)})
    redone, upper = _tails_kept(face.grey, REGIONS, options, True, broken)
    assert upper is None
    plain = _detect_contours(face.grey, REGIONS, replace(options, tail_blur=0), True)
    np.testing.assert_array_equal(redone.edges["roi1"], plain.edges["roi1"])
    assert not np.array_equal(redone.edges["roi1"], tails.edges["roi1"])


def test_adaptive_threshold_is_the_share_of_pixels_above_it():
    # contours._thresholds' high threshold, by its definition: the largest t with more than
    # edge_share of the zone's pixels at a gradient magnitude (3x3 Sobel, L1) of t or more.
    from emrec.contours import EdgeOptions, _thresholds

    rng = np.random.default_rng(0)
    for share in (0.02, 0.07, 0.3):
        options = EdgeOptions(edge_share=share, min_high=0.0, high=10_000)
        img = cv2.GaussianBlur(rng.integers(0, 256, (60, 80), dtype=np.uint8), (5, 5), 0)
        low, high = _thresholds(img, options, None)
        mag = (np.abs(cv2.Sobel(img, cv2.CV_16S, 1, 0, ksize=3)) + np.abs(cv2.Sobel(img, cv2.CV_16S, 0, 1, ksize=3))).ravel()
        assert np.count_nonzero(mag >= high) > share * mag.size
        assert np.count_nonzero(mag >= high + 1) <= share * mag.size
        assert low == pytest.approx(options.low_ratio * high)


def test_converging_corners_walk_out_over_short_gaps_only():
    # points._converging_extremes against its definition, a walk out from the middle column that
    # passes up to max_gap narrow columns in a row: random columns, wide or narrow.
    from emrec.points import _converging_extremes

    rng = np.random.default_rng(1)
    for _ in range(200):
        n, max_gap = int(rng.integers(5, 60)), int(rng.integers(0, 4))
        wide = rng.random(n) < rng.uniform(0.3, 0.95)
        cols = [(x, 100 + s) for x in range(n) for s in ((-4, 4) if wide[x] else (0,))]
        pts = np.array([(x + 10, y) for x, y in cols], dtype=np.int32)
        middle = float(rng.integers(0, n)) + 10
        ends = []
        for step in (-1, 1):  # the walk, column by column
            start = int(middle) - 10
            last, gap, i = start, 0, start
            while 0 <= i < n and gap <= max_gap:
                if wide[i]:
                    last, gap = i, 0
                else:
                    gap += 1
                i += step
            ends.append(last + 10)
        left, right = _converging_extremes(pts, middle, 8, max_gap)
        assert (left[0], right[0]) == tuple(ends)


def test_doubtful_lips_get_a_second_roi2_pass_with_the_lighter_blur():
    from emrec.contours import EdgeOptions, _check_lips

    face = acquire_face(read_image(FIXTURES[0]))
    result = detect_contours(face.grey)
    assert not _check_lips(result)[0]
    # Without the fallback the result is the single pass's.
    single = detect_contours(face.grey, options=EdgeOptions(fallback_blur_roi2=0))
    assert set(single.components) == set(result.components)


def test_roi2_points_are_the_median_of_the_passes(analysed):
    """EdgeOptions.roi2_passes: each pass re-runs ROI2 only (ROI1's edges and points are the
    first pass's), and the points are the median of the passes' points."""
    from dataclasses import replace

    from emrec.contours import EdgeOptions

    _, result, points = analysed
    assert len(result.passes) == len(EdgeOptions().roi2_passes)
    for p in result.passes:
        assert np.array_equal(p.edges["roi1"], result.edges["roi1"])
        assert not p.passes
    each = []
    for r in (replace(result, passes=()), *result.passes):
        try:
            each.append(contour_points(r).as_array())
        except StepError:
            pass  # a pass whose points fail (its mouth too narrow, say) is left out of the median
    assert each
    np.testing.assert_allclose(points.as_array(), np.median(np.stack(each), axis=0))
    # ROI1's points are the same in every pass.
    np.testing.assert_array_equal(points.as_array()[: len(POINT_IDS) - 5], each[0][: len(POINT_IDS) - 5])
    # Without further passes the result is the single pass's.
    assert not detect_contours(acquire_face(read_image(FIXTURES[0])).grey, options=EdgeOptions(roi2_passes=())).passes


def test_component_pieces_are_each_used_contours_points_in_the_zone(analysed, monkeypatch):
    """The pieces a brow or eye is built from (found for all points of the ROI at once) are, per
    used contour, the contour's points inside the component's zone, in the contour's order; the
    nose and mouth are those pieces' points together, from those contours."""
    from emrec import contours as module

    face, result, _ = analysed
    given = {}
    monkeypatch.setattr(module, "_component", lambda name, parts, regions: given.update({name: parts}) if parts else None)
    for roi, names in (("roi1", ("right_brow", "left_brow", "right_eye", "left_eye")), ("roi2", ("nose", "mouth"))):
        found = result.contours[roi]
        sizes = np.array([len(c) for c in found])
        starts = np.concatenate(([0], np.cumsum(sizes)[:-1]))
        used = np.flatnonzero(sizes > COMPONENT_MIN_POINTS)[::2]  # any subset of the contours
        built = module._components({roi: found}, {roi: (np.vstack(found), sizes, starts, used)}, result.regions)
        for name in names:
            def inside(c):
                return result.regions.component_masks((name,), c)[name]
            expected = [(int(i), found[i][inside(found[i])]) for i in used if inside(found[i]).any()]
            if roi == "roi2":
                assert expected, name
                np.testing.assert_array_equal(built[name][0], np.vstack([p for _, p in expected]))
                assert built[name][1] == frozenset(i for i, _ in expected)
                continue
            assert [i for i, _ in given.get(name, [])] == [i for i, _ in expected], name
            for (_, piece), (_, want) in zip(given.get(name, []), expected):
                np.testing.assert_array_equal(piece, want)
    assert any(given[name] for name in given)


def test_wrinkles_only_is_the_first_pass_without_the_lip_fallback(analysed):
    """components=False (the landmark backend's contour step) stops at the wrinkles: the same
    edges, contours and wrinkle states as the first pass without the lip fallback and the brow
    tails, no components
    and no further passes."""
    from emrec.contours import EdgeOptions

    face, _, _ = analysed
    only = detect_contours(face.grey, components=False)
    full = detect_contours(face.grey, options=EdgeOptions(fallback_blur_roi2=0, roi2_passes=(), tail_blur=0), adaptive=False)
    assert only.wrinkles == full.wrinkles
    assert only.components == {} and only.passes == () and only.located is None
    for roi in ("roi1", "roi2"):
        np.testing.assert_array_equal(only.edges[roi], full.edges[roi])
        assert len(only.contours[roi]) == len(full.contours[roi])
        assert len(only.wrinkle_contours[roi]) == len(full.wrinkle_contours[roi])
    assert only.regions == REGIONS  # fixed lines: nothing is split into components
