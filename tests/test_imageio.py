"""Bad input (the issue): unreadable, empty, truncated or non-image files, 16-bit, RGBA,
greyscale and palette images, images with no face, several faces, a face too small for 270x300,
a face where a component is not found. Each gives a clear per-image result or an error that
names the step that failed: never a crash of a batch and never a silent wrong answer.

Real OpenCV on real images (the London fixtures, CC BY); every generated file goes to tmp_path.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from emrec import EMOTIONS, Recognizer, Result, StepError
from emrec.acquisition import Box, acquire_face, detect_faces, equalised_grey, normalise
from emrec.constants import FACE_HEIGHT, FACE_WIDTH, MIN_FACE_SIZE
from emrec.contours import detect_contours
from emrec.errors import (
    STEP_FACE_DETECTION,
    STEP_FEATURE_DETECTION,
    STEP_NORMALISATION,
    STEP_READ,
)
from emrec.imageio import load, read_image, to_bgr8
from emrec.points import contour_points

FIXTURES = Path(__file__).parent / "fixtures"
FIXTURE = FIXTURES / "london_001_happy.jpg"
ALL_FIXTURES = sorted(FIXTURES.glob("london_*.jpg"))
REPO = Path(__file__).resolve().parents[1]
STEPS = {STEP_READ, STEP_FACE_DETECTION, STEP_NORMALISATION, STEP_FEATURE_DETECTION, "parameters", "classification"}
CLI_TIMEOUT = 300


@pytest.fixture(scope="module")
def recognizer() -> Recognizer:
    return Recognizer()


@pytest.fixture(scope="module")
def original(recognizer):
    """The 8-bit colour fixture as OpenCV decodes it, and the face box found on it."""
    bgr = cv2.imread(str(FIXTURE), cv2.IMREAD_COLOR)
    assert bgr is not None and bgr.shape == (600, 600, 3)
    return bgr, recognizer.recognize(FIXTURE).face["box"]


def assert_box_close(box, reference, share: float = 0.10) -> None:
    """Every coordinate of `box` within `share` of the reference box's width."""
    tol = share * reference[2]
    diff = np.abs(np.subtract(box, reference))
    assert (diff <= tol).all(), f"face box {box} is not within {tol:.0f} px of {reference}"


def assert_worded(reason: str) -> None:
    """A reason a person can read: several words, not a code or an empty string."""
    assert isinstance(reason, str)
    assert len(re.findall(r"[A-Za-z]{2,}", reason)) >= 2, f"reason not in words: {reason!r}"


def assert_step_error(exc: StepError, step: str, path: Path | None) -> None:
    assert exc.step == step, f"expected step {step!r}, got {exc.step!r}: {exc}"
    assert_worded(exc.reason)
    if path is not None:
        assert exc.source == str(path)
        assert str(path) in str(exc), "the message names the file"
    assert f"{step} failed" in str(exc)
    assert exc.to_dict() == {"step": step, "reason": exc.reason, "file": exc.source}


# --------------------------------------------------------------------------- unreadable files


def _png_bytes() -> bytes:
    ok, buf = cv2.imencode(".png", cv2.imread(str(FIXTURE)))
    assert ok
    return buf.tobytes()


def _make_missing(d: Path) -> Path:
    return d / "does_not_exist.jpg"


def _make_directory(d: Path) -> Path:
    p = d / "folder.jpg"
    p.mkdir()
    return p


def _make_empty(d: Path) -> Path:
    p = d / "empty.jpg"
    p.write_bytes(b"")
    return p


def _make_text(d: Path) -> Path:
    p = d / "notes.jpg"
    p.write_text("This is a text file that happens to be named like a JPEG.\n" * 20)
    return p


