"""Face acquisition (thesis section 5.2.1): grey scale and histogram equalisation, Haar
detection, the closest face (Algorithm 2, compared by area), the chin extension and the
270x300 normalisation. Real OpenCV on the London fixtures (CC BY)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

import emrec
from emrec import Recognizer, blazeface
from emrec.acquisition import (
    LARGE_SHRINK_PIXELS,
    SCREEN_MIN_FACE,
    VERIFY_MIN_FACE,
    Box,
    DetectorOptions,
    Face,
    Glance,
    acquire_face,
    area_shrink,
    closest_face,
    crop_padded,
    detect_faces,
    equalised_grey,
    extend_to_chin,
    find_faces,
    normalise,
    shrunk_for_detection,
    verified_faces,
)
from emrec.constants import CHIN_EXTENSION, FACE_HEIGHT, FACE_WIDTH, MIN_FACE_SIZE
from emrec.errors import STEP_FACE_DETECTION, STEP_NORMALISATION, StepError
from emrec.imageio import read_image

FIXTURES = Path(__file__).parent / "fixtures"
ALL_FIXTURES = sorted(FIXTURES.glob("london_*.jpg"))


def iou(a: Box, b: Box) -> float:
    ix = max(0, min(a.x + a.w, b.x + b.w) - max(a.x, b.x))
    iy = max(0, min(a.y + a.h, b.y + b.h) - max(a.y, b.y))
    inter = ix * iy
    return inter / (a.area + b.area - inter)


@pytest.fixture(scope="module")
def greys() -> dict[str, np.ndarray]:
    return {p.stem: equalised_grey(read_image(p)) for p in ALL_FIXTURES}


# --------------------------------------------------------------------------- Algorithm 2


def test_closest_face_picks_a_box_larger_in_one_side_only():
    """The thesis keeps the first face unless a later one is larger in width *and* height;
    compared by area, a later box wider but not taller, and larger in area, is picked."""
    first = Box(0, 0, 100, 100)
    wider = Box(200, 0, 150, 100)  # larger width only, area 15000 > 10000
    assert closest_face([first, wider]) is wider
    taller = Box(0, 200, 90, 130)  # smaller width, larger height, area 11700 > 10000
    assert closest_face([first, taller]) is taller


def test_closest_face_keeps_a_smaller_later_box_out():
    first = Box(0, 0, 100, 100)
    assert closest_face([first, Box(300, 0, 120, 80), Box(0, 300, 50, 50)]) is first  # 9600 < 10000


def test_closest_face_picks_the_largest_anywhere_in_the_list():
    boxes = [Box(0, 0, 40, 40), Box(50, 0, 60, 60), Box(0, 90, 200, 30), Box(100, 100, 55, 55)]
    assert closest_face(boxes) is boxes[2]  # 6000 is the largest area


def test_closest_face_ties_keep_the_first():
    first, same_area, same_box = Box(0, 0, 100, 100), Box(300, 0, 50, 200), Box(0, 0, 100, 100)
    assert closest_face([first, same_area]) is first
    assert closest_face([first, same_box]) is first
    assert closest_face([Box(5, 5, 10, 10)]) == Box(5, 5, 10, 10)


def test_closest_face_of_nothing_is_a_face_detection_error():
    with pytest.raises(StepError) as info:
        closest_face([])
    assert info.value.step == STEP_FACE_DETECTION
    assert info.value.reason == "no face found"


# --------------------------------------------------------------------------- detection


def test_equalised_grey_is_uint8_of_the_image_size_and_spreads_the_histogram(greys):
    img = read_image(ALL_FIXTURES[0])
    g = greys[ALL_FIXTURES[0].stem]
    assert g.dtype == np.uint8 and g.shape == img.shape[:2]
    assert g.min() <= 5 and g.max() == 255
    np.testing.assert_array_equal(g, cv2.equalizeHist(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)))


@pytest.mark.parametrize("fixture", ALL_FIXTURES, ids=lambda p: p.stem)
def test_each_fixture_has_one_plausible_face(fixture, greys):
    grey = greys[fixture.stem]
    h, w = grey.shape
    faces = detect_faces(grey)
    assert len(faces) == 1, faces
    b = faces[0]
    assert 0.30 * w <= b.w <= 0.60 * w, f"face side {b.w} of a {w} px wide image"
    assert b.w == b.h, "Haar boxes are square"
    cx, cy = b.x + b.w / 2, b.y + b.h / 2
    assert abs(cx - w / 2) < 0.1 * w, f"face centre x {cx} not near the middle of {w}"
    assert 0.35 * h < cy < 0.75 * h, f"face centre y {cy} in a {h} px high portrait"
    assert b.x >= 0 and b.y >= 0 and b.x + b.w <= w and b.y + b.h <= h


@pytest.mark.parametrize("fixture", ALL_FIXTURES, ids=lambda p: p.stem)
def test_full_resolution_detection_finds_nearly_the_same_face(fixture, greys):
    grey = greys[fixture.stem]
    fast = detect_faces(grey)
    full = detect_faces(grey, DetectorOptions(detection_min_px=None))
    assert len(fast) == 1 and len(full) == 1, (fast, full)
    assert iou(fast[0], full[0]) > 0.7, (fast[0], full[0])


def test_detect_faces_on_a_faceless_image_is_empty():
    assert detect_faces(np.full((300, 400), 128, np.uint8)) == []


# --------------------------------------------------------------------------- several faces


@pytest.fixture(scope="module")
def two_faces(two_faces_image):
    """london_001_neutral at full size on the left, london_002_happy at 60% on the right."""
    return two_faces_image, read_image(two_faces_image)


def test_several_faces_acquire_picks_the_larger(two_faces):
    _, canvas = two_faces
    face = acquire_face(canvas)
    assert len(face.faces) == 2, face.faces
    big, small = face.faces
    assert big.area > small.area, "faces are listed largest first"
    assert face.box == big
    assert big.x + big.w / 2 < 600 < small.x + small.w / 2, "the large face is the left image, the small the right"
    assert 0.5 < small.w / big.w < 0.7, "the right face is the 60% one"


def test_several_faces_detected_in_any_order_still_pick_the_larger(two_faces):
    """The same two faces with the small one on the left, where Haar may report it first."""
    _, canvas = two_faces
    mirrored = np.ascontiguousarray(canvas[:, ::-1])
    face = acquire_face(mirrored)
    assert len(face.faces) == 2
    big, small = face.faces
    assert face.box == big and big.area > small.area
    assert small.x + small.w / 2 < 360 < big.x + big.w / 2, "the large face is now on the right"


def test_several_faces_recognize_reports_all_boxes_and_uses_the_larger(two_faces):
    path, canvas = two_faces
    r = Recognizer().recognize(path)
    assert len(r.faces) == r.faces_found == 2
    boxes = [f.face["box"] for f in r.faces]
    areas = [w * h for _, _, w, h in boxes]
    assert areas == sorted(areas, reverse=True)
    assert r.face == r.faces[0].face
    assert r.face["box"] == acquire_face(canvas).box.to_list()
    # the feature points lie on the chosen (left, larger) face
    xs = [x for x, _ in r.points.values()]
    bx, _, bw, _ = r.face["box"]
    assert bx <= min(xs) and max(xs) <= bx + bw


# --------------------------------------------------------------------------- chin extension, cropping, normalisation


@pytest.mark.parametrize("box", [Box(10, 20, 100, 100), Box(0, 0, 252, 252), Box(171, 210, 65, 65), Box(3, 4, 7, 9)])
def test_extend_to_chin_adds_the_chin_extension_to_the_height(box):
    e = extend_to_chin(box)
    assert (e.x, e.y, e.w) == (box.x, box.y, box.w)
    assert e.h == int(round(box.h * (1 + CHIN_EXTENSION)))
    assert e.h > box.h


def test_extend_to_chin_value():
    assert CHIN_EXTENSION == pytest.approx(0.10)
    assert extend_to_chin(Box(10, 20, 100, 100)) == Box(10, 20, 100, 110)
    assert extend_to_chin(Box(10, 20, 100, 100), extension=0.25) == Box(10, 20, 100, 125)
    assert extend_to_chin(Box(10, 20, 100, 100), extension=0.0) == Box(10, 20, 100, 100)


def test_crop_padded_inside_the_image_is_the_plain_crop():
    img = np.random.default_rng(0).integers(0, 256, (40, 50), dtype=np.uint8)
    np.testing.assert_array_equal(crop_padded(img, Box(5, 6, 20, 30)), img[6:36, 5:25])


def test_crop_padded_replicates_the_border_below_and_right():
    img = np.random.default_rng(1).integers(0, 256, (40, 50), dtype=np.uint8)
    crop = crop_padded(img, Box(40, 30, 20, 25))  # 10 columns and 15 rows outside
    assert crop.shape == (25, 20)
    np.testing.assert_array_equal(crop[:10, :10], img[30:40, 40:50])
    np.testing.assert_array_equal(crop[10:, :10], np.repeat(img[39:40, 40:50], 15, axis=0))  # last row repeated
    np.testing.assert_array_equal(crop[:10, 10:], np.repeat(img[30:40, 49:50], 10, axis=1))  # last column repeated
    assert (crop[10:, 10:] == img[39, 49]).all()  # the corner


def test_crop_padded_replicates_the_border_above_and_left():
    img = np.random.default_rng(2).integers(0, 256, (40, 50, 3), dtype=np.uint8)
    crop = crop_padded(img, Box(-5, -7, 15, 17))
    assert crop.shape == (17, 15, 3)
    np.testing.assert_array_equal(crop[7:, 5:], img[0:10, 0:10])
    np.testing.assert_array_equal(crop[:7, 5:], np.repeat(img[0:1, 0:10], 7, axis=0))
    np.testing.assert_array_equal(crop[7:, :5], np.repeat(img[0:10, 0:1], 5, axis=1))
    assert (crop[:7, :5] == img[0, 0]).all()


def test_crop_padded_with_a_fill_pads_with_that_grey_and_fills_a_box_off_the_image():
    img = np.random.default_rng(3).integers(0, 256, (40, 50), dtype=np.uint8)
    crop = crop_padded(img, Box(-5, 30, 20, 20), fill=128)
    np.testing.assert_array_equal(crop[:10, 5:], img[30:40, 0:15])
    assert (crop[:, :5] == 128).all() and (crop[10:] == 128).all()
    assert (crop_padded(img, Box(-30, 5, 20, 20), fill=128) == 128).all()  # wholly left of the image


def test_crop_padded_on_all_sides():
    img = np.arange(12, dtype=np.uint8).reshape(3, 4)
    crop = crop_padded(img, Box(-2, -1, 8, 5))
    assert crop.shape == (5, 8)
    np.testing.assert_array_equal(crop[1:4, 2:6], img)
    np.testing.assert_array_equal(crop, cv2.copyMakeBorder(img, 1, 1, 2, 2, cv2.BORDER_REPLICATE))


def test_normalise_gives_the_270x300_face():
    grey = np.random.default_rng(3).integers(0, 256, (600, 600), dtype=np.uint8)
    for box in (Box(100, 100, 252, 277), Box(0, 0, 600, 600), Box(200, 200, MIN_FACE_SIZE, 70), Box(400, 450, 250, 275)):
        out = normalise(grey, box)
        assert out.shape == (FACE_HEIGHT, FACE_WIDTH) == (300, 270)
        assert out.dtype == np.uint8


def test_normalise_keeps_the_content_in_place():
    """A vertical ramp stays a ramp: top row dark, bottom row bright, left equals right."""
    grey = np.tile(np.linspace(0, 255, 600).astype(np.uint8)[:, None], (1, 600))
    out = normalise(grey, Box(0, 0, 600, 600)).astype(int)
    assert out[0].max() < 5 and out[-1].min() > 250
    assert (np.diff(out[:, 135]) >= 0).all()
    assert np.abs(out[:, 0] - out[:, -1]).max() <= 1  # INTER_AREA rounding


def test_normalise_pads_a_box_reaching_below_the_image():
    """A chin-extended box of a cropped portrait reaches past the bottom: replicated, not stretched."""
    grey = np.zeros((300, 300), np.uint8)
    grey[-1] = 200  # the last row
    out = normalise(grey, Box(0, 0, 270, 330))  # 30 rows below the image
    assert out.shape == (300, 270)
    assert (out[-20:] == 200).all(), "rows below the image replicate the last row"
    assert (out[:250] == 0).all()


@pytest.mark.parametrize("box", [Box(0, 0, MIN_FACE_SIZE - 1, MIN_FACE_SIZE + 10), Box(0, 0, 30, 30), Box(0, 0, 100, 5)])
def test_normalise_refuses_a_box_under_the_minimum(box):
    with pytest.raises(StepError) as info:
        normalise(np.zeros((200, 200), np.uint8), box)
    assert info.value.step == STEP_NORMALISATION
    assert "too small" in info.value.reason and str(MIN_FACE_SIZE) in info.value.reason


# --------------------------------------------------------------------------- the acquired face


@pytest.mark.parametrize("fixture", ALL_FIXTURES, ids=lambda p: p.stem)
def test_acquire_face_is_detection_then_chin_extension_then_normalisation(fixture):
    img = read_image(fixture)
    face = acquire_face(img)
    grey = equalised_grey(img)
    assert face.faces == tuple(detect_faces(grey))
    assert face.box == closest_face(list(face.faces))
    assert face.extended_box == extend_to_chin(face.box)
    assert face.grey.shape == (FACE_HEIGHT, FACE_WIDTH) and face.grey.dtype == np.uint8
    np.testing.assert_array_equal(face.grey, normalise(grey, face.extended_box))


def test_acquire_face_with_no_face_is_a_face_detection_error():
    with pytest.raises(StepError) as info:
        acquire_face(np.full((300, 300, 3), 90, np.uint8))
    assert info.value.step == STEP_FACE_DETECTION


def test_face_to_input_maps_the_normalised_corners_to_the_extended_box():
    box = Box(171, 210, 252, 252)
    eb = extend_to_chin(box)
    face = Face(box=box, extended_box=eb, faces=(box,), grey=np.zeros((FACE_HEIGHT, FACE_WIDTH), np.uint8))
    out = face.to_input(np.array([[0, 0], [FACE_WIDTH, FACE_HEIGHT], [FACE_WIDTH / 2, FACE_HEIGHT / 2], [FACE_WIDTH, 0]]))
    assert out.shape == (4, 2)
    np.testing.assert_allclose(out[0], [eb.x, eb.y])
    np.testing.assert_allclose(out[1], [eb.x + eb.w, eb.y + eb.h])
    np.testing.assert_allclose(out[2], [eb.x + eb.w / 2, eb.y + eb.h / 2])
    np.testing.assert_allclose(out[3], [eb.x + eb.w, eb.y])
    np.testing.assert_allclose(face.to_input([10, 20]), [[eb.x + 10 * eb.w / FACE_WIDTH, eb.y + 20 * eb.h / FACE_HEIGHT]])


def test_face_to_input_on_a_real_face_lands_on_the_same_pixels():
    """A pixel of the normalised face and the input pixel to_input maps it to look alike."""
    img = read_image(ALL_FIXTURES[0])
    face = acquire_face(img)
    grey = equalised_grey(img)
    ys, xs = np.mgrid[20:280:20, 20:250:20]
    pts = np.column_stack([xs.ravel(), ys.ravel()]).astype(float)
    back = np.round(face.to_input(pts)).astype(int)
    a = face.grey[ys.ravel(), xs.ravel()].astype(float)
    b = grey[back[:, 1], back[:, 0]].astype(float)
    assert np.corrcoef(a, b)[0, 1] > 0.9


def test_a_face_the_shrunk_search_misses_is_found_by_the_retry():
    """frl_london 005: nothing at 20% scale steps on the shrunk image; the retry at the thesis's
    10% steps on a larger one finds it (6 of the 204 London faces)."""
    img = read_image(Path(__file__).parent / "fixtures_detection" / "london_005_neutral.jpg")
    with pytest.raises(StepError, match="no face"):
        acquire_face(img, DetectorOptions(retry=False, fallback=False))
    face = acquire_face(img, DetectorOptions())
    assert 0.25 * 600 < face.box.w < 0.6 * 600
    assert 150 < face.box.x + face.box.w / 2 < 450


def test_the_screen_lets_the_retry_find_a_face_the_fallback_sees():
    """frl_london 005 again: the first search finds nothing, the fallback detector's look sees the
    face, so the cascade's retry runs and finds it, the same box as without the screen."""
    grey = equalised_grey(read_image(Path(__file__).parent / "fixtures_detection" / "london_005_neutral.jpg"))
    glance = Glance(grey, DetectorOptions())
    screened = find_faces(grey, DetectorOptions(), glance=glance)
    assert len(glance.detections) == 1  # it looked, and saw the face
    assert screened == find_faces(grey, DetectorOptions(screen=False))
    assert screened[1] == ("haar",)  # the cascade's retry's box, not the fallback's


