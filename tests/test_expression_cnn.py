"""The pretrained expression CNN (emrec.expression_cnn) as the single-phase stage's feature block:
its crop of the Haar face, its answers on real London faces (CC BY), its place in the features."""

from __future__ import annotations

import hashlib
import threading
from importlib import resources
from pathlib import Path

import cv2
import numpy as np
import pytest

from emrec import Recognizer
from emrec import emotion as E
from emrec import expression_cnn as cnn
from emrec.acquisition import Box, _box_corners, crop_padded, detect_faces, equalised_grey
from emrec.canonical import CanonicalFace
from emrec.errors import ModelError
from emrec.facs import EMOTIONS
from emrec.imageio import read_image
from emrec.model import EmrecModel
from emrec.recognizer import default_model_path
from emrec.regional import region, region_columns

FIXTURES = Path(__file__).parent / "fixtures"


@pytest.fixture(scope="module")
def faces():
    """{fixture name: (Analysis, its canonical face)} for the six London fixtures."""
    rec = Recognizer(model=None, points="landmarks", align=True)
    out = {}
    for path in sorted(FIXTURES.glob("london_*.jpg")):
        a = rec.analyse(path, canonical=True)
        out[path.stem] = (a, a.parameters.canonical)
    return out


def _corners(b: Box) -> np.ndarray:
    """An upright box's four corners, as Face.box_corners gives them."""
    return _box_corners(None, b)


def test_crop_is_the_haar_box_shrunk(faces):
    image = read_image(FIXTURES / "london_001_happy.jpg")
    grey = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    box = detect_faces(equalised_grey(image))[0]
    # An upright box is its pixels shrunk by area averaging, as fer feeds the network.
    def direct(b):
        return cv2.resize(crop_padded(grey, b), (cnn.INPUT_SIZE, cnn.INPUT_SIZE), interpolation=cv2.INTER_AREA)

    mine = cnn.face_crop(grey, _corners(box))
    assert mine.shape == (cnn.INPUT_SIZE, cnn.INPUT_SIZE) and mine.dtype == np.uint8
    np.testing.assert_array_equal(mine, direct(box))
    # Reaching past the image's border: the border replicated, as crop_padded does.
    edge = Box(-40, box.y, box.w, box.h)
    np.testing.assert_array_equal(cnn.face_crop(grey, _corners(edge)), direct(edge))
    # The recognizer's crop is the chosen face's box (before the chin extension), in the frame
    # the face was found in.
    a, face = faces["london_001_happy"]
    np.testing.assert_array_equal(face.expression_crop, cnn.face_crop(grey, a.face.box_corners(a.face.box)))


