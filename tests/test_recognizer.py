"""The facade: Recognizer.recognize -> Result (JSON), train and evaluate on real data."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from emrec import EMOTIONS, Recognizer, load_dataset
from emrec import emotion as emotion_stages
from emrec import facs, regional
from emrec.acquisition import DetectorOptions
from emrec.constants import MIN_FACE_SIZE
from emrec.datasets import person_split
from emrec.errors import STEP_FACE_DETECTION, STEP_NORMALISATION, DatasetError, ModelError, StepError
from emrec.facs import ROI1_CODES, ROI2_CODES
from emrec.imageio import read_image
from emrec.model import EmrecModel
from emrec.points import POINT_IDS
from emrec.recognizer import FACE_FIELDS, sample_image_path
from emrec.steps import STEP_NAMES

FIXTURES = Path(__file__).parent / "fixtures"


@pytest.fixture(scope="module")
def recognizer():
    return Recognizer()


def test_recognize_the_shipped_sample(recognizer):
    r = recognizer.recognize(sample_image_path())
    assert r.emotion in EMOTIONS and r.emotion_by_angles in EMOTIONS
    assert r.au_codes["distances"]["roi1"] in ROI1_CODES.values()
    assert r.au_codes["angles"]["roi2"] in ROI2_CODES.values()
    # The regional stage's codes too (the shipped models have it), and every code as AU numbers:
    # the sample smiles, which the regional stage reads as AU12 + AU25 in ROI2.
    assert r.au_codes["regional"] == {"roi1": r.au_codes["regional"]["roi1"], "roi2": 1225}
    assert r.aus["regional"]["roi2"] == [12, 25] and r.aus == r.to_dict()["aus"] == r.faces[0].aus
    assert r.aus["distances"]["roi2"] == list(facs.code_aus(r.au_codes["distances"]["roi2"]))
    assert set(r.points) == set(POINT_IDS)
    x, y, w, h = r.face["extended_box"]
    for px, py in r.points.values():  # input-image pixels, inside the normalised face
        assert x - 1 <= px <= x + w + 1 and y - 1 <= py <= y + h + 1
    assert set(r.scores["distances"]["emotion"]) == set(EMOTIONS)
    assert r.wrinkles.keys() == {"roi1", "roi2"}
    for stage in ("read", "face_acquisition", "contours", "feature_points", "parameters", "classification", "total"):
        assert r.timings_ms[stage] >= 0
    # The emotion by distances is the one the scores of the emotion SVM rank first, and the
    # published emotion the one its stage's scores rank first (the shipped models: single).
    scores = r.scores["distances"]["emotion"]
    assert max(scores, key=scores.get) == r.emotions["distances"]
    assert r.emotion_stage == "single" and r.emotion == r.emotions["single"]
    scores = r.scores["single"]["emotion"]
    assert max(scores, key=scores.get) == r.emotion


def test_result_serialises_to_json(recognizer):
    r = recognizer.recognize(str(FIXTURES / "london_001_neutral.jpg"))
    d = json.loads(r.to_json())
    assert d["emotion"] == r.emotion and d["points"]["8.3"] == r.points["8.3"]
    assert d["source"].endswith("london_001_neutral.jpg")
    assert isinstance(d["aus"]["distances"]["roi2"], list)
    assert len(d["distances"]) == 18 and len(d["angles"]) == 14  # 8 + 8 distances, 8 + 4 angles, 2 wrinkle states each
    # The decoded input rides along for callers that show it, outside the JSON.
    assert (r.image == read_image(FIXTURES / "london_001_neutral.jpg")).all() and "image" not in d


def test_recognize_an_array_equals_recognize_the_file(recognizer):
    path = FIXTURES / "london_002_happy.jpg"
    a, b = recognizer.recognize(path), recognizer.recognize(read_image(path))
    assert a.emotion == b.emotion and a.points == b.points and b.source is None
    assert (a.image == b.image).all()


def test_step_images_of_the_detailed_view(recognizer):
    r = recognizer.recognize(sample_image_path(), steps=True)
    assert tuple(r.steps) == STEP_NAMES
    assert all(img.ndim == 3 and img.dtype == np.uint8 for img in r.steps.values())
    assert r.steps["08_feature_points"].shape[:2] == (300, 270)


def test_landmark_backend_runs_the_contour_step_to_the_wrinkles_only(recognizer):
    """Its points are dlib's: of the contour step it needs the wrinkle states alone."""
    from emrec.contours import detect_contours

    assert recognizer.points == "landmarks"
    a = recognizer.analyse(sample_image_path())
    assert a.contours.components == {} and a.contours.passes == ()
    assert a.contours.wrinkles == detect_contours(a.face.grey, components=False).wrinkles
    assert [v[-1] for v in (a.parameters.values["distances"]["roi1"], a.parameters.values["distances"]["roi2"])] == [
        a.contours.wrinkles["roi1"], a.contours.wrinkles["roi2"]]