NO_FACE = Path(__file__).parent / "fixtures_no_face"


@pytest.mark.parametrize("name", ["brick", "grass", "gravel", "hubble", "rocket"])
def test_on_an_image_without_a_face_the_screen_ends_the_search(name):
    """scikit-image's sample photos of 512-640 px (textures, a deep field, a launch): the first
    search finds no face and the fallback detector's look sees none, so the search ends."""
    grey = equalised_grey(read_image(NO_FACE / f"{name}.jpg"))
    glance = Glance(grey, DetectorOptions())
    assert find_faces(grey, DetectorOptions(), glance=glance) == ([], (), ())
    assert glance.sees_no_face() and glance.detections == []
    with pytest.raises(StepError, match="no face") as err:
        Recognizer().recognize(NO_FACE / f"{name}.jpg")
    assert err.value.step == STEP_FACE_DETECTION


def test_the_screen_does_not_trust_the_look_for_small_faces():
    """A 400x300 photo: the smallest face searched is 60 px, under SCREEN_MIN_FACE, where the
    fallback detector misses faces; the cascade searches in full, as without the screen."""
    grey = equalised_grey(read_image(NO_FACE / "clock.jpg"))
    glance = Glance(grey, DetectorOptions())
    assert glance.min_side < SCREEN_MIN_FACE and not glance.sees_no_face()
    assert find_faces(grey, DetectorOptions(), glance=glance) == find_faces(grey, DetectorOptions(screen=False))