def _make_truncated_jpeg(d: Path) -> Path:
    data = FIXTURE.read_bytes()
    p = d / "truncated.jpg"
    p.write_bytes(data[: len(data) // 2])
    return p


def _make_truncated_jpeg_zero_padded(d: Path) -> Path:
    """A download cut short and padded with zeros (a pre-allocated file)."""
    data = FIXTURE.read_bytes()
    p = d / "truncated_padded.jpg"
    p.write_bytes(data[: len(data) // 2] + b"\x00" * 4096)
    return p


def _make_truncated_png(d: Path) -> Path:
    data = _png_bytes()
    p = d / "truncated.png"
    p.write_bytes(data[: len(data) // 2])
    return p


def _make_random_bytes(d: Path) -> Path:
    p = d / "random.jpg"
    p.write_bytes(np.random.default_rng(0).bytes(20_000))
    return p


def _make_random_after_png_signature(d: Path) -> Path:
    """A PNG signature, then garbage, then an IEND chunk: passes the truncation check, can't decode."""
    p = d / "garbage.png"
    p.write_bytes(b"\x89PNG\r\n\x1a\n" + np.random.default_rng(1).bytes(20_000) + b"\x00\x00\x00\x00IEND\xaeB`\x82")
    return p


UNREADABLE = {
    "missing file": (_make_missing, "does not exist"),
    "a directory": (_make_directory, "not a file"),
    "empty file": (_make_empty, "empty"),
    "text file named .jpg": (_make_text, "decode"),
    "truncated JPEG": (_make_truncated_jpeg, "truncated"),
    "truncated JPEG padded with zeros": (_make_truncated_jpeg_zero_padded, "truncated"),
    "truncated PNG": (_make_truncated_png, "truncated"),
    "random bytes": (_make_random_bytes, "decode"),
    "garbage with PNG signature": (_make_random_after_png_signature, "decode"),
}


@pytest.mark.parametrize("case", list(UNREADABLE))
def test_unreadable_file_is_a_read_image_error(case, tmp_path):
    make, keyword = UNREADABLE[case]
    path = make(tmp_path)
    with pytest.raises(StepError) as info:
        read_image(path)
    assert_step_error(info.value, STEP_READ, path)
    assert keyword in info.value.reason.lower()


@pytest.mark.parametrize("case", ["missing file", "empty file", "truncated JPEG", "random bytes"])
def test_recognizer_reports_the_read_step_and_the_file(case, tmp_path, recognizer):
    path = UNREADABLE[case][0](tmp_path)
    with pytest.raises(StepError) as info:
        recognizer.recognize(path)
    assert_step_error(info.value, STEP_READ, path)


def test_path_objects_and_strings_name_the_same_file(tmp_path):
    path = _make_empty(tmp_path)
    for given in (path, str(path)):
        with pytest.raises(StepError) as info:
            read_image(given)
        assert info.value.source == str(path)


def test_jpeg_with_data_after_its_end_marker_is_read(tmp_path):
    """Phone cameras append data after a JPEG's end-of-image marker (Samsung's SEFT trailer,
    Google's motion-photo video); the JPEG itself is complete and OpenCV decodes it. Such a
    photo is not truncated and must not be rejected as if it were."""
    data = FIXTURE.read_bytes()
    assert data.rstrip(b"\x00").endswith(b"\xff\xd9")
    path = tmp_path / "phone_photo.jpg"
    path.write_bytes(data + b"SEFH" + bytes(range(256)) * 4 + b"SEFT")
    expected = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    assert cv2.imdecode(np.frombuffer(path.read_bytes(), np.uint8), cv2.IMREAD_COLOR) is not None
    got = read_image(path)
    np.testing.assert_array_equal(got, expected)


def test_exif_orientation_is_applied(tmp_path, original, recognizer):
    """A camera JPEG stored sideways with EXIF orientation 6 ("rotate 90 degrees clockwise to
    display") is an upright portrait in every viewer and in cv2.imread; reading it sideways loses
    the face ("no face found") although the photo shows one."""
    bgr, box = original
    stored = Image.open(FIXTURE).transpose(Image.Transpose.ROTATE_90)
    exif = Image.Exif()
    exif[0x0112] = 6
    path = tmp_path / "camera_portrait.jpg"
    stored.save(path, exif=exif.tobytes(), quality=95)
    upright = cv2.imread(str(path))  # OpenCV's own reader applies the orientation
    assert float(np.abs(upright.astype(int) - bgr).mean()) < 3
    img = read_image(path)
    assert img.shape == bgr.shape
    off = float(np.abs(img.astype(int) - bgr).mean())
    assert off < 3, f"read sideways (mean difference {off:.1f} grey levels): EXIF orientation ignored"
    assert_box_close(recognizer.recognize(path).face["box"], box)


# --------------------------------------------------------------------------- unusual pixel formats


def _write_16bit(bgr: np.ndarray, d: Path) -> Path:
    p = d / "colour16.png"
    assert cv2.imwrite(str(p), bgr.astype(np.uint16) * 257)
    return p


def _write_16bit_grey(bgr: np.ndarray, d: Path) -> Path:
    p = d / "grey16.png"
    assert cv2.imwrite(str(p), cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(np.uint16) * 257)
    return p


def _write_16bit_rgba(bgr: np.ndarray, d: Path) -> Path:
    p = d / "rgba16.png"
    assert cv2.imwrite(str(p), cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA).astype(np.uint16) * 257)
    return p


def _write_rgba(bgr: np.ndarray, d: Path) -> Path:
    p = d / "rgba.png"
    bgra = cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA)
    bgra[..., 3] = np.linspace(255, 64, bgr.shape[1], dtype=np.uint8)[None, :]  # a real alpha ramp
    assert cv2.imwrite(str(p), bgra)
    return p


def _write_grey_jpeg(bgr: np.ndarray, d: Path) -> Path:
    p = d / "grey.jpg"
    assert cv2.imwrite(str(p), cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), [cv2.IMWRITE_JPEG_QUALITY, 95])
    return p


def _write_grey_png(bgr: np.ndarray, d: Path) -> Path:
    p = d / "grey.png"
    assert cv2.imwrite(str(p), cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY))
    return p


def _write_palette_png(bgr: np.ndarray, d: Path) -> Path:
    p = d / "palette.png"
    img = Image.open(FIXTURE).convert("P", palette=Image.ADAPTIVE)
    assert img.mode == "P"
    img.save(p)
    return p


def _write_grey_alpha_png(bgr: np.ndarray, d: Path) -> Path:
    p = d / "grey_alpha.png"
    Image.open(FIXTURE).convert("LA").save(p)
    return p


FORMATS = {
    "16-bit colour PNG": (_write_16bit, "colour"),
    "16-bit greyscale PNG": (_write_16bit_grey, "grey"),
    "16-bit RGBA PNG": (_write_16bit_rgba, "colour"),
    "RGBA PNG": (_write_rgba, "colour"),
    "greyscale JPEG": (_write_grey_jpeg, "grey"),
    "greyscale PNG": (_write_grey_png, "grey"),
    "palette PNG": (_write_palette_png, "palette"),
    "greyscale + alpha PNG": (_write_grey_alpha_png, "grey"),
}


@pytest.mark.parametrize("case", list(FORMATS))
def test_unusual_file_formats_load_as_8bit_bgr(case, tmp_path, original):
    bgr, _ = original
    write, kind = FORMATS[case]
    path = write(bgr, tmp_path)
    img = read_image(path)
    assert img.dtype == np.uint8 and img.shape == bgr.shape
    assert img.flags["C_CONTIGUOUS"]
    if kind == "colour":  # lossless: exactly the 8-bit original
        np.testing.assert_array_equal(img, bgr)
    elif kind == "grey":  # three equal channels, the original's grey values
        assert (img[..., 0] == img[..., 1]).all() and (img[..., 1] == img[..., 2]).all()
        grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(int)
        assert np.abs(img[..., 0].astype(int) - grey).mean() < 2.0
    else:  # an adaptive 256-colour palette: close to the original
        assert np.abs(img.astype(int) - bgr).mean() < 5.0
        assert len(np.unique(img.reshape(-1, 3), axis=0)) <= 256


@pytest.mark.parametrize("case", list(FORMATS))
def test_unusual_file_formats_are_recognised_like_the_original(case, tmp_path, original, recognizer):
    bgr, box = original
    path = FORMATS[case][0](bgr, tmp_path)
    r = recognizer.recognize(path)
    assert isinstance(r, Result)
    assert r.source == str(path)
    assert r.emotion in EMOTIONS and r.emotion_by_angles in EMOTIONS
    assert_box_close(r.face["box"], box)


def _arrays(bgr: np.ndarray) -> dict[str, np.ndarray]:
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    return {
        "float64 0..1": bgr / 255.0,
        "float32 0..1": (bgr / 255.0).astype(np.float32),
        "uint16": bgr.astype(np.uint16) * 257,
        "uint16 greyscale": grey.astype(np.uint16) * 257,
        "uint8 greyscale (H, W)": grey,
        "uint8 greyscale (H, W, 1)": grey[..., None],
        "uint8 BGRA": cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA),
        "non-contiguous view": np.ascontiguousarray(bgr[:, ::-1])[:, ::-1],
    }


@pytest.mark.parametrize("case", list(_arrays(np.zeros((2, 2, 3), np.uint8))))
def test_arrays_convert_to_8bit_bgr_and_are_recognised(case, original, recognizer):
    bgr, box = original
    arr = _arrays(bgr)[case]
    img = to_bgr8(arr)
    assert img.dtype == np.uint8 and img.shape == bgr.shape
    if "grey" in case:
        grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
        np.testing.assert_array_equal(img, cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR))
    else:
        np.testing.assert_array_equal(img, bgr)
    loaded, source = load(arr)
    assert source is None and np.array_equal(loaded, img)
    r = recognizer.recognize(arr)
    assert r.source is None
    assert r.emotion in EMOTIONS
    assert_box_close(r.face["box"], box)