def test_untrained_recognizer_says_so():
    with pytest.raises(ModelError, match="train"):
        Recognizer(model=None).recognize(sample_image_path())


def test_warm_up_loads_the_models_of_its_thread():
    """warm_up loads what the first image would (dlib's model, the thread's cascade) in the
    calling thread, the one that then recognises; an untrained recognizer has nothing to warm up."""
    import threading

    from emrec import acquisition, landmarks

    loaded = {}

    def in_a_new_thread():
        before = dict(getattr(acquisition._local, "cascades", {}))
        rec = Recognizer(points="landmarks")
        assert rec.warm_up() is rec
        loaded.update(before=before, cascades=set(getattr(acquisition._local, "cascades", {})))

    thread = threading.Thread(target=in_a_new_thread)
    thread.start()
    thread.join(120)
    assert loaded["before"] == {} and acquisition.CASCADE_FILE in loaded["cascades"]
    assert "predictor" in landmarks._shared
    untrained = Recognizer(model=None)
    assert untrained.warm_up() is untrained


def test_training_needs_all_seven_emotions(tmp_path):
    for emotion in ("neutral", "happy"):
        (tmp_path / emotion).mkdir()
    for p in FIXTURES.glob("london_*_neutral.jpg"):
        (tmp_path / "neutral" / p.name).write_bytes(p.read_bytes())
    for p in FIXTURES.glob("london_*_happy.jpg"):
        (tmp_path / "happy" / p.name).write_bytes(p.read_bytes())
    with pytest.raises(DatasetError, match="surprised"):
        Recognizer(model=None).train(load_dataset(tmp_path))


def test_train_and_evaluate_person_independent_on_taiwanese(taiwanese, tmp_path):
    """End to end as in Table 6.2 partition 4: 55% of the persons train, the others test."""
    ds = load_dataset(taiwanese)
    train_idx, test_idx = person_split(ds, 0.55, seed=0)
    train, test = ds.subset(train_idx), ds.subset(test_idx)
    assert not set(train.subjects) & set(test.subjects)
    rec = Recognizer(model=None)
    report = rec.train(train, grouped=True, folds=5)
    assert report.n_images + report.n_failed == len(train)
    assert report.n_failed < 0.10 * len(train)  # no face, or feature points refused as implausible
    assert set(report.svms) == {"roi1_distances", "roi2_distances", "roi1_angles", "roi2_angles", "emotion",
                                "fusion", "single", "roi1_regional", "roi2_regional"}
    path = rec.model.save(tmp_path / "model.json")
    evaluation = Recognizer(path).evaluate(test)
    ev = evaluation.evaluations["distances"]
    assert ev.n_images == len(test)
    majority = max(test.counts().values()) / len(test)
    assert ev.accuracy > majority + 0.05, "better than always answering the largest class"
    assert evaluation.roi_accuracy["distances"]["roi2"] > majority
    assert ev.matrix.sum() == len(test)
    # The stages beyond the thesis, on the same split. With the contour points the fusion stage is
    # level with the thesis's (10 splits: 40.1% against 40.4%, docs/accuracy.md; it is ahead with
    # the landmark points, below), the single-phase stage well ahead.
    assert set(evaluation.evaluations) == {"distances", "angles", "fusion", "single"}
    assert evaluation.evaluations["fusion"].accuracy > max(majority + 0.05, ev.accuracy - 0.03)
    assert evaluation.evaluations["single"].accuracy > ev.accuracy + 0.1
    # The regional AU stage on the contour backend's 19 points: ahead of the thesis's ROI SVMs.
    au = evaluation.roi_accuracy
    assert all(au["regional"][roi] > au["distances"][roi] + 0.05 for roi in ("roi1", "roi2")), au