def grass_and_rocket() -> tuple[np.ndarray, np.ndarray]:
    """Two of the faceless photos enlarged twice, where the cascade's later searches find false faces."""
    return tuple(cv2.resize(read_image(NO_FACE / f"{name}.jpg"), None, fx=2, fy=2) for name in ("grass", "rocket"))


def test_the_screen_drops_the_false_faces_of_the_later_searches():
    """Enlarged twice and searched down to 0.1 of the shorter side: without the screen the
    cascade's retry finds a "face" in grass and the default recogniser's rotated search one in
    a rocket launch, then answered with an emotion; the fallback detector sees no face in
    either, and with the screen they have none."""
    options = DetectorOptions(min_face_fraction=0.1, verify=False)
    grass, rocket = grass_and_rocket()
    assert detect_faces(equalised_grey(grass), replace(options, screen=False))
    assert not detect_faces(equalised_grey(grass), options)
    assert Recognizer(detector=replace(options, screen=False)).recognize(rocket).face["rotation"] != 0.0
    with pytest.raises(StepError, match="no face"):
        Recognizer(detector=options).recognize(rocket)


def test_the_verification_drops_the_false_faces_of_the_later_searches():
    """The same two photos without the screen: the fallback detector, looking at each false face
    of the retry and of the rotated search, finds no face there, so the cascade's are dropped."""
    options = DetectorOptions(min_face_fraction=0.1, screen=False)
    grass, rocket = grass_and_rocket()
    grey = equalised_grey(grass)
    (false,) = detect_faces(grey, replace(options, verify=False))
    assert false.w >= VERIFY_MIN_FACE and blazeface.face_score(grey, (false.x, false.y, false.w)) < blazeface.MIN_SCORE
    assert verified_faces(grey, [false], options) == []
    # A box under VERIFY_MIN_FACE is left alone, where BlazeFace doesn't tell faces from textures,
    # but in a turned image (the rotated search's, every_size).
    small = Box(false.x, false.y, VERIFY_MIN_FACE - 1, VERIFY_MIN_FACE - 1)
    assert verified_faces(grey, [small], options) == [small]
    assert verified_faces(grey, [small], options, every_size=True) == []
    assert detect_faces(grey, options) == []
    with pytest.raises(StepError, match="no face"):
        Recognizer(detector=options).recognize(rocket)


