"""SVM training like train_auto (6.2.4) and safe, versioned model files."""

import json

import numpy as np
import pytest

from emrec.classifier import train_svm
from emrec.constants import C_GRID, GAMMA_GRID
from emrec.errors import DatasetError, ModelError
from emrec.model import FORMAT_VERSION, SVM_NAMES, EmrecModel


def test_grids_hold_the_values_of_tables_6_3_to_6_5():
    for c in (0.5, 62.5, 312.5):
        assert any(abs(c - g) < 1e-9 for g in C_GRID)
    for g in (0.00225, 0.50625):
        assert any(abs(g - x) < 1e-12 for x in GAMMA_GRID)
    assert C_GRID[0] == 0.1 and GAMMA_GRID[0] == 1e-5


def _blobs(n_per_class=12, classes=(0, 6, 125), seed=0):
    rng = np.random.default_rng(seed)
    X = np.vstack([rng.normal(i, 0.15, size=(n_per_class, 3)) for i in range(len(classes))])
    y = np.repeat(classes, n_per_class)
    groups = np.tile(np.arange(n_per_class) // 2, len(classes))  # 6 persons, each in every class
    return X, y, groups


def test_grid_search_separates_blobs_and_reports_its_choice():
    X, y, _ = _blobs()
    svm = train_svm(X, y, folds=4)
    assert svm.C in C_GRID and svm.gamma in GAMMA_GRID
    assert svm.cv_accuracy > 0.9
    assert (svm.predict(X) == y).mean() > 0.95
    assert svm.scores(X[:2]).shape == (2, 3)
    assert "4-fold" in svm.selection


def test_person_grouped_folds_and_fewer_folds_for_small_sets():
    X, y, groups = _blobs(n_per_class=4)
    svm = train_svm(X, y, groups=groups, folds=10)
    assert "person-grouped" in svm.selection and "2-fold" in svm.selection


def test_one_class_is_a_clear_error_and_fixed_parameters_skip_the_search():
    X, y, _ = _blobs()
    with pytest.raises(DatasetError, match="two classes"):
        train_svm(X, np.zeros(len(X)), folds=3)
    svm = train_svm(X[:3], y[[0, 12, 24]], fixed=(62.5, 0.50625))
    assert (svm.C, svm.gamma) == (62.5, 0.50625) and svm.cv_accuracy is None


@pytest.fixture(scope="module")
def small_model(tmp_path_factory):
    X, y, _ = _blobs()
    svms = {name: train_svm(X, y, folds=3) for name in SVM_NAMES}
    model = EmrecModel(svms, {"points": "contour", "scaled": True})
    path = tmp_path_factory.mktemp("model") / "m.json"
    model.save(path)
    return model, path, X


def test_model_round_trip_predicts_the_same(small_model):
    model, path, X = small_model
    loaded = EmrecModel.load(path)
    for name in SVM_NAMES:
        assert np.array_equal(loaded.svms[name].predict(X), model.svms[name].predict(X))
        assert np.allclose(loaded.svms[name].scores(X), model.svms[name].scores(X))
    assert loaded.metadata == {"points": "contour", "scaled": True}
    body = json.loads(path.read_text())  # plain JSON, no pickle
    assert body["format"] == "emrec-model" and body["format_version"] == FORMAT_VERSION


def test_truncated_tampered_and_other_version_files_are_refused(small_model, tmp_path):
    _, path, _ = small_model
    text = path.read_text()
    truncated = tmp_path / "truncated.json"
    truncated.write_text(text[: len(text) // 2])
    with pytest.raises(ModelError, match="truncated"):
        EmrecModel.load(truncated)
    body = json.loads(text)
    body["svms"]["emotion"]["C"] = 999.0
    tampered = tmp_path / "tampered.json"
    tampered.write_text(json.dumps(body))
    with pytest.raises(ModelError, match="checksum"):
        EmrecModel.load(tampered)
    body = json.loads(text)
    body["format_version"] = FORMAT_VERSION + 1
    other = tmp_path / "other.json"
    other.write_text(json.dumps(body))
    with pytest.raises(ModelError, match="version"):
        EmrecModel.load(other)
    foreign = tmp_path / "foreign.json"
    foreign.write_text('{"hello": 1}')
    with pytest.raises(ModelError, match="not an emrec model"):
        EmrecModel.load(foreign)
    with pytest.raises(ModelError, match="does not exist"):
        EmrecModel.load(tmp_path / "missing.json")


def _rewritten(path, tmp_path, change) -> "Path":
    """A copy of a model file with its JSON body changed by `change` and its checksum made anew."""
    from emrec.model import _digest

    body = json.loads(path.read_text())
    body.pop("sha256")
    change(body)
    body["sha256"] = _digest(body)
    out = tmp_path / "rewritten.json"
    out.write_text(json.dumps(body))
    return out


def test_a_loaded_model_decodes_its_estimators_only_where_asked(small_model):
    model, path, X = small_model
    loaded = EmrecModel.load(path)
    svm = loaded.svms["emotion"]
    assert svm._svc is None and svm.decision is not None  # recognising reads the arrays alone
    assert svm.classes == model.svms["emotion"].classes
    np.testing.assert_array_equal(svm.svc.support_vectors_, model.svms["emotion"].svc.support_vectors_)
    assert svm._svc is not None  # decoded by skops on first use


def test_version_1_files_are_read_and_damaged_arrays_refused(small_model, tmp_path):
    model, path, X = small_model
    model.save(tmp_path / "v1.json", format_version=1)  # as emrec wrote models before version 2
    body = json.loads((tmp_path / "v1.json").read_text())
    assert body["format_version"] == 1 and not any("decision" in e for e in body["svms"].values())
    old = EmrecModel.load(tmp_path / "v1.json")
    for name in SVM_NAMES:
        assert old.svms[name]._svc is not None  # read by skops, as version 1 was
        np.testing.assert_array_equal(old.svms[name].predict(X), model.svms[name].predict(X))
    with pytest.raises(ValueError, match="format_version"):
        model.save(tmp_path / "v3.json", format_version=3)

    def shorter(body):
        arrays = body["svms"]["roi1_angles"]["decision"]["support_vectors"]
        arrays["shape"] = [arrays["shape"][0] - 1, arrays["shape"][1]]

    with pytest.raises(ModelError, match="roi1_angles.*damaged decision function"):
        EmrecModel.load(_rewritten(path, tmp_path, shorter))

    def foreign_dtype(body):
        body["svms"]["emotion"]["decision"]["intercept"]["dtype"] = "|O"

    with pytest.raises(ModelError, match="emotion.*damaged decision function"):
        EmrecModel.load(_rewritten(path, tmp_path, foreign_dtype))


def test_a_version_1_model_saved_again_is_a_whole_version_2_model(tmp_path):
    """The shipped model as version 1 wrote it (skops alone, no shape-free warp), read and saved
    again: the arrays recognising reads are all there, and its answers the same."""
    from emrec import Recognizer
    from emrec.canonical import TemplateWarp, template_warp
    from emrec.recognizer import default_model_path, sample_image_path

    shipped = default_model_path("landmarks")
    EmrecModel.load(shipped).save(tmp_path / "v1.json", format_version=1)
    old = EmrecModel.load(tmp_path / "v1.json")
    assert "single_template_warp" not in old.metadata
    again = tmp_path / "again.json"
    old.save(again)
    body = json.loads(again.read_text())
    assert body["format_version"] == FORMAT_VERSION and all("decision" in e for e in body["svms"].values())
    md = body["metadata"]
    warp = TemplateWarp.from_json(md["single_template_warp"], len(md["single_template"]) + 8)
    np.testing.assert_array_equal(warp.weights, template_warp(np.asarray(md["single_template"])).weights)
    a, b = Recognizer(shipped).recognize(sample_image_path()), Recognizer(again).recognize(sample_image_path())
    assert a.to_dict()["emotions"] == b.to_dict()["emotions"] and a.to_dict()["scores"] == b.to_dict()["scores"]


def test_a_damaged_shape_free_warp_is_a_model_error(tmp_path):
    from emrec import Recognizer
    from emrec.recognizer import default_model_path

    def damaged(body):
        body["metadata"]["single_template_warp"]["indices"]["shape"] = [10, 3]

    with pytest.raises(ModelError, match="shape-free warp is damaged"):
        Recognizer(_rewritten(default_model_path("landmarks"), tmp_path, damaged))


def test_recognising_imports_neither_scikit_learn_nor_skops():
    """Their imports take 3-4 s on a slow machine (docs/bench_startup.txt): recognising the sample
    with the shipped model reads the decision functions' arrays and the shape-free warp and
    imports neither, nor SciPy."""
    import subprocess
    import sys

    code = ("import sys; from emrec import Recognizer; from emrec.recognizer import sample_image_path; "
            "r = Recognizer().recognize(sample_image_path()); assert r.emotion, r; "
            "print(sorted(m for m in ('sklearn', 'skops', 'pandas', 'scipy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_save_is_atomic(small_model, tmp_path, monkeypatch):
    model, path, _ = small_model
    target = tmp_path / "keep.json"
    model.save(target)
    before = target.read_bytes()
    import emrec.model as m

    def crash_half_way(obj, f, **kwargs):
        f.write('{"format": "emrec-model", "svms": {')  # part of the file reaches the disk
        raise OSError("disk full")

    monkeypatch.setattr(m.json, "dump", crash_half_way)
    with pytest.raises(OSError, match="disk full"):
        model.save(target)
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["keep.json"]  # no temp file left behind


def test_one_vs_rest_scores_equal_scikit_learns():
    """TrainedSVM.scores computes the RBF SVC's one-vs-one values from its arrays (emrec.decision)
    and turns them into one-vs-rest ones itself; the values must be scikit-learn's own, and the
    labels LibSVM's."""
    from sklearn.svm import SVC

    from emrec.classifier import TrainedSVM

    rng = np.random.default_rng(0)
    X, y = rng.normal(size=(300, 9)), rng.integers(0, 7, 300)
    svc = SVC(C=10, gamma=0.5).fit(X, y)
    Q = rng.normal(size=(600, 9))  # more rows than decision.ROWS_AT_A_TIME
    svm = TrainedSVM(svc, 10, 0.5, "", None)
    np.testing.assert_allclose(svm.scores(Q), svc.decision_function(Q), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(svm.predict(Q), svc.predict(Q))
    assert svc.decision_function_shape == "ovr", "the model's own SVC is left as it was"


def test_scores_without_scikit_learn_are_scikit_learns():
    """TrainedSVM's decision function (emrec.decision): the same values as scikit-learn's
    decision_function for the RBF SVC (one-vs-one and one-vs-rest) and the scaled linear
    pipelines, of several classes and of two, and a ValueError where the input is wrong."""
    import copy

    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import LinearSVC

    from emrec.classifier import TrainedSVM
    from emrec.confidence import probabilities
    from emrec.decision import LinearDecision, RBFDecision, ovo_to_ovr

    rng = np.random.default_rng(1)
    Q = rng.normal(1.0, 1.0, size=(9, 3))
    for classes in ((0, 6, 125, 7), (0, 6)):
        X, y, _ = _blobs(classes=classes)
        svm = train_svm(X, y, fixed=(62.5, 0.5))
        assert isinstance(svm.decision, RBFDecision)
        raw = copy.copy(svm.svc)
        raw.decision_function_shape = "ovo"
        ovo = svm.decision.ovo(Q)
        # scikit-learn flips the sign of a two-class SVC's value; LibSVM's own is > 0 for the first class
        np.testing.assert_allclose(ovo, raw.decision_function(Q).reshape(len(Q), -1) * (-1 if len(classes) == 2 else 1),
                                   rtol=0, atol=1e-12)
        np.testing.assert_array_equal(svm.scores(Q), ovo_to_ovr(ovo, len(classes)))
        if len(classes) > 2:
            np.testing.assert_allclose(svm.scores(Q), svm.svc.decision_function(Q), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(svm.predict(Q), svm.svc.predict(Q))
        np.testing.assert_array_equal(svm.predict_with_scores(Q)[0], svm.svc.predict(Q))
        with pytest.raises(ValueError):
            svm.scores(np.array([[1.0, np.nan, 0.0]]))
        with pytest.raises(ValueError):
            svm.scores(np.ones((1, 4)))
        for clf in (LogisticRegression(max_iter=1000), LinearSVC()):
            pipe = Pipeline([("scale", StandardScaler()), ("clf", clf)]).fit(X, y)
            t = TrainedSVM(pipe, 1.0, 0.0, "fixed", None)
            assert isinstance(t.decision, LinearDecision)
            expected = pipe.decision_function(Q)
            if len(classes) == 2:  # one value, the second class's side: scores (0, value)
                expected = np.column_stack([np.zeros(len(Q)), expected])
            np.testing.assert_allclose(t.scores(Q), expected, rtol=1e-12, atol=1e-12)
            np.testing.assert_array_equal(t.predict(Q), pipe.predict(Q))
            np.testing.assert_array_equal(t.predict_with_scores(Q)[0], pipe.predict(Q))
            if isinstance(clf, LogisticRegression):  # the scores' softmax is the regression's probability
                np.testing.assert_allclose(probabilities(t.scores(Q), 1.0), pipe.predict_proba(Q), rtol=1e-9)
            with pytest.raises(ValueError):
                t.scores(np.array([[1.0, np.inf, 0.0]]))