def test_emotion_stages_with_landmarks_on_taiwanese(taiwanese, tmp_path):
    """The single-phase stage on the canonical face: well past the thesis's stage on strangers."""
    ds = load_dataset(taiwanese)
    train_idx, test_idx = person_split(ds, 0.55, seed=1)
    rec = Recognizer(model=None, points="landmarks", align=True)
    fitted = []

    def fit_progress(names):  # sees each part of the model as its fitting starts, in order
        for name in names:
            fitted.append(name)
            yield name

    rec.train(ds.subset(train_idx), grouped=True, folds=5, emotion_stage="single", fit_progress=fit_progress)
    assert fitted == ["roi1_distances", "roi2_distances", "roi1_angles", "roi2_angles", "emotion", "fusion", "single",
                      "regional", "confidence"]
    assert set(rec.model.svms) == set(fitted) - {"regional", "confidence"} | {"roi1_regional", "roi2_regional"}
    # The single stage's temperature, from folds of held-out training persons.
    assert rec.model.metadata["confidence"]["single"]["grouped"]
    path = rec.model.save(tmp_path / "model.json")
    trained = Recognizer(path)
    assert trained.emotion_stage == "single"
    report = trained.evaluate(ds.subset(test_idx))
    acc = {k: e.accuracy for k, e in report.evaluations.items()}
    assert acc["single"] > 0.55 and acc["single"] > acc["distances"] + 0.1, acc
    # The fusion of the ROI SVMs' scores is ahead of the thesis's stage with these points (10 splits:
    # 52.3% against 44.3%).
    assert acc["fusion"] > acc["distances"] + 0.03, acc
    # The regional stage's AU codes are right far more often than the thesis's ROI SVMs' (10
    # splits, docs/accuracy.md: ~63% / ~59% against 44% / 44%).
    au = report.roi_accuracy
    for roi in ("roi1", "roi2"):
        assert au["regional"][roi] > max(au["distances"][roi], au["angles"][roi]) + 0.08, au
    r = trained.recognize(FIXTURES / "london_002_happy.jpg")
    assert r.emotion == r.emotions["single"] and r.emotion_stage == "single"
    assert set(r.emotions) == {"distances", "angles", "fusion", "single"}
    assert max(r.scores["single"]["emotion"], key=r.scores["single"]["emotion"].get) == r.emotion
    assert max(r.probabilities, key=r.probabilities.get) == r.emotion
    # On the unseen persons the probabilities are near what they say (docs/confidence.md: 0.05 on 5 splits).
    assert report.calibrations["single"].ece < 0.15, report.calibrations["single"]
    for roi, codes in (("roi1", ROI1_CODES), ("roi2", ROI2_CODES)):
        code, scores = r.au_codes["regional"][roi], r.scores["regional"][roi]
        assert code in codes.values() and max(scores, key=scores.get) == str(code)
    assert trained.model.metadata["regional_regions"] == {roi: regional.region(68, roi) for roi in ("roi1", "roi2")}
    # Any stage can be asked for; the thesis's one publishes the emotion by distances.
    thesis = Recognizer(path, emotion_stage="thesis").recognize(FIXTURES / "london_002_happy.jpg")
    assert thesis.emotion == r.emotions["distances"]
    assert trained.model.metadata["single_features"] == list(emotion_stages.SINGLE_BLOCKS)
    # The shape-free face's template, the median shape of the training faces, travels in the model.
    template = np.array(trained.model.metadata["single_template"])
    assert template.shape == (68, 2) and np.all((template > 0) & (template < 128))
    # A model trained before the Gabor jets names no feature blocks: it still reads shape + HOG.
    train = ds.subset(train_idx)
    faces = [rec.parameters(s.path).canonical for s in train.samples[::4]]
    before = emotion_stages.train_single(faces, np.array([s.emotion for s in train.samples[::4]]),
                                         blocks=emotion_stages.SINGLE_BLOCKS_BEFORE_GABOR)
    again = emotion_stages.train_single(faces, np.array([s.emotion for s in train.samples[::4]]),
                                        blocks=emotion_stages.SINGLE_BLOCKS_BEFORE_GABOR)
    # Reproducible: liblinear's sample order is seeded.
    np.testing.assert_array_equal(before.svc.named_steps["svm"].coef_, again.svc.named_steps["svm"].coef_)
    # (nor had it the regional AU stage, which reads the single stage's features).
    metadata = {k: v for k, v in trained.model.metadata.items() if k not in ("single_features", "regional_regions")}
    svms = {n: s for n, s in trained.model.svms.items() if not n.endswith("_regional")}
    old_path = EmrecModel(dict(svms, single=before), metadata).save(tmp_path / "old.json")
    old = Recognizer(old_path).recognize(FIXTURES / "london_002_happy.jpg")
    assert set(old.au_codes) == {"distances", "angles"}
    face = Recognizer(old_path).parameters(FIXTURES / "london_002_happy.jpg").canonical
    x = emotion_stages.single_vector(face, emotion_stages.SINGLE_BLOCKS_BEFORE_GABOR)[None, :]
    assert old.emotions["single"] == before.svc.predict(x)[0]


