"""Ground truth of the feature points: .tem / .pts parsing, the FRL189 -> MPEG-4 mapping, NME."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from emrec import Recognizer
from emrec.errors import DatasetError
from emrec.groundtruth import (
    FRL_POINTS, MPEG4_FROM_FRL, inter_ocular_frl, inter_ocular_ibug, mpeg4_from_frl, mpeg4_from_ibug,
    normalised_errors, read_pts, read_tem, rotated,
)
from emrec.points import POINT_IDS

FIXTURES = Path(__file__).parent / "fixtures"
STEMS = ["london_001_neutral", "london_002_neutral", "london_003_neutral"]
MENPO = Path(__file__).resolve().parents[1].parent / "shared" / "datasets" / "menpo"
#: The fixtures are the 1350x1350 originals at 600x600; the .tem files are in original pixels.
FIXTURE_SCALE = 600 / 1350


def _menpo_pts() -> list[Path]:
    if not MENPO.exists():
        pytest.skip(f"{MENPO} not found (the shared menpo faces)")
    return sorted(MENPO.glob("*.pts"))


@pytest.mark.parametrize("stem", STEMS)
def test_read_tem(stem):
    frl = read_tem(FIXTURES / f"{stem}.tem")
    assert frl.shape == (FRL_POINTS, 2) and frl.dtype == np.float64
    assert (frl > 0).all() and (frl < 1350).all()
    assert frl[0, 0] < frl[1, 0]  # point 0 is the viewer's left pupil


def test_read_pts():
    for path in _menpo_pts():
        marks = read_pts(path)
        assert marks.shape == (68, 2)
        assert marks[36:42, 0].mean() < marks[42:48, 0].mean()  # iBUG's right eye on the image's left


def test_mapping_covers_the_19_points():
    assert set(MPEG4_FROM_FRL) == set(POINT_IDS)
    used = [i for ids in MPEG4_FROM_FRL.values() for i in ids]
    assert all(0 <= i < FRL_POINTS for i in used) and len(used) == len(set(used))


def _sensible(p: dict, iod: float) -> None:
    """Brows above eyes, lids between the corners' x, nose above the mouth, sides the MPEG-4 way."""
    for brow, lid in (("4.4", "3.2"), ("4.3", "3.1"), ("4.2", "3.8"), ("4.1", "3.11")):
        assert p[brow][1] < p[lid][1], (brow, lid)
    for top, bottom in (("3.2", "3.4"), ("3.1", "3.3")):
        assert p[top][1] < p[bottom][1]
    # Even numbers are the person's right, on the image's left.
    for right, left in (("4.6", "4.5"), ("3.12", "3.7"), ("3.8", "3.11"), ("8.4", "8.3")):
        assert p[right][0] < p[left][0], (right, left)
    for outer, inner in (("3.12", "3.8"), ("4.6", "4.2")):
        assert p[outer][0] < p[inner][0]
    assert p["3.12"][0] < p["3.2"][0] < p["3.8"][0] and p["3.11"][0] < p["3.1"][0] < p["3.7"][0]
    eyes_y = max(p[k][1] for k in ("3.3", "3.4"))
    assert eyes_y < p["9.15"][1] < p["8.1"][1] < p["8.2"][1]
    assert p["9.15"][1] < min(p["8.3"][1], p["8.4"][1])
    assert p["3.12"][0] < p["9.15"][0] < p["3.7"][0]  # (menpo's breakingbad is turned: not between the mouth corners)
    assert 0.6 * iod < abs(p["8.3"][0] - p["8.4"][0]) < 1.3 * iod  # mouth ~0.8 eye-centre distances wide


@pytest.mark.parametrize("stem", STEMS)
def test_frl_mapping_has_face_geometry(stem):
    frl = read_tem(FIXTURES / f"{stem}.tem")
    pts = mpeg4_from_frl(frl)
    iod = inter_ocular_frl(frl)
    # Eye centres from the corners lie close to the pupils.
    assert iod == pytest.approx(np.hypot(*(frl[1] - frl[0])), rel=0.1)
    _sensible(dict(zip(POINT_IDS, pts)), iod)


def test_ibug_mapping_has_face_geometry():
    for path in _menpo_pts():
        marks = read_pts(path)
        _sensible(dict(zip(POINT_IDS, mpeg4_from_ibug(marks))), inter_ocular_ibug(marks))


