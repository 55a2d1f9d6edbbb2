"""The landmark backend (dlib's 68 points -> the 19 MPEG-4 points) and the rotation alignment."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from emrec import Recognizer
from emrec.acquisition import DetectorOptions
from emrec.errors import ModelError, StepError
from emrec.groundtruth import read_tem
from emrec.landmarks import MPEG4_FROM_IBUG
from emrec.points import POINT_IDS
from emrec.recognizer import default_model_path, sample_image_path

FIXTURES = Path(__file__).parent / "fixtures"
#: FRL189 point numbers (see ../shared/datasets/README.md) of MPEG-4 points with an exact twin.
FRL_FOR_MPEG4 = {"3.12": 18, "3.8": 22, "3.11": 23, "3.7": 27, "8.4": 87, "8.3": 93, "9.15": 55}


def test_mapping_covers_the_19_points():
    assert set(MPEG4_FROM_IBUG) == set(POINT_IDS)
    used = [i for ids in MPEG4_FROM_IBUG.values() for i in ids]
    assert all(0 <= i < 68 for i in used) and len(used) == len(set(used))


@pytest.mark.parametrize("stem", ["london_001_neutral", "london_002_neutral", "london_003_neutral"])
def test_landmark_points_are_close_to_the_manual_ones(stem):
    """Normalised mean error (by the inter-ocular distance) of the points with an exact FRL twin."""
    rec = Recognizer(points="landmarks")
    result = rec.recognize(FIXTURES / f"{stem}.jpg")
    truth = read_tem(FIXTURES / f"{stem}.tem") * (600 / 1350)
    iod = np.hypot(*(truth[1] - truth[0]))  # FRL points 0, 1: the pupils
    errors = [np.hypot(*(np.array(result.points[m]) - truth[f])) / iod for m, f in FRL_FOR_MPEG4.items()]
    assert np.mean(errors) < 0.08, dict(zip(FRL_FOR_MPEG4, np.round(errors, 3)))


def _rotated(angle: float) -> np.ndarray:
    img = cv2.imread(str(sample_image_path()))
    h, w = img.shape[:2]
    m = cv2.getRotationMatrix2D((w / 2, h / 2), angle, 1.0)
    return cv2.warpAffine(img, m, (w, h), borderMode=cv2.BORDER_REPLICATE)


@pytest.mark.parametrize("angle", [5, 10, 15, 25, -25])
def test_alignment_levels_the_eyes(angle):
    a = Recognizer(model=None, points="landmarks", align=True).analyse(_rotated(angle))
    p = a.points
    right, left = a.face.to_frame(np.vstack([(p["3.12"] + p["3.8"]) / 2, (p["3.11"] + p["3.7"]) / 2]))
    assert abs(np.degrees(np.arctan2(left[1] - right[1], left[0] - right[0]))) < 2.0
    # The face's tilt in the input is the sample's own (about -5 degrees) minus the rotation.
    assert a.face.rotation == pytest.approx(-5 - angle, abs=2.5)
    # Points map back into the rotated input, on the face.
    x, y = a.face.to_input(p.as_array()).mean(axis=0)
    assert 250 < x < 550 and 250 < y < 600


def test_alignment_finds_faces_the_upright_cascade_misses():
    with pytest.raises(StepError, match="no face"):
        Recognizer(model=None, points="landmarks", align=False, detector=DetectorOptions(fallback=False)).analyse(_rotated(25))
    # The rotated search's cascade finds it before the fallback detector is asked.
    aligned = Recognizer(model=None, points="landmarks", align=True).analyse(_rotated(25))
    assert aligned.face.rotation < -20 and aligned.face.found_by == "haar"
    # Without the search the fallback detector finds it, turned by more than 25 degrees by its
    # keypoints: the input is turned upright about it, and the cascade finds it there
    # (DetectorOptions.upright); with that off it is read as it lies.
    unaligned = Recognizer(model=None, points="landmarks", align=False).analyse(_rotated(25))
    assert unaligned.face.rotation < -20 and unaligned.face.found_by == "haar"
    as_it_lies = Recognizer(model=None, points="landmarks", align=False,
                            detector=DetectorOptions(upright=False)).analyse(_rotated(25))
    assert as_it_lies.face.rotation == 0 and as_it_lies.face.found_by == "blazeface"


def test_models_know_their_backend():
    assert Recognizer(points="contour").points == "contour"
    rec = Recognizer(points="landmarks")
    assert rec.points == "landmarks" and rec.align
    with pytest.raises(ModelError, match="trained on contour points"):
        Recognizer(default_model_path("contour"), points="landmarks")
    with pytest.raises(ValueError, match="points must be"):
        Recognizer(points="sift")


def test_one_predictor_serves_several_threads_alike():
    """The process's one shape predictor (landmarks._shared), called from four threads at once,
    gives every thread the landmarks one thread alone gets: its lock keeps the calls apart."""
    from concurrent.futures import ThreadPoolExecutor

    from emrec.acquisition import closest_face, detect_faces, equalised_grey
    from emrec.imageio import read_image
    from emrec.landmarks import detect_landmarks

    image = read_image(sample_image_path())
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    box = closest_face(detect_faces(equalised_grey(image)))
    alone = detect_landmarks(grey, box)
    with ThreadPoolExecutor(4) as pool:
        together = list(pool.map(lambda _: detect_landmarks(grey, box), range(40)))
    assert alone.shape == (68, 2) and all(np.array_equal(alone, marks) for marks in together)


def test_a_box_running_off_the_image_is_searched_on_its_replicated_border():
    """A face crop's box (acquisition.detect_faces) runs off the image: dlib would read black
    there and pull the jaw in; it is searched on the image with its border replicated, as the
    normalisation fills the box, and the points come back in the image's own pixels."""
    import dlib

    from emrec.acquisition import Box, detect_faces, equalised_grey
    from emrec.imageio import read_image
    from emrec.landmarks import _predictor, detect_landmarks
    from test_acquisition import face_crop  # noqa: E402  (the tests folder)

    image = read_image(FIXTURES / "london_001_happy.jpg")
    box = detect_faces(equalised_grey(image))[0]
    whole = detect_landmarks(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), box)
    crop, inside = face_crop(image, box, -0.1)
    assert inside.x < 0 and inside.y < 0
    grey = cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY)
    marks = detect_landmarks(grey, inside)
    pad = -min(inside.x, inside.y)
    padded = cv2.copyMakeBorder(grey, pad, pad, pad, pad, cv2.BORDER_REPLICATE)
    np.testing.assert_array_equal(marks + pad, detect_landmarks(padded, Box(inside.x + pad, inside.y + pad, inside.w, inside.h)))
    # Against the whole image's landmarks, moved into the crop: the jaw (iBUG 0-16) is where it is.
    truth = (whole - (box.x, box.y)) * (inside.w / box.w) + (inside.x, inside.y)
    iod = np.hypot(*(truth[36:42].mean(axis=0) - truth[42:48].mean(axis=0)))
    black = _predictor()(np.ascontiguousarray(grey), dlib.rectangle(inside.x, inside.y, inside.x + inside.w, inside.y + inside.h))
    black = np.array([[p.x, p.y] for p in black.parts()], dtype=np.float64)
    jaw = lambda m: np.hypot(*(m[:17] - truth[:17]).T).mean() / iod  # noqa: E731
    assert jaw(marks) < 0.02 < jaw(black)
