"""The stages' probabilities (emrec.confidence: temperature scaling fitted on held-out persons)
and their measures (emrec.evaluation.calibration, plot_reliability)."""

from __future__ import annotations

import copy

import cv2
import numpy as np
import pytest
from scipy.special import softmax

from emrec import Recognizer
from emrec import confidence
from emrec import emotion as emotion_stages
from emrec.evaluation import calibration, plot_reliability
from emrec.facs import EMOTIONS
from emrec.errors import ModelError
from emrec.model import EmrecModel
from emrec.recognizer import default_model_path

from conftest import FIXTURES


def test_fit_temperature_recovers_the_temperature_the_labels_were_drawn_at():
    rng = np.random.default_rng(0)
    scores = rng.normal(0.0, 2.0, size=(4000, 7))
    for true_t in (0.4, 1.0, 2.5):
        labels = np.array([rng.choice(7, p=p) for p in softmax(scores / true_t, axis=1)])
        assert confidence.fit_temperature(scores, labels) == pytest.approx(true_t, rel=0.1)


def test_probabilities_keep_the_answer_and_sum_to_one():
    scores = np.array([[-0.5, 0.6, -0.8, -2.5], [1.0, 1.0, 0.0, -1.0]])
    for t in (0.3, 1.0, 4.0):
        p = confidence.probabilities(scores, t)
        assert p == pytest.approx(softmax(scores / t, axis=1), abs=1e-12)  # scipy's
        assert p.sum(axis=1) == pytest.approx([1.0, 1.0])
        assert (p.argmax(axis=1) == scores.argmax(axis=1)).all()
    # A lower temperature is surer of the same answer.
    assert confidence.probabilities(scores[0], 0.3).max() > confidence.probabilities(scores[0], 4.0).max()


def test_no_confidence_for_an_emotion_with_one_face():
    assert confidence.fit_confidence([None, None, None], np.array(["happy", "happy", "sad"]), None, 0, {}) == {}


def test_calibration_of_known_probabilities():
    truth = ["happy", "sad", "happy", "neutral", "happy"]
    probs = [{"happy": 0.95, "sad": 0.05},   # right, bin 0.9-1.0
             {"happy": 0.15, "sad": 0.85},   # right, bin 0.8-0.9
             {"happy": 0.35, "sad": 0.65},   # wrong, bin 0.6-0.7
             None,                           # a step failed: not counted
             {"happy": 0.55, "sad": 0.45}]   # right, bin 0.5-0.6
    c = calibration(truth, probs)
    assert c.n == 4 and c.accuracy == pytest.approx(0.75)
    assert c.mean_confidence == pytest.approx((0.95 + 0.85 + 0.65 + 0.55) / 4)
    assert c.log_loss == pytest.approx(-np.mean(np.log([0.95, 0.85, 0.35, 0.55])))
    # Each face alone in its bin: ECE is the mean of |hit - probability|.
    assert c.ece == pytest.approx(np.mean([0.05, 0.15, 0.65, 0.45]))
    assert [b["n"] for b in c.bins] == [0, 0, 0, 0, 0, 1, 1, 0, 1, 1]
    assert c.coverage(0.8) == pytest.approx((0.5, 1.0))
    assert c.coverage(0.6) == pytest.approx((0.75, 2 / 3))
    with pytest.raises(ValueError, match="no face"):
        calibration(["happy"], [None])
    with pytest.raises(ValueError, match="2 true labels but 1"):
        calibration(["happy", "sad"], [None])


def test_reliability_diagram_is_written(tmp_path):
    rng = np.random.default_rng(1)
    truth = list(rng.choice(EMOTIONS, 200))
    probs = [dict(zip(EMOTIONS, softmax(rng.normal(size=7) * 3))) for _ in truth]
    path = plot_reliability({"random": calibration(truth, probs)}, tmp_path / "out" / "reliability.png", title="t")
    image = cv2.imread(str(path))
    assert image is not None and min(image.shape[:2]) > 200
    with pytest.raises(ValueError):
        plot_reliability({}, tmp_path / "none.png")