# frl_london 092's neutral face cut to a square about it, 256 px, the face filling it as
# taiwanese's do (tests/fixtures_detection/ATTRIBUTION.md).
NESTED = Path(__file__).parent / "fixtures_detection" / "london_092_neutral_256.jpg"


@pytest.mark.parametrize("degrees", [90.0, -90.0])
def test_a_small_false_face_inside_a_face_on_its_side_is_dropped(degrees):
    """The face turned on its side: the cascade's first search finds nothing, its retry a box of
    a quarter of the image inside the face, under VERIFY_MIN_FACE (which BlazeFace doesn't tell
    from textures, so the code before kept it, and the face was read from it upright). BlazeFace's
    look at the whole image sees the face, NESTED_GROWTH times that box or more, about it."""
    from emrec.acquisition import NESTED_GROWTH, _search, smallest_face_px
    from emrec.groundtruth import rotated

    options = DetectorOptions()
    image = rotated(read_image(NESTED), np.zeros((0, 2)), degrees)[0]
    grey = equalised_grey(image)
    (false,), retried, _ = _search(grey, options, smallest_face_px(grey, options))
    assert retried and false.w < VERIFY_MIN_FACE
    assert Glance(grey, options).encloses(false) and not Glance(grey, options).encloses(Box(0, 0, 200, 200))
    assert NESTED_GROWTH * false.w <= max(grey.shape)
    assert detect_faces(grey, options) == []
    # The face is found by the fallback, turned upright and found there by the cascade, whole.
    face = Recognizer().recognize(image).face
    assert face["detector"] == "haar" and face["box"][2] > 2 * false.w
    assert blazeface.angle_between(face["rotation"], -degrees) < 10


