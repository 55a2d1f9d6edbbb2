"""The fallback face detector (emrec.blazeface): BlazeFace where the Haar cascade finds nothing,
as the box the cascade would give. Real LiteRT and OpenCV on the London fixtures (CC BY)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from emrec import EMOTIONS, Recognizer, blazeface
from emrec.acquisition import (
    Box,
    DetectorOptions,
    Glance,
    acquire_face,
    detect_faces,
    equalised_grey,
    fallback_faces,
    find_faces,
)
from emrec.errors import STEP_FACE_DETECTION, StepError
from emrec.imageio import read_image
from emrec.landmarks import detect_landmarks
from test_acquisition import iou  # noqa: E402  (the tests folder)

FIXTURES = Path(__file__).parent / "fixtures"
FACES = sorted(FIXTURES.glob("london_*.jpg"))
MASKED = FIXTURES / "london_003_neutral.jpg"  # masked, the cascade misses it (001 and 002 it finds)


def masked(img: np.ndarray) -> np.ndarray:
    """A surgical mask drawn as bench_occlusion draws it: the jaw line from cheek to cheek closed
    over the nose's ridge, filled light blue, from the unmasked face's 68 landmarks."""
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    marks = detect_landmarks(grey, acquire_face(img).box)
    out = img.copy()
    outline = np.vstack([marks[1:16], marks[28:29]])
    cv2.fillPoly(out, [np.round(outline).astype(np.int32)], (225, 205, 170), cv2.LINE_AA)
    return out


@pytest.fixture(scope="module")
def masked_face() -> np.ndarray:
    img = masked(read_image(MASKED))
    # The premise: the cascade (and its retry) finds no face under the mask.
    assert detect_faces(equalised_grey(img)) == []
    return img


def test_the_anchors_are_mediapipes_896_short_range_ones():
    a = blazeface.anchors()
    assert a.shape == (896, 2)
    # 16x16 cells at stride 8, two anchors each, then 8x8 cells at stride 16, six anchors each.
    np.testing.assert_allclose(a[:2], [[0.5 / 16, 0.5 / 16]] * 2)
    np.testing.assert_allclose(a[512:518], [[0.5 / 8, 0.5 / 8]] * 6)
    assert a.min() > 0 and a.max() < 1


def test_overlapping_detections_merge_by_their_scores_and_weak_ones_are_dropped():
    boxes = np.zeros((896, 16), np.float32)
    scores = np.full(896, -10.0, np.float32)
    # Two anchors of the same cell predict boxes 40 px wide about it, 4 px apart; a third elsewhere is weak.
    boxes[0, :4] = (0, 0, 40, 40)
    boxes[1, :4] = (4, 0, 40, 40)
    boxes[600, :4] = (0, 0, 40, 40)
    scores[0], scores[1], scores[600] = 3.0, 1.0, -1.0
    found = blazeface.decode(boxes, scores)
    assert len(found) == 1
    corners, keypoints, score = found[0]
    s0, s1 = 1 / (1 + np.exp(-3.0)), 1 / (1 + np.exp(-1.0))
    centre_x = blazeface.anchors()[0, 0] + (4 / 128) * s1 / (s0 + s1)
    np.testing.assert_allclose(corners, [centre_x - 20 / 128, 1 / 32 - 20 / 128, centre_x + 20 / 128, 1 / 32 + 20 / 128], atol=1e-6)
    assert keypoints.shape == (6, 2)
    assert score == pytest.approx(s0)
    assert blazeface.decode(boxes, np.full(896, -10.0, np.float32)) == []


@pytest.mark.parametrize("path", FACES, ids=lambda p: p.stem)
def test_its_boxes_are_the_cascades_where_both_find_the_face(path):
    grey = equalised_grey(read_image(path))
    haar = detect_faces(grey)[0]
    found = blazeface.detect(grey)
    assert len(found) == 1 and found[0].score > 0.8
    left, right = found[0].keypoints[:2]
    assert left[0] < right[0]  # the eye on the viewer's left first
    box = fallback_faces(grey)[0]
    # Over the 1,432 taiwanese and London faces both find: median IoU 0.91, 1% under 0.73 (the
    # cascade's sides come in steps of 1.2).
    assert iou(box, haar) > 0.7, (box, haar)


def test_a_masked_face_the_cascade_misses_is_found_by_the_fallback(masked_face):
    with pytest.raises(StepError) as info:
        acquire_face(masked_face, DetectorOptions(fallback=False))
    assert info.value.step == STEP_FACE_DETECTION
    face = acquire_face(masked_face)
    assert face.found_by == "blazeface"
    unmasked = acquire_face(read_image(MASKED))
    assert unmasked.found_by == "haar"
    assert iou(face.box, unmasked.box) > 0.75


def test_the_result_says_which_detector_found_the_face(masked_face, tmp_path):
    path = tmp_path / "masked.jpg"
    cv2.imwrite(str(path), masked_face)
    result = Recognizer().recognize(path)
    assert result.face["detector"] == "blazeface"
    assert result.emotion in EMOTIONS
    # The thesis's contour step finds the face too, and then no mouth under the mask: an error
    # of that step, not a wrong answer.
    with pytest.raises(StepError, match="no contour found for the mouth"):
        Recognizer(points="contour").recognize(path)
    assert Recognizer().recognize(FACES[0]).face["detector"] == "haar"
    with pytest.raises(StepError, match="no face"):
        Recognizer(detector=DetectorOptions(fallback=False)).recognize(path)


def test_the_command_line_says_the_fallback_found_the_face(masked_face, tmp_path):
    path = tmp_path / "masked.jpg"
    cv2.imwrite(str(path), masked_face)
    proc = subprocess.run([sys.executable, "-m", "emrec.cli", "recognize", str(path), str(FACES[0])],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    masked_line, plain_line = (line for line in proc.stdout.splitlines() if line.endswith(" ms"))
    assert masked_line.startswith(f"{path}: ")
    assert "face found by the fallback detector" in masked_line
    assert "fallback" not in plain_line
    # --no-fallback: the cascade alone, as the thesis detected faces; the masked face is an error.
    alone = subprocess.run([sys.executable, "-m", "emrec.cli", "recognize", "--no-fallback", str(path)],
                           capture_output=True, text=True, timeout=300)
    assert alone.stdout.strip() == f"{path}: error: face detection failed: no face found", (alone.stdout, alone.stderr)


def test_the_thesis_detection_has_no_fallback():
    assert DetectorOptions().fallback and not DetectorOptions.thesis().fallback
    # Nor the screen, which is the fallback's look (DetectorOptions.screens).
    assert DetectorOptions().screens and not DetectorOptions.thesis().screens
    assert not DetectorOptions(fallback=False).screens
    # Nor the verification of the cascade's faces, which is the fallback's too.
    assert DetectorOptions().verifies and not DetectorOptions.thesis().verifies
    assert not DetectorOptions(fallback=False).verifies


@pytest.mark.parametrize("path", FACES[:2], ids=lambda p: p.stem)
def test_the_cascades_faces_are_verified_and_a_box_beside_them_is_not(path):
    """face_score looks at a square of two box sides about a box: on the cascade's face it finds
    the face (the 1,436 taiwanese and London photos' faces all score 0.82 or more); on a box
    of the same size on the plain background beside the face, none."""
    grey = equalised_grey(read_image(path))
    face = detect_faces(grey)[0]
    assert blazeface.face_score(grey, (face.x, face.y, face.w)) > 0.8
    beside = (0, face.y, face.w // 2)  # half the size, at the image's left edge (the square runs off it)
    assert blazeface.face_score(grey, beside) < blazeface.MIN_SCORE


def test_a_face_box_running_off_the_image_is_verified_on_a_mid_grey_square():
    """A tight crop of the face, a sixth inside the cascade's box: the box runs off every side;
    the square is filled with mid-grey and the face is found there, where on the crop with its
    edge pixels replicated (as the bordered search's cascade sees it) it is not."""
    grey = equalised_grey(read_image(FIXTURES / "london_003_happy.jpg"))
    b = detect_faces(grey)[0]
    crop = grey[b.y + b.h // 6:b.y + b.h - b.h // 6, b.x + b.w // 6:b.x + b.w - b.w // 6]
    assert blazeface.face_score(crop, (-(b.w // 6), -(b.h // 6), b.w)) > blazeface.MIN_SCORE
    replicated = cv2.copyMakeBorder(crop, b.w, b.w, b.w, b.w, cv2.BORDER_REPLICATE)
    assert blazeface.face_score(replicated, (b.w - b.w // 6, b.w - b.h // 6, b.w)) < blazeface.MIN_SCORE


def test_the_fallback_takes_its_faces_from_the_screens_look(masked_face):
    """The masked face: the cascade's first search finds nothing, the screen's look sees the
    face, the cascade's further searches find nothing either, and the fallback's faces are those
    of the same look (one network run an image), as a fallback with no look taken finds them."""
    grey = equalised_grey(masked_face)
    glance = Glance(grey, DetectorOptions())
    faces, detectors, turns = find_faces(grey, DetectorOptions(), glance=glance)
    assert detectors == ("blazeface",) and turns == (0.0,) and faces == fallback_faces(grey)
    assert faces == [Box(x, y, side, side) for x, y, side in (d.haar_box() for d in glance.detections)]
    with pytest.raises(ValueError, match="upright"):  # a turned frame is another image
        acquire_face(masked_face, rotation=10.0, glance=glance)


def test_the_fallback_keeps_the_smallest_face_searched(masked_face):
    grey = equalised_grey(masked_face)
    side = fallback_faces(grey)[0].w
    assert fallback_faces(grey, DetectorOptions(min_face_fraction=min(1.0, 1.05 * side / min(grey.shape)))) == []


def test_its_windows_hold_the_smallest_face_searched():
    # A face as large as the whole image's square needs: one run, the whole image letterboxed.
    assert blazeface.windows(256, 256, 51) == [(0, 0, 256)]
    assert blazeface.windows(681, 1024) == [(0, 0, 1024)]
    # The default smallest face of a 1024x681 photo is 136 px, 0.13 of the 1024 px square:
    # squares of the shorter side are searched too, overlapping by more than the 164 px (0.16 of
    # the 1024 px square) from which the whole image's run finds a face.
    assert blazeface.windows(681, 1024, 136) == [(0, 0, 1024), (0, 0, 681), (343, 0, 681)]
    for x, y, side in blazeface.windows(400, 1600, 40):
        assert 0 <= x <= 1600 - side and 0 <= y <= 400 - side or side == 1600
    sides = sorted({side for _, _, side in blazeface.windows(400, 1600, 40)})
    assert sides[0] >= 40 / blazeface.SMALLEST_SHARE - 1 and sides[:-1] == [250, 400]
    # A strip of an image: the squares of a size are capped, spread over its whole length.
    strip = blazeface.windows(24, 10000, 24)
    assert len(strip) == 1 + blazeface.MAX_WINDOWS and strip[-1] == (10000 - 24, 0, 24)


def masked_group() -> np.ndarray:
    """Three London faces in a row, 400 px each (1200x400): the middle one masked."""
    faces = (read_image(FACES[0]), masked(read_image(MASKED)), read_image(FIXTURES / "london_002_happy.jpg"))
    return np.hstack([cv2.resize(f, (400, 400), interpolation=cv2.INTER_AREA) for f in faces])


@pytest.fixture(scope="module")
def group(masked_face) -> np.ndarray:  # masked_face: the premise that the cascade misses it
    return masked_group()


def tile_of(box) -> int:
    return int((box.x + box.w / 2) // 400)


def test_in_a_wide_group_photo_the_fallback_finds_the_faces_its_whole_image_run_misses(group):
    grey = equalised_grey(group)
    assert {tile_of(b) for b in detect_faces(grey)} == {0, 2}  # the cascade misses the masked face
    # Letterboxed into one 128 px square the faces are a seventh of its side: BlazeFace misses some.
    whole = [d for d in blazeface.detect(grey)]
    assert len(whole) < 3
    found = fallback_faces(grey)  # the default smallest face, 80 px: squares of 400 px searched
    assert sorted(tile_of(b) for b in found) == [0, 1, 2]


def test_a_face_running_off_a_wide_images_edge_is_found_in_its_squares(group):
    """The group's left face moved so that its box starts left of the image: the squares' search
    keeps it (only edges inside the image cut detections away)."""
    shifted = np.ascontiguousarray(group[:, 150:])  # the left face's box now starts left of x 0
    grey = equalised_grey(shifted)
    assert min(d.corners[0, 0] for d in blazeface.detect(grey, 80)) < 0
    assert 0 in {tile_of(Box(b.x + 150, b.y, b.w, b.h)) for b in fallback_faces(grey)}


def test_both_detectors_add_the_faces_the_cascade_missed_beside_the_ones_it_found(group, tmp_path):
    default = Recognizer().recognize(group)
    assert [f.face["detector"] for f in default.faces] == ["haar", "haar"]
    both = Recognizer(detector=DetectorOptions(both_detectors=True)).recognize(group)
    assert len(both.faces) == both.faces_found == 3 and all(f.error is None for f in both.faces)
    assert both.detectors == tuple(f.face["detector"] for f in both.faces) and default.detectors == ("haar", "haar")
    by_tile = {tile_of(Box(*f.face["box"])): f for f in both.faces}
    assert {t: f.face["detector"] for t, f in by_tile.items()} == {0: "haar", 1: "blazeface", 2: "haar"}
    # The cascade's faces are recognised as without the second detector.
    for f in default.faces:
        same = by_tile[tile_of(Box(*f.face["box"]))]
        assert same.face == f.face and same.emotion == f.emotion
    with pytest.raises(ValueError, match="without the fallback"):
        DetectorOptions(both_detectors=True, fallback=False)
    path = tmp_path / "group.png"
    cv2.imwrite(str(path), group)
    proc = subprocess.run([sys.executable, "-m", "emrec.cli", "recognize", "--both-detectors", "--all-faces", str(path)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = [line for line in proc.stdout.splitlines() if line.startswith(f"{path} face ")]
    assert len(lines) == 3 and sum("face found by the fallback detector" in line for line in lines) == 1
    # The one-line output recognises the closest face only; -v counts the faces the fallback found.
    verbose = subprocess.run([sys.executable, "-m", "emrec.cli", "-v", "recognize", "--both-detectors", str(path)],
                             capture_output=True, text=True, timeout=300)
    assert verbose.returncode == 0, verbose.stderr
    assert "of 3 found (1 by the fallback detector)" in verbose.stderr
    clash = subprocess.run([sys.executable, "-m", "emrec.cli", "recognize", "--both-detectors", "--no-fallback", str(path)],
                           capture_output=True, text=True, timeout=300)
    assert clash.returncode == 2 and "drop --no-fallback" in clash.stderr


# Faces on their side and upside down (DetectorOptions.upright). The fixtures of person 002 are
# told the right way up in every quarter turn (the margin is met; 001's neutral face upside down
# is one of the 5 of 204 London faces it is not, docs/points.md).
TURNABLE = [FIXTURES / "london_002_happy.jpg", FIXTURES / "london_002_neutral.jpg"]


def test_a_quarter_turn_of_a_square_is_undone_point_by_point():
    square = np.zeros((128, 128), np.uint8)
    square[30, 10] = 255  # row 30, column 10: the pixel centred at (10.5, 30.5)
    for turns in range(4):
        turned = np.rot90(square, turns)
        y, x = np.argwhere(turned == 255)[0]
        assert np.allclose(blazeface._unturned(np.array([[x + 0.5, y + 0.5]]), 128, turns), [[10.5, 30.5]])


@pytest.mark.parametrize("path", TURNABLE, ids=lambda p: p.stem)
def test_a_turned_face_is_seen_the_right_way_up_with_its_roll(path):
    """In each quarter turn of the image, the detection seen upright gives the degrees that level
    the face (np.rot90 turns counter-clockwise: k quarter turns are levelled by -90 k degrees);
    the face the right way up keeps its own detection."""
    grey0 = equalised_grey(read_image(path))
    for k in range(4):
        grey = np.ascontiguousarray(np.rot90(grey0, k))
        found = blazeface.detect(grey, 100)[0]
        seen, turn = blazeface.upright(grey, found)
        assert turn == (4 - k) % 4
        assert blazeface.angle_between(blazeface.roll(seen.keypoints), -90 * k) < 10
        if k == 0:
            assert seen is found
        # Upside down or on its side, BlazeFace scores the face all the same; upright_score not.
        assert blazeface.face_score(grey, found.haar_box()) > blazeface.MIN_SCORE
        assert (blazeface.upright_score(grey, found.haar_box()) > blazeface.MIN_SCORE) == (k == 0)


@pytest.fixture(scope="module")
def upright_results() -> dict:
    rec = Recognizer()
    return {k: rec.recognize(np.ascontiguousarray(np.rot90(read_image(TURNABLE[0]), k))) for k in range(4)}


@pytest.mark.parametrize("k", [1, 2, 3])
def test_a_face_on_its_side_or_upside_down_is_recognised_as_upright(upright_results, k):
    """The cascade finds no face turned by a quarter or upside down; the fallback's is turned
    upright, the cascade finds it there (its box, which every later step was measured on), and
    the answer is the upright face's: its emotion, and points on the face (within a tenth of
    the eye distance of the upright face's, turned alike)."""
    upright, turned = upright_results[0], upright_results[k]
    assert upright.face["detector"] == turned.face["detector"] == "haar"
    assert blazeface.angle_between(turned.face["rotation"], -90 * k) < 10
    assert turned.emotion == upright.emotion
    h, w = read_image(TURNABLE[0]).shape[:2]
    assert h == w  # a square: each quarter turn keeps its size
    points = np.array([upright.points[p] for p in ("3.12", "3.7", "8.3", "8.4")], float)
    expected = points.copy()
    for _ in range(k):  # a point of the unturned image after each counter-clockwise quarter turn
        expected = np.column_stack([expected[:, 1], w - expected[:, 0]])
    found = np.array([turned.points[p] for p in ("3.12", "3.7", "8.3", "8.4")], float)
    eye_distance = np.linalg.norm(points[0] - points[1])
    assert np.abs(found - expected).max() < 0.1 * eye_distance


def test_without_upright_the_fallbacks_turned_face_is_read_as_it_lies():
    image = np.ascontiguousarray(np.rot90(read_image(TURNABLE[0]), 2))
    as_it_lies = Recognizer(detector=DetectorOptions(upright=False)).recognize(image)
    assert as_it_lies.face["detector"] == "blazeface" and as_it_lies.face["rotation"] == 0.0
    assert DetectorOptions().turns_upright and not DetectorOptions.thesis().turns_upright
    assert not DetectorOptions(fallback=False).turns_upright


def test_the_command_line_says_a_face_was_turned_upright(tmp_path):
    path = tmp_path / "upside_down.jpg"
    cv2.imwrite(str(path), np.rot90(read_image(TURNABLE[0]), 2))
    proc = subprocess.run([sys.executable, "-m", "emrec.cli", "recognize", str(path), str(TURNABLE[0])],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    turned_line, plain_line = (line for line in proc.stdout.splitlines() if line.endswith(" ms"))
    degrees = float(turned_line.split("face turned upright by ")[1].split(" degrees")[0])
    assert abs(abs(degrees) - 180) < 10
    assert "turned" not in plain_line


# Faces its looks score alike both ways up (blazeface.upright's confirm, twenty-fourth session):
# turned by 135 degrees (person 001 smiling) or upside down (002 smiling), about the image's centre
# with its borders replicated (emrec.groundtruth.rotated), the right way up scores less than
# TURN_MARGIN over the wrong one.
ALIKE = [(FIXTURES / "london_001_happy.jpg", 135.0), (FIXTURES / "london_002_happy.jpg", 180.0)]


def _turned(path: Path, degrees: float) -> np.ndarray:
    from emrec.groundtruth import rotated

    return rotated(read_image(path), np.zeros((1, 2)), degrees)[0]


@pytest.mark.parametrize("path, degrees", ALIKE, ids=lambda v: getattr(v, "stem", str(v)))
def test_where_its_looks_score_alike_the_cascade_tells_the_way_up(path, degrees):
    """Without a second opinion the face is taken as it lies, read the wrong way up; the Haar
    cascade on the face levelled by each reading finds it only in the right one."""
    from emrec.acquisition import cascade_sees_upright

    grey = equalised_grey(_turned(path, degrees))
    found = blazeface.detect(grey, 100)[0]
    as_it_lies, turn = blazeface.upright(grey, found)
    assert turn == 0 and as_it_lies is found
    assert blazeface.angle_between(blazeface.roll(found.keypoints), -degrees) > 90  # read the wrong way up
    seen, turn = blazeface.upright(grey, found, confirm=lambda d: cascade_sees_upright(grey, d))
    assert turn != 0 and blazeface.angle_between(blazeface.roll(seen.keypoints), -degrees) < 15
    assert cascade_sees_upright(grey, seen) and not cascade_sees_upright(grey, found)


@pytest.mark.parametrize("path, degrees", ALIKE, ids=lambda v: getattr(v, "stem", str(v)))
def test_a_face_its_looks_score_alike_is_recognised_as_upright(path, degrees):
    rec = Recognizer()
    upright, turned = rec.recognize(path), rec.recognize(_turned(path, degrees))
    assert blazeface.angle_between(turned.face["rotation"], -degrees) < 15
    assert turned.emotion == upright.emotion


@pytest.mark.parametrize("path, degrees", ALIKE, ids=lambda v: getattr(v, "stem", str(v)))
def test_the_verification_asks_the_cascade_where_the_looks_score_alike(path, degrees):
    """upright_score, the verification of the cascade's later faces: a face whose looks score
    alike passes as upright on the looks alone (read the wrong way up), not with the cascade's
    opinion, which holds the other way up."""
    from emrec.acquisition import cascade_sees_upright

    grey = equalised_grey(_turned(path, degrees))
    box = blazeface.detect(grey, 100)[0].haar_box()
    assert blazeface.upright_score(grey, box) > blazeface.MIN_SCORE
    assert blazeface.upright_score(grey, box, confirm=lambda d: cascade_sees_upright(grey, d)) == 0.0


def test_looks_that_agree_on_the_way_up_are_not_asked_about():
    """A face turned by 45 degrees: its unturned look and the look turned back a quarter both
    read it so, and score alike; nothing is to be decided and the cascade is not run."""
    grey = equalised_grey(_turned(TURNABLE[0], 45.0))
    found = blazeface.detect(grey, 100)[0]
    about = blazeface._Surroundings.of(grey, found.haar_box())
    (best, _), unturned = about.best_turn(), about.centred(0)
    assert unturned.score < best.score <= unturned.score + blazeface.TURN_MARGIN  # scored alike
    asked = []
    seen, turn = blazeface.upright(grey, found, confirm=lambda d: asked.append(d) or True)
    assert turn == 0 and seen is found and asked == []
    assert blazeface.angle_between(blazeface.roll(found.keypoints), -45.0) < 10


# A face on its side read imprecisely as it lies (ROLL_APART_DEGREES, twenty-fifth session):
# person 003's neutral face turned by -90 degrees (clockwise on screen; levelled by +90).
ON_ITS_SIDE = (FIXTURES / "london_003_neutral.jpg", -90.0)


def test_a_face_on_its_side_takes_the_roll_of_the_more_confident_look():
    """The look as it lies reads the face turned by ~65 degrees, the look turned a quarter back
    at ~90, and scores it higher by less than TURN_MARGIN: the two agree on the way up (the
    cascade is not asked) but their readings lie ROLL_APART_DEGREES or more apart, and the more
    confident one's is taken."""
    path, degrees = ON_ITS_SIDE
    grey = equalised_grey(_turned(path, degrees))
    found = blazeface.detect(grey, 100)[0]
    about = blazeface._Surroundings.of(grey, found.upright_box())
    (best, _), unturned = about.best_turn(), about.centred(0)
    assert unturned.score < best.score <= unturned.score + blazeface.TURN_MARGIN  # scored alike
    assert blazeface.angle_between(blazeface.roll(found.keypoints), -degrees) > blazeface.ROLL_APART_DEGREES
    asked = []
    seen, turn = blazeface.upright(grey, found, confirm=lambda d: asked.append(d) or True)
    assert turn == 1 and asked == []
    assert blazeface.angle_between(blazeface.roll(seen.keypoints), -degrees) < 5


def test_a_face_on_its_side_read_imprecisely_is_recognised_as_upright():
    """Read at ~65 degrees, the face was normalised from the fallback's box turned by 57 and
    read as disgusted (the code before; upright: happy); levelled by the turned look's ~90 the
    cascade finds it, and it is read as the upright face is."""
    path, degrees = ON_ITS_SIDE
    rec = Recognizer()
    upright, turned = rec.recognize(path), rec.recognize(_turned(path, degrees))
    assert turned.face["detector"] == "haar"
    assert blazeface.angle_between(turned.face["rotation"], -degrees) < 10
    assert turned.emotion == upright.emotion


def test_a_detection_is_looked_at_about_its_own_box_where_its_keypoints_are_misread():
    """upright_box: the Haar box from the keypoints, unless that is under KEYPOINTS_MIN_SHARE of
    the detection's own box (a face on its side whose eyes and mouth were misread): then a square
    of the own box's side about its centre."""
    eyes_mouth = np.array([[140.0, 150], [180, 150], [160, 165], [160, 190], [110, 160], [210, 160]])
    plausible = blazeface.Detection(np.array([[100.0, 100], [220, 220]]), eyes_mouth, 0.9)
    assert plausible.upright_box() == plausible.haar_box()
    huddled = blazeface.Detection(np.array([[0.0, 0], [400, 400]]), eyes_mouth, 0.9)
    assert huddled.haar_box()[2] < blazeface.KEYPOINTS_MIN_SHARE * 400
    assert huddled.upright_box() == (0, 0, 400)


def test_a_face_on_its_side_with_misread_keypoints_is_found_and_turned_upright():
    """frl_london 010 turned on its side (by -90 degrees): BlazeFace finds it, its eyes and mouth
    misread into a Haar box of half the face, under the smallest face searched; it was lost so. Looked
    at about its own box, the look turned a quarter back holds it upright."""
    from emrec.acquisition import fallback_found
    from emrec.groundtruth import rotated

    upright = read_image(Path(__file__).parent / "fixtures_detection" / "london_010_neutral.jpg")
    image = rotated(upright, np.zeros((1, 2)), -90.0)[0]
    grey = equalised_grey(image)
    options = DetectorOptions()
    found = blazeface.detect(grey, 0.2 * min(grey.shape))[0]
    own = float((found.corners[1] - found.corners[0]).max())
    assert found.haar_box()[2] < min(blazeface.KEYPOINTS_MIN_SHARE * own, 0.2 * min(grey.shape))
    (box, turn), = fallback_found(grey, options)
    assert blazeface.angle_between(turn, 90.0) < 15 and box.w > own
    rec = Recognizer()
    turned, level = rec.recognize(image), rec.recognize(upright)
    assert blazeface.angle_between(turned.face["rotation"], 90.0) < 15
    assert turned.emotion == level.emotion


def test_a_small_face_is_taken_as_found_not_looked_at_turned():
    """Under VERIFY_MIN_FACE px BlazeFace's looks at a face's surroundings score it too unevenly
    to tell the way up, its keypoints too unevenly to tell the roll: such a face is taken as
    found, its box its own detection's, not turned."""
    from emrec.acquisition import VERIFY_MIN_FACE, fallback_found

    face = cv2.resize(read_image(TURNABLE[0]), (120, 120), interpolation=cv2.INTER_AREA)
    canvas = np.full((480, 640, 3), 128, np.uint8)
    canvas[180:300, 260:380] = face
    grey = equalised_grey(canvas)
    options = DetectorOptions(min_face_fraction=0.1)
    glance = Glance(grey, options)
    (box, turn), = fallback_found(grey, options, glance)
    assert box.w < VERIFY_MIN_FACE and turn == 0.0
    assert glance._upright == {}  # not looked at in quarter turns
    assert [box] == fallback_faces(grey, DetectorOptions(min_face_fraction=0.1, upright=False))