def test_float_arrays_in_0_1_or_0_255():
    arr = np.array([[-0.5, 0.0, 0.5, 1.0]], dtype=np.float64)
    np.testing.assert_array_equal(to_bgr8(arr)[0, :, 0], [0, 0, 128, 255])
    # Values above 1 mean a 0..255 float image (as cv2 arithmetic produces), not a white one.
    arr = np.array([[-3.0, 0.0, 127.5, 255.0, 300.0]], dtype=np.float32)
    np.testing.assert_array_equal(to_bgr8(arr)[0, :, 0], [0, 0, 128, 255, 255])


BAD_ARRAYS = {
    "int32 pixels": (np.zeros((10, 10, 3), np.int32), "int32"),
    "NaN": (np.full((10, 10), np.nan), "nan"),
    "infinite": (np.full((10, 10, 3), np.inf, np.float32), "infinite"),
    "five channels": (np.zeros((10, 10, 5), np.uint8), "channels"),
    "empty array": (np.zeros((0, 0, 3), np.uint8), "shape"),
    "1-D array": (np.zeros(100, np.uint8), "shape"),
    "4-D array": (np.zeros((2, 10, 10, 3), np.uint8), "shape"),
}


@pytest.mark.parametrize("case", list(BAD_ARRAYS))
def test_bad_arrays_are_read_image_errors(case, recognizer):
    arr, keyword = BAD_ARRAYS[case]
    for call in (to_bgr8, recognizer.recognize):
        with pytest.raises(StepError) as info:
            call(arr)
        assert_step_error(info.value, STEP_READ, None)
        assert keyword in info.value.reason.lower()