def test_a_face_the_first_search_finds_upside_down_is_verified():
    """The same face upside down: the cascade's first search finds it the wrong way up, grouped
    from WEAK_NEIGHBOURS windows or fewer (upright: many more), so it is verified as the later
    searches' faces are, and BlazeFace's looks with the cascade's opinion hold it the other way
    up. The code before read it upside down; now it is turned upright."""
    from emrec.acquisition import _search, smallest_face_px
    from emrec.groundtruth import rotated

    options = DetectorOptions()
    upright = read_image(NESTED)
    image = rotated(upright, np.zeros((0, 2)), 180.0)[0]
    grey = equalised_grey(image)
    (found,), retried, weak = _search(grey, options, smallest_face_px(grey, options))
    assert not retried and weak == [found] and found.w >= VERIFY_MIN_FACE
    upright_grey = equalised_grey(upright)
    assert _search(upright_grey, options, smallest_face_px(upright_grey, options))[2] == []
    assert detect_faces(grey, replace(options, verify=False)) == [found]
    assert detect_faces(grey, options) == []
    face = Recognizer().recognize(image).face
    assert face["detector"] == "haar" and blazeface.angle_between(face["rotation"], 180.0) < 10


def test_a_small_true_face_is_not_enclosed():
    """A fixture face shrunk to 64 px in a 320 px grey frame: the cascade's box and BlazeFace's
    own box are the same face, about the same size, so nothing encloses it."""
    img = cv2.resize(read_image(FIXTURES / "london_001_neutral.jpg"), (150, 150), interpolation=cv2.INTER_AREA)
    frame = np.full((320, 320, 3), 128, np.uint8)
    frame[85:235, 85:235] = img
    grey = equalised_grey(frame)
    options = DetectorOptions(min_face_fraction=0.1)
    faces = detect_faces(grey, replace(options, verify=False))
    assert faces and faces[0].w < VERIFY_MIN_FACE
    assert not Glance(grey, options).encloses(faces[0])
    assert verified_faces(grey, faces[:1], options) == faces[:1]