def test_single_blocks_per_backend():
    """The contour backend's 19 points place no wrinkle zones and no shape-free face."""
    assert emotion_stages.single_blocks(68) == tuple(emotion_stages.SINGLE_BLOCKS)
    assert emotion_stages.single_blocks(19) == ("shape", "hog", "gabor", "expression_logits")
    face = Recognizer(model=None, points="landmarks").parameters(FIXTURES / "london_002_happy.jpg").canonical
    with pytest.raises(ValueError, match="template"):
        emotion_stages.single_vector(face, ("shape", "shape_free_hog"))
    x = emotion_stages.single_vector(face, ("shape", "shape_free_hog"), face.points)
    assert x.shape == (136 + 8100,)


def test_emotion_stage_names_are_checked(tmp_path):
    with pytest.raises(ValueError, match="emotion_stage"):
        Recognizer(emotion_stage="magic")


# --------------------------------------------------------------------------- several faces in one image

SMALL_FACES = DetectorOptions(min_face_fraction=0.05)  # finds the third pasted face, under MIN_FACE_SIZE


@pytest.fixture(scope="module")
def several_faces(tmp_path_factory, paste_faces):
    canvas, regions = paste_faces(3)
    path = tmp_path_factory.mktemp("several_faces") / "three_faces.png"
    assert cv2.imwrite(str(path), canvas)
    return path, regions


def _inside(box, region) -> bool:
    """The box's centre lies in the region, and the box is no larger than it."""
    bx, by, bw, bh = box
    x, y, w, h = region
    return x <= bx + bw / 2 <= x + w and y <= by + bh / 2 <= y + h and bw <= w and bh <= h


@pytest.mark.parametrize("points", ["contour", "landmarks"])
def test_several_faces_are_recognised_largest_first(several_faces, points):
    path, regions = several_faces
    r = Recognizer(points=points, detector=SMALL_FACES).recognize(path)
    assert r.faces_found == len(r.faces) == 3
    boxes = [f.face["box"] for f in r.faces]
    areas = [w * h for _, _, w, h in boxes]
    assert areas == sorted(areas, reverse=True)
    for box, region in zip(boxes, regions):  # pasted largest first too
        assert _inside(box, region), (box, region)
    # faces[0] is the closest face (Algorithm 2), the one of the top-level fields.
    closest = r.faces[0]
    assert closest.ok and all(getattr(closest, k) == getattr(r, k) for k in FACE_FIELDS)
    second = r.faces[1]
    assert second.ok and second.emotion in EMOTIONS and second.emotion_by_angles in EMOTIONS
    x, y, w, h = second.face["extended_box"]
    for px, py in second.points.values():  # on the second face, in input pixels
        assert x - 1 <= px <= x + w + 1 and y - 1 <= py <= y + h + 1
    assert second.points != closest.points and set(second.points) == set(POINT_IDS)
    # The small face is an error of its own, not an exception of the image.
    small = r.faces[2]
    assert not small.ok and small.emotion is None and small.points is None
    assert small.error["step"] == STEP_NORMALISATION and "too small" in small.error["reason"]
    assert small.error["file"] == str(path)
    assert small.face["box"][2] < MIN_FACE_SIZE


def test_several_faces_json(several_faces):
    path, _ = several_faces
    r = Recognizer(detector=SMALL_FACES).recognize(path)
    d = json.loads(r.to_json())
    assert d["faces_found"] == 3 and len(d["faces"]) == 3
    first = d["faces"][0]
    assert {k: first[k] for k in (*FACE_FIELDS, "aus")} == {k: d[k] for k in (*FACE_FIELDS, "aus")}
    assert first["error"] is None and d["faces"][1]["emotion"] in EMOTIONS
    assert d["faces"][2]["error"]["step"] == STEP_NORMALISATION and d["faces"][2]["aus"] is None
    assert d["faces"][2]["face"]["box"] == r.faces[2].face["box"]