@pytest.mark.parametrize("points", ["landmarks", "contour"])
def test_shipped_models_give_the_single_stage_probabilities(points):
    """Both shipped models were trained with the temperature (person-grouped held-out folds of
    the taiwanese training set); the answer is the single stage's highest score as before."""
    rec = Recognizer(points=points)
    meta = rec.model.metadata["confidence"]["single"]
    assert meta["grouped"] and meta["folds"] == 5 and meta["temperature"] > 0 and meta["n_faces"] > 1000
    r = rec.recognize(FIXTURES / "london_001_happy.jpg")
    assert set(r.probabilities) == set(EMOTIONS) and sum(r.probabilities.values()) == pytest.approx(1.0, abs=1e-3)
    assert r.confidence == r.probabilities[r.emotion] == max(r.probabilities.values())
    scores = r.scores["single"]["emotion"]
    assert r.emotion == max(scores, key=scores.get)
    expected = softmax(np.array(list(scores.values())) / meta["temperature"])
    assert list(r.probabilities.values()) == pytest.approx(expected, abs=1e-3)
    assert r.to_dict()["confidence"] == r.confidence and r.faces[0].probabilities == r.probabilities
    # The regional stage's AU codes, each ROI's the most probable of its own temperature's probabilities.
    for roi in ("roi1", "roi2"):
        au = r.au_probabilities[roi]
        assert rec.model.metadata["confidence"][f"{roi}_regional"]["temperature"] > 0
        assert sum(au.values()) == pytest.approx(1.0, abs=1e-3) and max(au, key=au.get) == str(r.au_codes["regional"][roi])


def test_fusion_probabilities_are_its_logistic_regressions_and_the_thesis_stage_has_none():
    rec = Recognizer(emotion_stage="fusion")
    image = FIXTURES / "london_002_neutral.jpg"
    r = rec.recognize(image)
    fusion = rec.model.svms["fusion"].svc
    x = emotion_stages.fusion_vector(
        {name: np.array([list(r.scores[name.split("_")[1]][name.split("_")[0]].values())])
         for name in emotion_stages.FUSED_SVMS},
        emotion_stages.wrinkle_states(rec.parameters(image)))
    # Scores rounded to 4 decimals in the Result: the probabilities agree to that.
    expected = dict(zip(fusion.classes_, fusion.predict_proba(x)[0]))
    assert r.probabilities == pytest.approx(expected, abs=2e-3)
    assert r.confidence == r.probabilities[r.emotion]
    thesis = Recognizer(emotion_stage="thesis").recognize(image)
    assert thesis.probabilities is None and thesis.confidence is None


def test_a_model_without_the_temperature_gives_no_single_probabilities():
    """Models trained before the temperatures: the single and regional stages answer as before,
    without probabilities."""
    model = EmrecModel.load(default_model_path())
    older = EmrecModel(model.svms, copy.deepcopy(model.metadata))
    del older.metadata["confidence"]
    r = Recognizer(older).recognize(FIXTURES / "london_001_happy.jpg")
    assert r.emotion == Recognizer(model).recognize(FIXTURES / "london_001_happy.jpg").emotion
    assert r.probabilities is None and r.confidence is None and r.au_probabilities is None
    assert "single" not in Recognizer(older).classify(Recognizer(older).parameters(FIXTURES / "london_001_happy.jpg")).probabilities


@pytest.mark.parametrize("confidence", [{"single": {"temperature": "hot"}}, {"single": {"temperature": -1.0}},
                                        {"single": 0.4}, {"emotion": {"temperature": 0.4}}])
def test_a_model_with_a_bad_temperature_is_refused(confidence):
    model = EmrecModel.load(default_model_path())
    bad = EmrecModel(model.svms, {**copy.deepcopy(model.metadata), "confidence": confidence})
    with pytest.raises(ModelError, match="not a positive temperature"):
        Recognizer(bad)