def test_normalised_errors():
    truth = np.zeros((19, 2))
    found = truth.copy()
    found[0] = (3, 4)
    e = normalised_errors(found, truth, 50.0)
    assert e[0] == pytest.approx(0.1) and (e[1:] == 0).all()
    with pytest.raises(ValueError):
        normalised_errors(found, truth, 0.0)


@pytest.mark.parametrize("suffix, text, message", [
    (".tem", "", "number of points"),
    (".tem", "68\n1 2\n", "68 points"),
    (".tem", "189\n" + "1\t2\n" * 100, "ends after"),
    (".tem", "189\n" + "1\t2\n" * 5 + "1\tx\n" + "1\t2\n" * 183, "point 5"),
    (".pts", "version: 1\nn_points: 2\n1 2\n3 4\n", "opens"),
    (".pts", "version: 1\n{\n1 2\n}\n", "n_points"),
    (".pts", "version: 1\nn_points: 3\n{\n1 2\n3 4\n}\n", "2 points follow"),
    (".pts", "version: 1\nn_points: 2\n{\n1 2\n3 4\n", "closes"),
])
def test_malformed_ground_truth_names_the_file(tmp_path, suffix, text, message):
    path = tmp_path / f"bad{suffix}"
    path.write_text(text)
    read = read_tem if suffix == ".tem" else read_pts
    with pytest.raises(DatasetError, match=message) as info:
        read(path)
    assert path.name in str(info.value)


def test_missing_file_is_a_dataset_error(tmp_path):
    with pytest.raises(DatasetError, match="nothing.tem"):
        read_tem(tmp_path / "nothing.tem")


def test_landmark_backend_nme_on_the_fixtures():
    """All 19 points, normalised by the eye-centre distance: the landmark backend's target is 0.05
    (0.033 mean over the 99 frl_london faces it finds); each fixture must stay below 0.08."""
    rec = Recognizer(points="landmarks")
    for stem in STEMS:
        frl = read_tem(FIXTURES / f"{stem}.tem") * FIXTURE_SCALE
        a = rec.analyse(FIXTURES / f"{stem}.jpg")
        errors = normalised_errors(a.face.to_input(a.points.as_array()), mpeg4_from_frl(frl), inter_ocular_frl(frl))
        assert errors.mean() < 0.08, (stem, dict(zip(POINT_IDS, errors.round(3))))


def test_rotated_moves_the_truth_with_the_image():
    img = np.zeros((100, 200, 3), np.uint8)
    img[40, 130] = 255
    out, pts = rotated(img, np.array([[130.0, 40.0]]), 90)  # counter-clockwise on screen
    assert pts[0] == pytest.approx((90.0, 20.0))  # about the centre (100, 50): right of it -> above it
    y, x = np.unravel_index(out[..., 0].argmax(), out.shape[:2])
    assert (x, y) == pytest.approx(pts[0], abs=1)


def test_alignment_keeps_the_landmark_nme_at_15_degrees():
    """london_001 rotated by 15 degrees: with align=True the landmark backend's 19 points, mapped
    to the input, are within 0.08 inter-ocular distances of the rotated manual points on average;
    rotated back they lie where the upright image's points are."""
    rec = Recognizer(points="landmarks", align=True)
    img = cv2.imread(str(FIXTURES / "london_001_neutral.jpg"))
    frl = read_tem(FIXTURES / "london_001_neutral.tem") * FIXTURE_SCALE
    truth, iod = mpeg4_from_frl(frl), inter_ocular_frl(frl)
    upright = rec.analyse(img)
    upright_points = upright.face.to_input(upright.points.as_array())
    for degrees in (15, -15):
        image, true_pts = rotated(img, truth, degrees)
        a = rec.analyse(image)
        # The face was found and turned back by about the test rotation plus its own small tilt.
        assert a.face.rotation == pytest.approx(upright.face.rotation - degrees, abs=2.5)
        found = a.face.to_input(a.points.as_array())
        errors = normalised_errors(found, true_pts, iod)
        assert errors.mean() < 0.08, (degrees, dict(zip(POINT_IDS, errors.round(3))))
        # Undo the test rotation: the points land on the upright image's.
        h, w = img.shape[:2]
        back = cv2.invertAffineTransform(cv2.getRotationMatrix2D((w / 2, h / 2), degrees, 1.0))
        unrotated = found @ back[:, :2].T + back[:, 2]
        assert normalised_errors(unrotated, upright_points, iod).mean() < 0.03
        assert normalised_errors(unrotated, truth, iod).mean() < 0.08