def test_crop_of_a_turned_box_is_the_upright_crop():
    """A box of a turned frame is read by its turned corners: the face rotated by 20 degrees and
    cropped by its box's rotated corners is the upright face's crop."""
    grey = cv2.cvtColor(read_image(FIXTURES / "london_002_neutral.jpg"), cv2.COLOR_BGR2GRAY)
    box = Box(220, 260, 400, 400)
    upright = cnn.face_crop(grey, _corners(box))
    centre = (box.x + box.w / 2, box.y + box.h / 2)
    m = cv2.getRotationMatrix2D(centre, 20, 1.0)
    turned = cv2.warpAffine(grey, m, grey.shape[::-1], flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    corners = _corners(box) @ m[:, :2].T + m[:, 2]
    again = cnn.face_crop(turned, corners)
    assert np.mean(np.abs(again.astype(int) - upright.astype(int))[8:-8, 8:-8]) < 6


def test_answers_on_london_faces(faces):
    """The network alone tells each London fixture's smile from the same person's neutral face."""
    for person in ("001", "002", "003"):
        happy = cnn.logits(faces[f"london_{person}_happy"][1].expression_crop)
        neutral = cnn.logits(faces[f"london_{person}_neutral"][1].expression_crop)
        h, n = cnn.CLASSES.index("happy"), cnn.CLASSES.index("neutral")
        assert happy[h] - happy[n] > neutral[h] - neutral[n], person
        assert happy.shape == (7,) and np.all(np.isfinite(happy))


def test_mirrored_face_flips_the_crop(faces):
    face = faces["london_003_happy"][1]
    mirrored = face.mirrored()
    np.testing.assert_array_equal(mirrored.expression_crop, face.expression_crop[:, ::-1])
    assert mirrored.mirrored().expression_crop.tobytes() == face.expression_crop.tobytes()


def test_block_of_the_single_stage(faces):
    face = faces["london_001_neutral"][1]
    blocks = E.single_blocks(len(face.points))
    assert "expression_logits" in blocks and "expression_logits" in E.single_blocks(19)
    assert "expression_cnn" not in blocks  # the eleventh session's block: read, not trained by default
    blocks += ("expression_cnn",)
    parts = dict(zip(blocks, E.single_parts(face, blocks, face.points)))
    z = cnn.logits(face.expression_crop)
    np.testing.assert_allclose(parts["expression_logits"], z)
    # The former block: the log-probabilities, the logits less their log-sum-exp.
    log_p = parts["expression_cnn"]
    assert np.exp(log_p).sum() == pytest.approx(1, abs=1e-9) and np.all(log_p <= 0)
    np.testing.assert_allclose(z - log_p, np.full(7, (z - log_p)[0]))
    bare = CanonicalFace(face.image, face.points, face.transform)
    for block in cnn.BLOCKS:
        with pytest.raises(ValueError, match="expression_crop"):
            E.single_parts(bare, ("shape", block))
    # The network reads the whole face: no region's AU codes read its columns.
    for roi in ("roi1", "roi2"):
        columns = dict(zip(blocks, region_columns(blocks, region(68, roi))))
        assert len(columns["expression_logits"]) == len(columns["expression_cnn"]) == 0 and len(columns["hog"]) > 0


def test_a_model_of_the_former_block_still_trains_and_answers(faces):
    """A model of the eleventh session names the log-probabilities' block: it trains (at its own
    weight) and answers, reading the same network."""
    names = sorted(faces)
    canon = [faces[n][1] for n in names]
    y = np.array([n.rsplit("_", 1)[1] for n in names])
    model = E.train_single(canon, y, blocks=("shape", "expression_cnn"), mirrored=True)
    X = np.vstack([E.single_vector(f, ("shape", "expression_cnn")) for f in canon])
    assert list(model.svc.predict(X)) == list(y)


def test_a_model_file_naming_the_former_block_loads_and_answers(tmp_path):
    """A model file whose single stage names the eleventh session's block loads and answers; one
    naming a block no emrec makes is refused by name."""
    model = EmrecModel.load(default_model_path())
    features = model.metadata["single_features"]
    model.metadata["single_features"] = ["expression_cnn" if b == "expression_logits" else b for b in features]
    former = model.save(tmp_path / "former.json")
    result = Recognizer(model=former).recognize(FIXTURES / "london_002_happy.jpg")
    assert result.emotion in EMOTIONS
    model.metadata["single_features"] = features + ["expression_from_the_future"]
    with pytest.raises(ModelError, match="expression_from_the_future"):
        Recognizer(model=model.save(tmp_path / "future.json"))


def test_wrong_input_is_refused():
    with pytest.raises(ValueError, match="64x64"):
        cnn.logits(np.zeros((48, 48), np.uint8))


def test_one_interpreter_per_thread_gives_the_same_answers(faces):
    crops = [f.expression_crop for _, f in faces.values()]
    expected = [cnn.logits(c) for c in crops]
    results: dict[int, list[np.ndarray]] = {}

    def work(k: int) -> None:
        results[k] = [cnn.logits(c) for c in crops * 3]

    threads = [threading.Thread(target=work, args=(k,)) for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert sorted(results) == [0, 1, 2]
    for got in results.values():
        for g, e in zip(got, expected * 3):
            np.testing.assert_allclose(g, e, atol=1e-6)


def test_crop_made_only_where_a_model_or_a_training_reads_it():
    """A model from before the CNN (its metadata names no such block) costs no crop; asking for
    the canonical face, as a training does, makes it all the same."""
    rec = Recognizer()
    path = FIXTURES / "london_002_happy.jpg"
    assert rec.parameters(path).canonical.expression_crop is not None
    model = rec.model
    model.metadata["single_features"] = [b for b in model.metadata["single_features"] if b not in cnn.BLOCKS]
    rec.model = model  # what the single stage reads is read from the metadata when the model is set
    assert rec.parameters(path).canonical.expression_crop is None
    assert rec.parameters(path, canonical=True).canonical.expression_crop is not None


def test_shipped_file_is_the_one_attribution_describes():
    """The copy's hash is the one ATTRIBUTION.md gives, and its graph ends at the pooled logits,
    the change that file describes."""
    data = resources.files("emrec") / "data"
    digest = hashlib.sha256((data / cnn.MODEL_FILE).read_bytes()).hexdigest()
    assert f"copy's sha256: {digest}" in " ".join((data / "ATTRIBUTION.md").read_text().split())
    interpreter, _, z_index = cnn._interpreter()
    output = interpreter.get_output_details()[0]
    assert output["index"] == z_index and "global_average_pooling" in output["name"]
    assert tuple(output["shape"]) == (1, len(cnn.CLASSES))