def test_neither_path_nor_array_is_a_read_image_error():
    for thing in ([[1, 2], [3, 4]], 42, None):
        with pytest.raises(StepError) as info:
            load(thing)
        assert info.value.step == STEP_READ
        assert type(thing).__name__ in info.value.reason


# --------------------------------------------------------------------------- no face, small faces


def test_images_without_a_face_are_face_detection_errors(tmp_path, recognizer):
    rng = np.random.default_rng(0)
    images = {
        "grey.png": np.full((400, 400, 3), 128, np.uint8),
        "noise.png": rng.integers(0, 256, (400, 400, 3), dtype=np.uint8),
        "black.jpg": np.zeros((300, 500, 3), np.uint8),
        "tiny.png": np.full((3, 3, 3), 200, np.uint8),
    }
    for name, img in images.items():
        path = tmp_path / name
        assert cv2.imwrite(str(path), img)
        with pytest.raises(StepError) as info:
            recognizer.recognize(path)
        assert_step_error(info.value, STEP_FACE_DETECTION, path)
        assert "no face" in info.value.reason


def _face_in_canvas(face_side: int, canvas: int = 200) -> np.ndarray:
    """The fixture shrunk so its Haar face box is about `face_side` px, centred on a grey canvas."""
    bgr = cv2.imread(str(FIXTURE))
    box = acquire_face(bgr).box
    scale = face_side / box.w
    small = cv2.resize(bgr, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    out = np.full((canvas, canvas, 3), 128, np.uint8)
    h, w = small.shape[:2]
    if h >= canvas:  # crop the centre
        y0, x0 = (h - canvas) // 2, (w - canvas) // 2
        return small[y0 : y0 + canvas, x0 : x0 + canvas].copy()
    y0, x0 = (canvas - h) // 2, (canvas - w) // 2
    out[y0 : y0 + h, x0 : x0 + w] = small
    return out


def test_face_too_small_for_the_normalisation(tmp_path, recognizer):
    """A ~30 px face on a 200x200 canvas: either the detector misses it or the normalisation
    refuses it as too small; never a 270x300 face blown up from a few pixels."""
    path = tmp_path / "small_face.png"
    assert cv2.imwrite(str(path), _face_in_canvas(30))
    with pytest.raises(StepError) as info:
        recognizer.recognize(path)
    exc = info.value
    assert exc.step in (STEP_FACE_DETECTION, STEP_NORMALISATION), exc
    assert_step_error(exc, exc.step, path)
    if exc.step == STEP_NORMALISATION:
        assert "too small" in exc.reason and str(MIN_FACE_SIZE) in exc.reason
        assert f"{FACE_WIDTH}x{FACE_HEIGHT}" in exc.reason


def test_face_of_30_px_reaches_the_normalisation_error(tmp_path, recognizer):
    """Between the cascade's 24 px window and MIN_FACE_SIZE: the detector finds it (on a 120 px
    canvas, whose smallest face searched is the window), the normalisation refuses it, saying how
    large the face is and how large it must be."""
    path = tmp_path / "face30.png"
    img = _face_in_canvas(32, canvas=120)
    boxes = detect_faces(equalised_grey(img))
    assert boxes and max(b.w for b in boxes) < MIN_FACE_SIZE, f"expected a detected face under {MIN_FACE_SIZE} px: {boxes}"
    assert cv2.imwrite(str(path), img)
    with pytest.raises(StepError) as info:
        recognizer.recognize(path)
    assert_step_error(info.value, STEP_NORMALISATION, path)
    assert re.search(r"face of \d+x\d+ px is too small", info.value.reason)
    assert f"at least {MIN_FACE_SIZE} px" in info.value.reason


def test_the_face_of_a_person_a_few_metres_from_a_vga_camera_is_recognised():
    """~56 px in a 480 px high frame (3 m from a 60-degree VGA camera): found with --min-face
    0.1 and normalised (refused as too small while the limit was 64 px; bench_face_size.py)."""
    from emrec import DetectorOptions, Recognizer

    img = _face_in_canvas(56, canvas=480)
    r = Recognizer(detector=DetectorOptions(min_face_fraction=0.1)).recognize(img)
    assert 48 <= r.face["box"][2] < 64 and r.emotion in EMOTIONS and len(r.points) == 19


def test_face_above_the_minimum_is_recognised(tmp_path, recognizer):
    path = tmp_path / "face100.png"
    assert cv2.imwrite(str(path), _face_in_canvas(100))
    r = recognizer.recognize(path)
    assert r.emotion in EMOTIONS
    assert min(r.face["box"][2:]) >= MIN_FACE_SIZE
    assert len(r.points) == 19


@pytest.mark.parametrize("w,h", [(30, 34), (MIN_FACE_SIZE - 1, 200), (200, MIN_FACE_SIZE - 1), (10, 10)])
def test_normalise_refuses_a_box_smaller_than_the_minimum(w, h):
    grey = np.full((300, 300), 100, np.uint8)
    with pytest.raises(StepError) as info:
        normalise(grey, Box(20, 20, w, h))
    assert_step_error(info.value, STEP_NORMALISATION, None)
    assert f"{w}x{h}" in info.value.reason and "too small" in info.value.reason


def test_normalise_accepts_the_minimum_size():
    grey = np.full((300, 300), 100, np.uint8)
    out = normalise(grey, Box(20, 20, MIN_FACE_SIZE, MIN_FACE_SIZE))
    assert out.shape == (FACE_HEIGHT, FACE_WIDTH) and out.dtype == np.uint8


# --------------------------------------------------------------------------- component not found


def _normalised_face(path: Path):
    return acquire_face(read_image(path))


@pytest.mark.parametrize("fixture", ALL_FIXTURES, ids=lambda p: p.stem)
@pytest.mark.parametrize("adaptive", [True, False], ids=["adaptive lines", "thesis lines"])
def test_flat_lower_half_names_nose_and_mouth(fixture, adaptive):
    face = _normalised_face(fixture)
    grey = face.grey.copy()
    grey[FACE_HEIGHT // 2 :] = int(grey[FACE_HEIGHT // 2 :].mean())
    contours = detect_contours(grey, adaptive=adaptive)
    with pytest.raises(StepError) as info:
        contour_points(contours)
    assert info.value.step == STEP_FEATURE_DETECTION
    assert "nose" in info.value.reason and "mouth" in info.value.reason
    assert not any(n in info.value.reason for n in ("brow", "eye")), "ROI1 is untouched"


@pytest.mark.parametrize("fixture", ALL_FIXTURES, ids=lambda p: p.stem)
def test_flat_upper_half_names_brows_and_eyes(fixture):
    face = _normalised_face(fixture)
    grey = face.grey.copy()
    grey[: FACE_HEIGHT // 2] = int(grey[: FACE_HEIGHT // 2].mean())
    with pytest.raises(StepError) as info:
        contour_points(detect_contours(grey))
    assert info.value.step == STEP_FEATURE_DETECTION
    for name in ("right brow", "left brow", "right eye", "left eye"):
        assert name in info.value.reason


def _wipe_mouth(bgr: np.ndarray, box: Box) -> np.ndarray:
    """Heavy blur over the lower face (70%-110% of the face box height, 10%-90% of its width),
    feathered so the blur adds no edge of its own: the lips are gone."""
    img = bgr.astype(np.float32)
    mask = np.zeros(bgr.shape[:2], np.float32)
    x0, x1 = box.x + int(0.1 * box.w), box.x + int(0.9 * box.w)
    y0, y1 = box.y + int(0.7 * box.h), box.y + int(1.1 * box.h)
    cv2.rectangle(mask, (x0, y0), (x1, y1), 1.0, -1)
    k = int(0.06 * box.w) | 1
    mask = cv2.GaussianBlur(mask, (k, k), 0)[..., None]
    kb = int(0.25 * box.w) | 1
    blurred = cv2.GaussianBlur(img, (kb, kb), 0)
    return (img * (1 - mask) + blurred * mask).round().astype(np.uint8)


@pytest.fixture(scope="module")
def mouthless(tmp_path_factory):
    """The six fixtures with their mouths blurred away, and what recognize() made of each, with
    the contour backend: it looks for the mouth's contours. (A landmark model always fits a whole
    face shape, mouth included: it can't tell that a mouth is missing.)"""
    recognizer = Recognizer(points="contour")
    d = tmp_path_factory.mktemp("mouthless")
    outcomes = {}
    for f in ALL_FIXTURES:
        bgr = read_image(f)
        path = d / f"{f.stem}_no_mouth.png"
        assert cv2.imwrite(str(path), _wipe_mouth(bgr, acquire_face(bgr, recognizer.detector).box))
        try:
            outcomes[path] = recognizer.recognize(path)
        except StepError as exc:
            outcomes[path] = exc
    return outcomes


def test_face_without_a_mouth_gives_a_feature_detection_error(mouthless):
    """Through the whole pipeline: a face is found, the mouth isn't, and the error says so."""
    errors = {p: o for p, o in mouthless.items() if isinstance(o, StepError)}
    for path, exc in errors.items():
        assert exc.step in STEPS and exc.source == str(path)
        assert_worded(exc.reason)
    feature = [e for e in errors.values() if e.step == STEP_FEATURE_DETECTION]
    assert feature, f"no mouthless face reached a feature detection error: {mouthless}"
    for exc in feature:
        assert "mouth" in exc.reason, exc


def test_erased_mouth_is_never_answered_silently(mouthless):
    """With the lips blurred away there is no mouth to find: a Result with mouth points (placed
    on hair strands or the chin) is a silent wrong answer."""
    silent = {p.name: o.points["8.1"] for p, o in mouthless.items() if isinstance(o, Result)}
    assert not silent, f"mouth points reported on faces without a mouth: {silent}"


# --------------------------------------------------------------------------- a batch


def _run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "emrec.cli", *args],
        capture_output=True, text=True, timeout=CLI_TIMEOUT, cwd=REPO,
    )


@pytest.fixture()
def batch(tmp_path):
    good1, good2 = FIXTURES / "london_001_happy.jpg", FIXTURES / "london_002_neutral.jpg"
    empty, text = _make_empty(tmp_path), _make_text(tmp_path)
    return [good1, empty, text, good2]


def test_cli_batch_runs_every_file_and_names_each_failure(batch):
    good1, empty, text, good2 = batch
    proc = _run_cli("recognize", *map(str, batch))
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 4, proc.stdout
    for line, path in zip(lines, batch):
        assert line.startswith(f"{path}: ")
    for line in (lines[0], lines[3]):
        emotion = line.split(": ", 1)[1].split()[0]
        assert emotion in EMOTIONS, line
        assert "error" not in line
    assert lines[1] == f"{empty}: error: read image failed: file is empty"
    assert lines[2].startswith(f"{text}: error: read image failed: ")


def test_cli_batch_json_has_one_line_per_file(batch):
    proc = _run_cli("recognize", "--json", *map(str, batch))
    assert proc.returncode == 0, proc.stderr
    records = [json.loads(line) for line in proc.stdout.strip().splitlines()]
    assert len(records) == 4
    assert [r["source"] for r in records] == [str(p) for p in batch]
    for r in (records[0], records[3]):
        assert "error" not in r and r["emotion"] in EMOTIONS
    for r, path in zip(records[1:3], batch[1:3]):
        assert set(r["error"]) == {"step", "reason", "file"}
        assert r["error"]["step"] == STEP_READ and r["error"]["file"] == str(path)
        assert_worded(r["error"]["reason"])


def test_cli_batch_where_every_file_fails_exits_1(batch):
    proc = _run_cli("recognize", str(batch[1]), str(batch[2]))
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    assert len(proc.stdout.strip().splitlines()) == 2
