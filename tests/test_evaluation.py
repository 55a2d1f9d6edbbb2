"""Tests of emrec.evaluation on the thesis's Figure 6.6 confusion matrix (equations 6.1-6.10)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from emrec.evaluation import (
    FAILED,
    ClassMetrics,
    Evaluation,
    confusion_matrix,
    evaluate,
    format_report,
    metrics_from_matrix,
    plot_confusion_matrix,
    plot_roc,
)
from emrec.facs import EMOTIONS

REPO = Path(__file__).resolve().parents[1]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

# Figure 6.6: distance parameters, partition 5 (60% trained, 40% tested).
# Rows: true class; columns: recognised class, both in EMOTIONS order.
FIGURE_6_6 = np.array(
    [
        #  ha  su  sa  fe  an  di  ne
        [21, 0, 0, 0, 0, 2, 0],  # happy
        [0, 18, 1, 4, 0, 0, 0],  # surprised
        [0, 0, 1, 8, 7, 4, 3],  # sad
        [0, 2, 1, 17, 1, 1, 1],  # fearful
        [0, 0, 1, 2, 13, 2, 5],  # angry
        [0, 1, 0, 0, 1, 21, 0],  # disgusted
        [0, 1, 1, 7, 6, 1, 7],  # neutral
    ]
)


def expand(matrix, classes=EMOTIONS):
    """Label lists that produce `matrix` (last column, if any, = FAILED)."""
    columns = list(classes) + [FAILED]
    true, predicted = [], []
    for i, row in enumerate(np.asarray(matrix)):
        for j, count in enumerate(row):
            true += [classes[i]] * int(count)
            predicted += [columns[j]] * int(count)
    return true, predicted


@pytest.fixture
def fig66() -> Evaluation:
    return metrics_from_matrix(FIGURE_6_6)


# --------------------------------------------------------------------------- #
# Equations 6.6-6.10 on Figure 6.6
# --------------------------------------------------------------------------- #


def test_happy_matches_thesis_equations(fig66):
    happy = fig66.per_class["happy"]
    # eq. 6.6: 21 / (21 + 0 + 0 + 0 + 0 + 0 + 0)
    assert happy.precision == 1.0
    # eq. 6.7: 21 / (21 + 0 + 0 + 0 + 0 + 2 + 0) = 0.913
    assert happy.recall == pytest.approx(21 / 23)
    assert round(happy.recall, 3) == 0.913
    # eq. 6.8: the true negatives as listed in the thesis.
    tn_thesis = sum([18, 2, 1, 1, 1, 1, 1, 1, 1, 4, 8, 17, 2, 7, 7, 1, 13, 1, 6, 4,
                     1, 2, 21, 1, 3, 1, 5, 7])
    assert tn_thesis == 138
    assert happy.true_negatives == tn_thesis
    assert happy.specificity == 1.0
    # eq. 6.9
    assert happy.false_positive_rate == 0.0
    assert (happy.true_positives, happy.false_positives, happy.false_negatives) == (21, 0, 2)
    assert happy.support == 23
    # eq. 6.5: (21 + 138) / 161
    assert happy.accuracy == pytest.approx(159 / 161)


def test_fearful_by_hand(fig66):
    # Column "fearful" (recognised as fearful), top to bottom: 0, 4, 8, 17, 2, 0, 7.
    tp = 17
    fp = 0 + 4 + 8 + 2 + 0 + 7  # = 21
    # Row "fearful": 0 2 1 17 1 1 1 -> 23 fearful images, 6 missed.
    fn = 0 + 2 + 1 + 1 + 1 + 1  # = 6
    total = 7 * 23  # every emotion is tested 23 times
    tn = total - tp - fp - fn  # = 117
    assert (fp, fn, tn) == (21, 6, 117)

    fearful = fig66.per_class["fearful"]
    assert fearful.true_positives == tp
    assert fearful.false_positives == fp
    assert fearful.false_negatives == fn
    assert fearful.true_negatives == tn
    assert fearful.support == 23
    assert fearful.precision == pytest.approx(17 / 38)  # eq. 6.1
    assert fearful.recall == pytest.approx(17 / 23)  # eq. 6.2
    assert fearful.specificity == pytest.approx(117 / 138)  # eq. 6.3
    assert fearful.false_positive_rate == pytest.approx(21 / 138)  # eq. 6.4
    assert fearful.false_positive_rate == pytest.approx(1 - fearful.specificity)
    assert fearful.accuracy == pytest.approx((17 + 117) / 161)  # eq. 6.5


def test_sad_by_hand(fig66):
    # Column "sad": 0, 1, 1, 1, 1, 0, 1 -> tp 1, fp 4; row "sad": 1 of 23 correct.
    sad = fig66.per_class["sad"]
    assert (sad.true_positives, sad.false_positives, sad.false_negatives) == (1, 4, 22)
    assert sad.true_negatives == 161 - 1 - 4 - 22
    assert sad.precision == pytest.approx(1 / 5)
    assert sad.recall == pytest.approx(1 / 23)


def test_overall_accuracy_eq_6_10(fig66):
    diagonal = 21 + 18 + 1 + 17 + 13 + 21 + 7
    assert diagonal == 98
    assert fig66.n_images == 161
    assert fig66.n_failed == 0
    assert fig66.n_correct == 98
    assert fig66.accuracy == pytest.approx(98 / 161)
    assert f"{100 * fig66.accuracy:.2f}" == "60.87"


def test_matrix_has_empty_failed_column(fig66):
    assert fig66.matrix.shape == (7, 8)
    assert fig66.matrix.dtype == np.int64
    np.testing.assert_array_equal(fig66.matrix[:, :7], FIGURE_6_6)
    assert not fig66.matrix[:, 7].any()
    assert fig66.classes == EMOTIONS
    assert fig66.columns == (*EMOTIONS, FAILED)
    assert list(fig66.per_class) == list(EMOTIONS)
    assert all(isinstance(m, ClassMetrics) for m in fig66.per_class.values())


def test_results_are_immutable(fig66):
    with pytest.raises(ValueError):
        fig66.matrix[0, 0] = 5
    with pytest.raises(AttributeError):
        fig66.accuracy = 1.0
    with pytest.raises(AttributeError):
        fig66.per_class["happy"].precision = 0.5


def test_roc_points(fig66):
    points = fig66.roc_points()
    assert list(points) == list(EMOTIONS)
    assert points["happy"] == (0.0, pytest.approx(21 / 23))
    assert points["fearful"] == (pytest.approx(21 / 138), pytest.approx(17 / 23))


# --------------------------------------------------------------------------- #
# Label lists, failed images
# --------------------------------------------------------------------------- #


def test_matrix_from_labels_matches_figure(fig66):
    true, predicted = expand(FIGURE_6_6)
    assert len(true) == 161
    matrix = confusion_matrix(true, predicted)
    assert matrix.shape == (7, 8)
    np.testing.assert_array_equal(matrix[:, :7], FIGURE_6_6)
    assert matrix[:, 7].sum() == 0

    ev = evaluate(true, predicted)
    np.testing.assert_array_equal(ev.matrix, fig66.matrix)
    assert ev.accuracy == fig66.accuracy
    assert ev.per_class == fig66.per_class


def test_label_order_does_not_matter():
    true, predicted = expand(FIGURE_6_6)
    order = np.random.default_rng(0).permutation(len(true))
    shuffled = confusion_matrix([true[i] for i in order], [predicted[i] for i in order])
    np.testing.assert_array_equal(shuffled[:, :7], FIGURE_6_6)


def test_numpy_label_arrays_accepted():
    true, predicted = expand(FIGURE_6_6)
    matrix = confusion_matrix(np.array(true), np.array(predicted))
    np.testing.assert_array_equal(matrix[:, :7], FIGURE_6_6)


def test_failed_predictions_counted_and_lower_accuracy(fig66):
    true, predicted = expand(FIGURE_6_6)
    # The pipeline fails on three happy images that were recognised correctly
    # and on one neutral image recognised as fearful.
    happy_hits = [k for k, (t, p) in enumerate(zip(true, predicted)) if t == p == "happy"][:3]
    neutral_miss = next(k for k, (t, p) in enumerate(zip(true, predicted))
                        if (t, p) == ("neutral", "fearful"))
    for k in (*happy_hits, neutral_miss):
        predicted[k] = FAILED

    ev = evaluate(true, predicted)
    assert ev.n_failed == 4
    assert ev.n_images == 161  # failed images are not dropped
    assert ev.matrix[0, 7] == 3 and ev.matrix[6, 7] == 1
    assert ev.matrix[0, 0] == 18 and ev.matrix[6, 3] == 6
    assert ev.n_correct == 95
    assert ev.accuracy == pytest.approx(95 / 161)  # denominator includes failed
    assert ev.accuracy < fig66.accuracy

    happy = ev.per_class["happy"]
    assert happy.recall == pytest.approx(18 / 23)  # failed = false negatives
    assert happy.false_negatives == 5
    assert happy.precision == 1.0
    assert happy.support == 23
    # A failed image is never a false positive: fearful loses one fp.
    assert ev.per_class["fearful"].false_positives == 20
    # The failed neutral image is a true negative of every other class.
    assert ev.per_class["fearful"].true_negatives == 118


def test_metrics_from_matrix_with_failed_column():
    with_failed = np.hstack([FIGURE_6_6, np.zeros((7, 1), dtype=int)])
    with_failed[2, 7] = 5
    ev = metrics_from_matrix(with_failed)
    assert ev.n_failed == 5
    assert ev.n_images == 166
    assert ev.accuracy == pytest.approx(98 / 166)
    assert ev.per_class["sad"].support == 28
    assert ev.per_class["sad"].recall == pytest.approx(1 / 28)

    true, predicted = expand(with_failed)
    np.testing.assert_array_equal(evaluate(true, predicted).matrix, ev.matrix)


def test_metrics_from_float_matrix_and_custom_classes():
    ev = metrics_from_matrix([[3.0, 1.0], [0.0, 2.0]], classes=("a", "b"))
    assert ev.matrix.dtype == np.int64
    assert ev.per_class["a"].precision == 1.0
    assert ev.per_class["b"].precision == pytest.approx(2 / 3)
    assert ev.accuracy == pytest.approx(5 / 6)


def test_zero_denominators_are_zero():
    # "sad" has no test images and is never predicted.
    matrix = FIGURE_6_6.copy()
    matrix[2, :] = 0
    matrix[:, 2] = 0
    sad = metrics_from_matrix(matrix).per_class["sad"]
    assert sad.support == 0 and sad.true_positives == 0 and sad.false_positives == 0
    assert sad.precision == 0.0
    assert sad.recall == 0.0
    assert sad.specificity == 1.0 and sad.false_positive_rate == 0.0


def test_single_class_and_empty_evaluations():
    only = metrics_from_matrix([[4]], classes=("happy",))
    happy = only.per_class["happy"]
    assert happy.true_negatives == 0 and happy.false_positives == 0
    assert happy.specificity == 1.0 and happy.false_positive_rate == 0.0
    assert only.accuracy == 1.0

    empty = evaluate([], [])
    assert empty.n_images == 0
    assert empty.accuracy == 0.0
    assert all(m.accuracy == 0.0 and m.precision == 0.0 for m in empty.per_class.values())


# --------------------------------------------------------------------------- #
# Errors
# --------------------------------------------------------------------------- #


def test_unknown_true_label_raises():
    with pytest.raises(ValueError, match="true labels.*'happiness'"):
        confusion_matrix(["happy", "happiness"], ["happy", "happy"])


def test_failed_is_not_a_true_label():
    with pytest.raises(ValueError, match="true labels"):
        confusion_matrix([FAILED], ["happy"])


def test_unknown_predicted_label_raises():
    with pytest.raises(ValueError, match="predicted labels.*'bored'"):
        evaluate(["happy", "sad"], ["happy", "bored"])


def test_length_mismatch_raises():
    with pytest.raises(ValueError, match="2 true labels but 1 predicted"):
        confusion_matrix(["happy", "sad"], ["happy"])


def test_bad_classes_raise():
    with pytest.raises(ValueError, match="reserved"):
        confusion_matrix(["a"], ["a"], classes=("a", FAILED))
    with pytest.raises(ValueError, match="duplicates"):
        confusion_matrix(["a"], ["a"], classes=("a", "a"))
    with pytest.raises(ValueError, match="empty"):
        metrics_from_matrix(np.zeros((0, 0)), classes=())


@pytest.mark.parametrize(
    "matrix",
    [
        np.zeros((7, 6)),
        np.zeros((6, 7)),
        np.zeros((7, 9)),
        np.zeros(7),
        -FIGURE_6_6,
        FIGURE_6_6 + 0.5,
        np.full((7, 7), np.nan),
        np.full((7, 7), "x"),
    ],
)
def test_bad_matrices_raise(matrix):
    with pytest.raises(ValueError):
        metrics_from_matrix(matrix)


# --------------------------------------------------------------------------- #
# Output
# --------------------------------------------------------------------------- #


def test_to_dict_is_json_serialisable(fig66):
    data = json.loads(json.dumps(fig66.to_dict()))
    assert data["classes"] == list(EMOTIONS)
    assert data["columns"] == [*EMOTIONS, FAILED]
    assert [row[:7] for row in data["matrix"]] == FIGURE_6_6.tolist()
    assert data["accuracy"] == pytest.approx(98 / 161)
    assert (data["n_images"], data["n_correct"], data["n_failed"]) == (161, 98, 0)
    assert data["per_class"]["happy"]["recall"] == pytest.approx(21 / 23)
    assert data["per_class"]["fearful"]["false_positives"] == 21
    # Round trip through the matrix.
    again = metrics_from_matrix(data["matrix"], data["classes"])
    assert again.per_class == fig66.per_class


def test_format_report(fig66):
    text = format_report(fig66, title="distances, partition 5")
    assert text.startswith("distances, partition 5\n")
    assert "accuracy 60.87% (98/161 images, 0 failed)" in text
    lines = text.splitlines()
    header = next(line for line in lines if line.split()[:2] == ["happy", "surprised"])
    assert header.split() == list(EMOTIONS)  # no "failed" column without failures
    happy_row = next(line for line in lines if line.split()[:1] == ["happy"]
                     and line.split()[1:2] == ["21"])
    assert happy_row.split()[1:] == ["21", "0", "0", "0", "0", "2", "0"]
    assert "precision" in text and "recall" in text and "specificity" in text
    assert "FPR" in text
    assert "0.913" in text  # recall of happy, eq. 6.7


def test_format_report_shows_failed_column():
    true, predicted = expand(FIGURE_6_6)
    predicted[0] = FAILED  # a happy image recognised as happy now fails
    text = format_report(evaluate(true, predicted))
    header = next(line for line in text.splitlines() if line.split()[:1] == ["happy"])
    assert header.split() == [*EMOTIONS, FAILED]
    assert "accuracy 60.25% (97/161 images, 1 failed)" in text


def test_plot_confusion_matrix_writes_png(fig66, tmp_path):
    target = tmp_path / "confusion.png"
    result = plot_confusion_matrix(fig66, target, title="Figure 6.6")
    assert Path(result) == target
    data = target.read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > 1000
    assert [p.name for p in tmp_path.iterdir()] == ["confusion.png"]  # no temp files left


def test_plot_confusion_matrix_with_failed_overwrites(tmp_path):
    true, predicted = expand(FIGURE_6_6)
    predicted[:2] = [FAILED, FAILED]
    target = tmp_path / "sub" / "confusion.png"
    plot_confusion_matrix(metrics_from_matrix(FIGURE_6_6), target)
    first = target.read_bytes()
    plot_confusion_matrix(evaluate(true, predicted), target)
    second = target.read_bytes()
    assert second.startswith(PNG_MAGIC) and second != first
    assert [p.name for p in target.parent.iterdir()] == ["confusion.png"]


def test_plot_roc_writes_png(fig66, tmp_path):
    # Figure 6.7 (angle parameters, same partition) as the second evaluation.
    figure_6_7 = np.array(
        [
            [23, 0, 0, 0, 0, 0, 0],
            [0, 4, 5, 0, 2, 0, 12],
            [3, 0, 11, 1, 4, 1, 3],
            [2, 1, 8, 1, 5, 2, 4],
            [2, 0, 2, 3, 12, 1, 3],
            [5, 0, 0, 0, 1, 16, 1],
            [0, 0, 6, 5, 8, 1, 3],
        ]
    )
    angles = metrics_from_matrix(figure_6_7)
    target = tmp_path / "roc.png"
    plot_roc({"distances": fig66, "angles": angles}, target, title="Figure 6.12")
    data = target.read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > 1000
    assert [p.name for p in tmp_path.iterdir()] == ["roc.png"]


def test_plot_roc_needs_an_evaluation(tmp_path):
    with pytest.raises(ValueError):
        plot_roc({}, tmp_path / "roc.png")
    assert not (tmp_path / "roc.png").exists()


def test_import_does_not_load_matplotlib():
    code = "import sys, emrec.evaluation; print('matplotlib' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "False"