def test_max_faces_limits_the_work(several_faces):
    path, _ = several_faces
    rec = Recognizer(detector=SMALL_FACES)
    every, one, two = rec.recognize(path), rec.recognize(path, max_faces=1), rec.recognize(path, max_faces=2)
    assert (len(one.faces), len(two.faces), one.faces_found, two.faces_found) == (1, 2, 3, 3)
    assert one.faces[0] == two.faces[0] == every.faces[0] and two.faces[1] == every.faces[1]
    assert one.emotion == every.emotion and one.points == every.points
    with pytest.raises(ValueError):
        rec.recognize(path, max_faces=0)


def test_one_face_is_a_list_of_one(recognizer):
    r = recognizer.recognize(FIXTURES / "london_002_happy.jpg")
    assert r.faces_found == len(r.faces) == 1 and r.faces[0].face == r.face and r.faces[0].emotion == r.emotion


def test_the_closest_face_failing_still_raises(tmp_path):
    """The thesis's one face: when the closest face can't be recognised, the image fails, even
    where a smaller face could be (here the closest is the only one the normalisation refuses:
    SMALL_FACES is not needed, the image is small)."""
    img = cv2.resize(read_image(FIXTURES / "london_001_neutral.jpg"), (80, 80), interpolation=cv2.INTER_AREA)
    path = tmp_path / "small.png"
    assert cv2.imwrite(str(path), img)
    with pytest.raises(StepError) as info:
        Recognizer().recognize(path)
    assert info.value.step in (STEP_FACE_DETECTION, STEP_NORMALISATION)


def test_other_faces_of_a_rotated_search_frame(paste_faces):
    """Alignment on, both faces tilted past what the upright cascade finds: the search's frame
    has both, and the second is turned like the first, then levelled by its own eyes."""
    # (At 25 degrees the search misses the smaller face; on the 960 px canvas the upright cascade
    # finds something.)
    canvas, regions = paste_faces(2, tilt=40, width=1100)
    rec = Recognizer(points="landmarks", align=True)
    with pytest.raises(StepError, match="no face"):
        Recognizer(points="landmarks", align=False, detector=DetectorOptions(fallback=False)).recognize(canvas)
    r = rec.recognize(canvas)
    assert all(f.face["detector"] == "haar" for f in r.faces)  # the rotated search, before the fallback
    assert len(r.faces) == 2 and all(f.ok for f in r.faces), [f.error for f in r.faces]
    for f, region in zip(r.faces, regions):
        assert f.face["rotation"] == pytest.approx(-40, abs=6), f.face
        x, y = np.mean(list(f.points.values()), axis=0)
        rx, ry, rw, rh = region
        assert rx < x < rx + rw and ry < y < ry + rh


def test_a_thesis_only_model_skips_the_canonical_face_and_can_be_retrained_with_it(taiwanese, tmp_path):
    small = load_dataset(taiwanese)
    small = small.subset(range(0, len(small), 8))
    rec = Recognizer(model=None)
    rec.train(small, fixed_parameters=True, stages=())
    thesis_only = Recognizer(rec.model.save(tmp_path / "thesis.json"))
    assert thesis_only.parameters(FIXTURES / "london_001_neutral.jpg").canonical is None  # not needed: not made
    assert thesis_only.parameters(FIXTURES / "london_001_neutral.jpg", canonical=True).canonical is not None
    assert set(thesis_only.recognize(FIXTURES / "london_001_neutral.jpg").emotions) == {"distances", "angles"}
    # The same recognizer trains the single-phase stage: its extraction makes the canonical face then.
    report = thesis_only.train(small, fixed_parameters=True, stages=("single",), emotion_stage="single")
    r = thesis_only.recognize(FIXTURES / "london_001_neutral.jpg")
    assert r.emotion_stage == "single" and r.emotion == r.emotions["single"]
    # With its probabilities: the temperature fitted on folds of faces (the persons not given here).
    confidence = thesis_only.model.metadata["confidence"]["single"]
    assert not confidence["grouped"] and confidence["n_faces"] == report.n_images and r.confidence == max(r.probabilities.values())
    # Without: the same answer, no probabilities.
    thesis_only.train(small, fixed_parameters=True, stages=("single",), emotion_stage="single", confidence=False)
    again = thesis_only.recognize(FIXTURES / "london_001_neutral.jpg")
    assert again.emotion == r.emotion and again.probabilities is None and thesis_only.model.metadata["confidence"] == {}