def test_the_cat_is_no_face():
    """chelsea, the cat of the faceless photos: unverified, the default model's rotated search finds
    a face in the image turned by -20 degrees (80 px; dropped, the bordered search finds it 78 px)
    and answers it with an emotion; verified, no face."""
    cat = read_image(NO_FACE / "chelsea.jpg")
    assert Recognizer(detector=DetectorOptions(verify=False)).recognize(cat).face["rotation"]
    with pytest.raises(StepError, match="no face"):
        Recognizer().recognize(cat)


def test_a_turned_face_is_the_square_warp_normalised_made_when_first_used():
    """The aligned pass warps the extended box's pixels only, and later: the same 270x300 face as
    the warp of the 1.7-side square about the face, normalised; the frame is that square."""
    import copy
    import pickle

    img = read_image(ALL_FIXTURES[0])
    first = acquire_face(img)
    c = first.box_corners(first.box).mean(axis=0)
    b = first.box
    turned = Box(int(round(c[0] - b.w / 2)), int(round(c[1] - b.h / 2)), b.w, b.h)
    face = acquire_face(img, rotation=7.0, centre=(float(c[0]), float(c[1])), box=turned, greys=first.input_greys,
                        detected=first.detected)
    assert face.detected == first.detected
    assert callable(face.__dict__["_deferred_grey"]) and callable(face.__dict__["_deferred_frame"])
    raw, grey = first.input_greys
    side = int(1.7 * max(b.w, b.h))
    to_frame = cv2.getRotationMatrix2D((float(c[0]), float(c[1])), 7.0, 1.0)
    to_frame[:, 2] -= (c[0] - side / 2.0, c[1] - side / 2.0)
    square = cv2.warpAffine(grey, to_frame, (side, side), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    np.testing.assert_array_equal(face.grey, normalise(square, face.extended_box))
    np.testing.assert_array_equal(face.frame, cv2.warpAffine(raw, to_frame, (side, side), flags=cv2.INTER_LINEAR,
                                                             borderMode=cv2.BORDER_REPLICATE))
    assert not callable(face.__dict__["_deferred_grey"])  # made once, kept
    unmade = acquire_face(img, rotation=7.0, centre=(float(c[0]), float(c[1])), box=turned, greys=first.input_greys)
    for other in (pickle.loads(pickle.dumps(unmade)), copy.deepcopy(unmade)):
        np.testing.assert_array_equal(other.grey, face.grey)
        np.testing.assert_array_equal(other.frame, face.frame)


def test_a_deferred_normalisation_still_fails_at_acquisition():
    img = read_image(ALL_FIXTURES[0])
    with pytest.raises(StepError) as info:
        acquire_face(img, box=Box(10, 10, MIN_FACE_SIZE - 5, MIN_FACE_SIZE - 5))
    assert info.value.step == STEP_NORMALISATION


def test_detector_options_refuse_a_smallest_face_that_is_no_share():
    """min_face_fraction is a share of the shorter side in (0, 1]; anything else is refused when
    the options are made, not when the first image is searched. emrec exports them."""
    assert emrec.DetectorOptions is DetectorOptions
    assert DetectorOptions(min_face_fraction=1).min_face_fraction == 1
    assert DetectorOptions(min_face_fraction=0.05).min_face_fraction == 0.05
    for bad in (0, -0.1, 1.5, float("nan"), True, "0.1"):
        with pytest.raises(ValueError, match=r"share of the image's shorter side in \(0, 1\]"):
            DetectorOptions(min_face_fraction=bad)


def test_area_shrink_is_one_step_under_the_limit_and_halves_a_large_photo_first():
    grey = equalised_grey(read_image(FIXTURES / "london_001_happy.jpg"))
    # Under the limit (every image of the figures): OpenCV's one step, to the pixel.
    for size, scale in (((270, 300), None), (None, 0.3)):
        np.testing.assert_array_equal(area_shrink(grey, size, scale),
                                      cv2.resize(grey, size, fx=scale or 0, fy=scale or 0, interpolation=cv2.INTER_AREA))
    # A phone-sized copy (4.3x, 6.7 MP): halved first, then the rest, to the size one step gives,
    # and the same picture: most pixels within a grey level, a few more at sharp edges.
    large = cv2.resize(grey, None, fx=4.3, fy=4.3, interpolation=cv2.INTER_CUBIC)
    assert large.size >= LARGE_SHRINK_PIXELS
    for size, scale in (((270, 300), None), (None, 24 / (0.2 * large.shape[0]))):
        one = cv2.resize(large, size, fx=scale or 0, fy=scale or 0, interpolation=cv2.INTER_AREA)
        mine = area_shrink(large, size, scale)
        assert mine.shape == one.shape and mine.dtype == np.uint8
        assert not np.array_equal(mine, one)  # the large path is another computation
        diff = np.abs(mine.astype(int) - one)
        assert np.median(diff) <= 1 and diff.mean() < 3
    # The cascade finds the face of the large copy where it finds it on the image itself.
    small, big = detect_faces(grey)[0], detect_faces(large)[0]
    assert iou(Box(*(int(round(v / 4.3)) for v in big.to_list())), small) > 0.85


def test_shrink_for_detection_in_one_area_step():
    grey = equalised_grey(read_image(FIXTURES / "london_001_happy.jpg"))
    # One area shrink at every scale, a 256 px taiwanese image's (~2 times) and a large image's
    # (3 times or more): the whole-factor fast path moved London's Haar boxes by 2.9% of their side.
    for scale in (0.47, 24 / 136):
        np.testing.assert_array_equal(shrunk_for_detection(grey, scale),
                                      cv2.resize(grey, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA))
    # The face found on it is the face found at full resolution by the thesis's arguments.
    fast = detect_faces(grey)[0]
    thesis = detect_faces(grey, DetectorOptions.thesis())[0]
    assert iou(fast, thesis) > 0.7


def face_crop(image: np.ndarray, box: Box, margin: float, side: int = 256) -> tuple[np.ndarray, Box]:
    """A face crop as another detector gives one: bench_crops.py's square of (1 + 2 margin) box
    sides about the face, `side` pixels, and the box in the crop's pixels."""
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    try:
        from bench_crops import crop
    finally:
        sys.path.pop(0)
    return crop(image, box, margin, side)


def test_a_face_crop_tighter_than_the_cascades_box_is_found_with_a_border():
    """Crops a tenth inside the cascade's box (as dlib's and BlazeFace's boxes are): without the
    head around it the cascade finds no face in most; where it finds none, the bordered search
    finds the face, its box running off the crop where the whole image's box lies. (Where its
    first search finds a small false face instead, there is no second search: london_003_neutral;
    at 512 px that false face is the retry's, which is verified: the next test.)"""
    searched = 0
    for fixture in ALL_FIXTURES:
        image = read_image(fixture)
        crop, expected = face_crop(image, detect_faces(equalised_grey(image))[0], -0.1)
        grey = equalised_grey(crop)
        if detect_faces(grey, DetectorOptions(crop_border=0.0)):
            continue
        searched += 1
        found = detect_faces(grey)
        assert len(found) == 1 and iou(found[0], expected) > 0.65, fixture.name
        assert found[0].x < 0 and found[0].y < 0
    assert searched >= 5


def test_the_verification_lets_the_bordered_search_find_a_tight_crops_face():
    """A crop a tenth inside the cascade's box (bench_crops.py's margin -0.1, 512 px): the first
    search finds nothing, its retry a false face of a fifth of the crop, which hid the face from
    the bordered search; dropped, the bordered search finds the face (the crop's whole side)."""
    image = read_image(FIXTURES / "london_003_neutral.jpg")
    crop, expected = face_crop(image, detect_faces(equalised_grey(image))[0], -0.1, 512)
    grey = equalised_grey(crop)
    (false,) = detect_faces(grey, DetectorOptions(verify=False))
    assert false.w < 512 / 4
    (face,) = detect_faces(grey)
    assert face.w > 512 and iou(face, expected) > 0.7


def test_a_crop_to_the_cascades_own_box_is_found_whole_not_as_its_inner_face():
    """Cropped to its own box the cascade finds the inner face, a fifth smaller (the crop's point
    errors and answers in bench_crops.py); with the border, the face of the whole image."""
    image = read_image(FIXTURES / "london_002_happy.jpg")
    crop, expected = face_crop(image, detect_faces(equalised_grey(image))[0], 0.0)
    grey = equalised_grey(crop)
    inner = detect_faces(grey, DetectorOptions(crop_border=0.0))[0]
    assert inner.w < 0.85 * expected.w and iou(inner, expected) < 0.7
    found = detect_faces(grey)[0]
    assert found.w >= 1.2 * inner.w and iou(found, expected) > 0.85


@pytest.mark.parametrize("fixture", ALL_FIXTURES, ids=lambda p: p.stem)
def test_the_bordered_search_leaves_whole_photos_alone(fixture, greys):
    """A face under FACE_CROP_SHARE of the shorter side is not searched again: the same boxes."""
    from emrec.acquisition import FACE_CROP_SHARE

    grey = greys[fixture.stem]
    found = detect_faces(grey)
    assert found and found[0].w < FACE_CROP_SHARE * min(grey.shape)
    assert found == detect_faces(grey, DetectorOptions(crop_border=0.0))


def test_detector_options_crop_border_is_a_share_and_off_in_the_thesis_options():
    assert DetectorOptions().crop_border == 0.25 and DetectorOptions.thesis().crop_border == 0
    for bad in (-0.1, 1.5, float("nan"), True, "0.1"):
        with pytest.raises(ValueError, match=r"crop_border is a share"):
            DetectorOptions(crop_border=bad)
