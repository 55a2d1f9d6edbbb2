"""Evaluation of recognition results: confusion matrix, per-class metrics, ROC, accuracy.

Implements Sections "Confusion Matrix", "Receiver Operating Characteristics
Graph" and "Accuracy" of chapter 6 of the thesis (equations 6.1-6.10,
Figures 6.6-6.12), which follow Fawcett [Faw06].

Everything here is a pure function of the true and recognised labels (or of a
confusion matrix, or of the probabilities of the answers: :func:`calibration`,
beyond the thesis); only the ``plot_*`` functions touch the file system.

Images on which the pipeline failed (no face found, no feature points, ...)
are given the predicted label :data:`FAILED`. They are never dropped: they get
their own last column in the confusion matrix, count as false negatives of
their true class, and count in the denominator of the overall accuracy
(equation 6.10: "divided by the number of all testing images").

Matrices of several partitions can be pooled (Figures 6.10-6.12, "over all
partitions evaluated") by adding them: ``metrics_from_matrix(a.matrix + b.matrix)``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from emrec.atomic import write_atomically
from emrec.facs import EMOTIONS

__all__ = [
    "FAILED",
    "ClassMetrics",
    "Evaluation",
    "confusion_matrix",
    "evaluate",
    "metrics_from_matrix",
    "format_report",
    "plot_confusion_matrix",
    "plot_roc",
]

#: Predicted label of an image on which the pipeline failed (no face, etc.).
#: Such images count as errors, never dropped.
FAILED = "failed"


# --------------------------------------------------------------------------- #
# Data
# --------------------------------------------------------------------------- #


@dataclass(frozen=True)
class ClassMetrics:
    """Metrics of one class, computed one-vs-rest on the confusion matrix.

    For class ``c``: ``tp`` is the diagonal entry, ``fn`` the rest of row ``c``
    (including images of class ``c`` on which the pipeline failed), ``fp`` the
    rest of column ``c`` and ``tn`` every other image (images of other classes
    not recognised as ``c``, failed ones included).

    Attributes
    ----------
    precision : float
        ``tp / (tp + fp)`` (equation 6.1). Defined as 0.0 when the class was
        never predicted (``tp + fp == 0``).
    recall : float
        True positive rate, ``tp / total positives`` (equation 6.2). Defined as
        0.0 when the class has no test images (``support == 0``).
    specificity : float
        ``tn / (tn + fp)`` (equation 6.3). When there are no negative images
        (``tn + fp == 0``) the false positive rate is defined as 0.0, so the
        specificity is 1.0 (equation 6.4 still holds).
    false_positive_rate : float
        ``1 - specificity`` (equation 6.4), i.e. ``fp / (tn + fp)``.
    accuracy : float
        ``(tp + tn) / (total positives + total negatives)`` (equation 6.5), the
        denominator being all images tested. Defined as 0.0 for no images.
    true_positives, false_positives, true_negatives, false_negatives : int
        The four counts the rates are computed from.
    support : int
        Total positives: images whose true class is this class (row sum).
    """

    precision: float
    recall: float
    specificity: float
    false_positive_rate: float
    accuracy: float
    true_positives: int
    false_positives: int
    true_negatives: int
    false_negatives: int
    support: int

    def to_dict(self) -> dict:
        """The metrics as a JSON-serialisable dict of floats and ints."""
        return {
            "precision": self.precision,
            "recall": self.recall,
            "specificity": self.specificity,
            "false_positive_rate": self.false_positive_rate,
            "accuracy": self.accuracy,
            "true_positives": self.true_positives,
            "false_positives": self.false_positives,
            "true_negatives": self.true_negatives,
            "false_negatives": self.false_negatives,
            "support": self.support,
        }


# eq=False: the generated __eq__ would compare numpy arrays inside a tuple,
# which raises; identity comparison is what a result object needs.
@dataclass(frozen=True, eq=False)
class Evaluation:
    """The evaluation of one test run (one partition, one parameter type).

    Attributes
    ----------
    classes : tuple of str
        Class names, in row / column order.
    matrix : numpy.ndarray
        Read-only int64 array of shape ``(n_classes, n_classes + 1)``: rows
        are true classes, columns recognised classes, the last column counts
        :data:`FAILED` predictions.
    per_class : dict of str to ClassMetrics
        Equations 6.1-6.5 for every class.
    accuracy : float
        Overall accuracy, equation 6.10: the sum of the major diagonal divided
        by the number of all images tested, failed ones included (0.0 for no
        images).
    n_images : int
        Number of images tested (sum of the matrix, failed included).
    n_failed : int
        Number of images on which the pipeline failed (last column).
    """

    classes: tuple[str, ...]
    matrix: np.ndarray
    per_class: dict[str, ClassMetrics]
    accuracy: float
    n_images: int
    n_failed: int

    @property
    def n_correct(self) -> int:
        """Images recognised correctly: the sum of the major diagonal."""
        return int(np.trace(self.matrix[:, : len(self.classes)]))

    @property
    def columns(self) -> tuple[str, ...]:
        """Column names of :attr:`matrix`: the classes, then :data:`FAILED`."""
        return (*self.classes, FAILED)

    def roc_points(self) -> dict[str, tuple[float, float]]:
        """One ROC point per class (Figures 6.8-6.12).

        Returns
        -------
        dict of str to (float, float)
            ``{class: (false positive rate, true positive rate)}``: x is the
            false positive rate (equation 6.4), y the recall (equation 6.2).
        """
        return {
            name: (m.false_positive_rate, m.recall) for name, m in self.per_class.items()
        }

    def to_dict(self) -> dict:
        """The evaluation as JSON-serialisable data (lists, floats, ints, str).

        Returns
        -------
        dict
            Keys ``classes``, ``columns`` (classes then ``"failed"``),
            ``matrix`` (list of rows of ints, last entry of each row the failed
            count), ``per_class`` (class to :meth:`ClassMetrics.to_dict`),
            ``accuracy``, ``n_images``, ``n_correct``, ``n_failed``.
        """
        return {
            "classes": list(self.classes),
            "columns": list(self.columns),
            "matrix": [[int(v) for v in row] for row in self.matrix],
            "per_class": {name: m.to_dict() for name, m in self.per_class.items()},
            "accuracy": float(self.accuracy),
            "n_images": int(self.n_images),
            "n_correct": self.n_correct,
            "n_failed": int(self.n_failed),
        }


# --------------------------------------------------------------------------- #
# Computation
# --------------------------------------------------------------------------- #


def _check_classes(classes: Sequence[str]) -> tuple[str, ...]:
    classes = tuple(classes)
    if not classes:
        raise ValueError("classes must not be empty")
    if len(set(classes)) != len(classes):
        raise ValueError(f"classes contain duplicates: {classes!r}")
    if FAILED in classes:
        raise ValueError(f"{FAILED!r} is reserved for failed images and can't be a class")
    return classes


def _ratio(numerator: int, denominator: int) -> float:
    # Undefined ratios (0/0) are 0.0, see the ClassMetrics docstring.
    return float(numerator) / float(denominator) if denominator else 0.0


def _unknown(labels: Sequence, allowed: set) -> list:
    seen: list = []
    for label in labels:
        if label not in allowed and label not in seen:
            seen.append(label)
    return seen


def confusion_matrix(
    true_labels: Sequence[str],
    predicted_labels: Sequence[str],
    classes: Sequence[str] = EMOTIONS,
) -> np.ndarray:
    """Count true versus recognised classes (Figure 6.6).

    Parameters
    ----------
    true_labels : sequence of str
        True class of every test image; each must be in `classes`.
    predicted_labels : sequence of str
        Recognised class of every test image, in the same order; each must be
        in `classes` or be :data:`FAILED`.
    classes : sequence of str, optional
        Class names in row / column order, default :data:`emrec.facs.EMOTIONS`.

    Returns
    -------
    numpy.ndarray
        int64 array of shape ``(n_classes, n_classes + 1)``. Entry ``[i, j]``
        counts images of true class ``classes[i]`` recognised as
        ``classes[j]``; the last column counts images of true class
        ``classes[i]`` on which the pipeline failed.

    Raises
    ------
    ValueError
        If the two sequences differ in length, a true label is not a class, or
        a predicted label is neither a class nor :data:`FAILED`.
    """
    classes = _check_classes(classes)
    true_labels = list(true_labels)
    predicted_labels = list(predicted_labels)
    if len(true_labels) != len(predicted_labels):
        raise ValueError(
            f"got {len(true_labels)} true labels but {len(predicted_labels)} predicted labels"
        )
    row_of = {name: i for i, name in enumerate(classes)}
    col_of = {**row_of, FAILED: len(classes)}

    bad_true = _unknown(true_labels, set(row_of))
    if bad_true:
        raise ValueError(
            f"true labels not among the classes: {bad_true!r}; classes are {list(classes)!r}"
        )
    bad_pred = _unknown(predicted_labels, set(col_of))
    if bad_pred:
        raise ValueError(
            f"predicted labels neither a class nor {FAILED!r}: {bad_pred!r}; "
            f"classes are {list(classes)!r}"
        )

    matrix = np.zeros((len(classes), len(classes) + 1), dtype=np.int64)
    if true_labels:
        rows = np.fromiter((row_of[t] for t in true_labels), dtype=np.intp, count=len(true_labels))
        cols = np.fromiter(
            (col_of[p] for p in predicted_labels), dtype=np.intp, count=len(predicted_labels)
        )
        np.add.at(matrix, (rows, cols), 1)
    return matrix


def _class_metrics(matrix: np.ndarray, i: int) -> ClassMetrics:
    # One-vs-rest counts of class i on the (n, n + 1) matrix [Faw06].
    total = int(matrix.sum())
    tp = int(matrix[i, i])
    support = int(matrix[i].sum())  # total positives, incl. failed (denominator of 6.2)
    fn = support - tp
    fp = int(matrix[:, i].sum()) - tp  # the failed column is never a positive prediction
    tn = total - tp - fn - fp
    precision = _ratio(tp, tp + fp)  # eq. 6.1
    recall = _ratio(tp, support)  # eq. 6.2
    if tn + fp:
        specificity = tn / (tn + fp)  # eq. 6.3
        # eq. 6.4, 1 - specificity, computed as fp / (tn + fp) to avoid rounding.
        false_positive_rate = fp / (tn + fp)
    else:
        # No negative images: no false positive possible, fpr 0.0, specificity 1.0.
        specificity, false_positive_rate = 1.0, 0.0
    accuracy = _ratio(tp + tn, total)  # eq. 6.5
    return ClassMetrics(
        precision=precision,
        recall=recall,
        specificity=specificity,
        false_positive_rate=false_positive_rate,
        accuracy=accuracy,
        true_positives=tp,
        false_positives=fp,
        true_negatives=tn,
        false_negatives=fn,
        support=support,
    )


def metrics_from_matrix(matrix, classes: Sequence[str] = EMOTIONS) -> Evaluation:
    """Compute every metric of chapter 6 from a confusion matrix.

    Parameters
    ----------
    matrix : array_like
        Non-negative integer counts, rows true classes, columns recognised
        classes, of shape ``(n, n)`` (no failed images) or ``(n, n + 1)``
        (last column: failed images), ``n = len(classes)``. Whole-number
        floats (e.g. read back from JSON) are accepted.
    classes : sequence of str, optional
        Class names in row / column order, default :data:`emrec.facs.EMOTIONS`.

    Returns
    -------
    Evaluation
        Its matrix always has the failed column (zeros if none was given).

    Raises
    ------
    ValueError
        On a wrong shape, negative or non-integer counts.
    """
    classes = _check_classes(classes)
    n = len(classes)
    raw = np.asarray(matrix)
    if raw.ndim != 2 or raw.shape[0] != n or raw.shape[1] not in (n, n + 1):
        raise ValueError(
            f"confusion matrix must have shape ({n}, {n}) or ({n}, {n + 1}) "
            f"for {n} classes, got {raw.shape}"
        )
    if raw.size and not np.issubdtype(raw.dtype, np.number):
        raise ValueError(f"confusion matrix must hold numbers, got dtype {raw.dtype}")
    if raw.size and not np.all(np.isfinite(raw)):
        raise ValueError("confusion matrix holds non-finite values")
    if np.any(raw < 0):
        raise ValueError("confusion matrix holds negative counts")
    if np.any(raw != np.round(raw)):
        raise ValueError("confusion matrix holds non-integer counts")

    full = np.zeros((n, n + 1), dtype=np.int64)
    full[:, : raw.shape[1]] = raw.astype(np.int64)
    full.flags.writeable = False

    n_images = int(full.sum())
    correct = int(np.trace(full[:, :n]))
    per_class = {name: _class_metrics(full, i) for i, name in enumerate(classes)}
    return Evaluation(
        classes=classes,
        matrix=full,
        per_class=per_class,
        # eq. 6.10: true positives (major diagonal) / number of all images tested,
        # failed images included in the denominator.
        accuracy=_ratio(correct, n_images),
        n_images=n_images,
        n_failed=int(full[:, n].sum()),
    )


def evaluate(
    true_labels: Sequence[str],
    predicted_labels: Sequence[str],
    classes: Sequence[str] = EMOTIONS,
) -> Evaluation:
    """Evaluate recognised against true labels.

    Parameters
    ----------
    true_labels, predicted_labels, classes
        As for :func:`confusion_matrix`; a predicted label :data:`FAILED`
        marks an image on which the pipeline failed.

    Returns
    -------
    Evaluation

    Raises
    ------
    ValueError
        As for :func:`confusion_matrix`.
    """
    return metrics_from_matrix(confusion_matrix(true_labels, predicted_labels, classes), classes)


# --------------------------------------------------------------------------- #
# Report
# --------------------------------------------------------------------------- #


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    # First column left-aligned, others right-aligned, two spaces between.
    widths = [max(len(r[j]) for r in (header, *rows)) for j in range(len(header))]
    lines = []
    for r in (header, *rows):
        cells = [r[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(r[1:], widths[1:])]
        lines.append("  ".join(cells).rstrip())
    return lines


def format_report(evaluation: Evaluation, title: str = "") -> str:
    """Plain-text report of an evaluation.

    Parameters
    ----------
    evaluation : Evaluation
    title : str, optional
        First line of the report, if given.

    Returns
    -------
    str
        The confusion matrix with class names as row and column headers (as in
        Figure 6.6; a ``failed`` column only if any image failed), a table of
        precision, recall, specificity, false positive rate and accuracy per
        class (equations 6.1-6.5), and the overall accuracy (equation 6.10),
        e.g. ``accuracy 60.87% (98/161 images, 0 failed)``.
    """
    ev = evaluation
    n = len(ev.classes)
    show_failed = ev.n_failed > 0
    columns = list(ev.columns if show_failed else ev.classes)
    lines: list[str] = []
    if title:
        lines += [title, ""]

    lines.append("confusion matrix (rows: true class, columns: recognised class)")
    rows = [
        [name, *(str(int(v)) for v in ev.matrix[i, : n + 1 if show_failed else n])]
        for i, name in enumerate(ev.classes)
    ]
    lines += _table(["", *columns], rows)
    lines.append("")

    header = ["class", "precision", "recall", "specificity", "FPR", "accuracy", "support"]
    rows = [
        [
            name,
            f"{m.precision:.3f}",
            f"{m.recall:.3f}",
            f"{m.specificity:.3f}",
            f"{m.false_positive_rate:.3f}",
            f"{m.accuracy:.3f}",
            str(m.support),
        ]
        for name, m in ev.per_class.items()
    ]
    lines += _table(header, rows)
    lines.append("")
    lines.append(
        f"accuracy {100.0 * ev.accuracy:.2f}% "
        f"({ev.n_correct}/{ev.n_images} images, {ev.n_failed} failed)"
    )
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- #
# Confidence (beyond the thesis: the probabilities of emrec.confidence)
# --------------------------------------------------------------------------- #

#: Equal-width bins of the answer's probability for the calibration error and the reliability diagram.
CONFIDENCE_BINS = 10


@dataclass(frozen=True)
class Calibration:
    """How well the probability of each answer matches how often such answers are right.

    n : faces with probabilities (faces where a step failed have none and aren't counted);
    accuracy : share of them whose answer (the most probable emotion) is right;
    mean_confidence : mean probability of the answer;
    log_loss : mean -ln(probability of the true emotion), clipped at 1e-15;
    ece : expected calibration error: the mean over the faces of |accuracy - confidence| of their
        bin of the answer's probability (CONFIDENCE_BINS equal bins; 0: perfectly calibrated);
    bins : per bin {"low", "high", "n", "confidence", "accuracy"} (the reliability diagram).
    """

    n: int
    accuracy: float
    mean_confidence: float
    log_loss: float
    ece: float
    bins: tuple[dict, ...]

    def to_dict(self) -> dict:
        return {"n": self.n, "accuracy": self.accuracy, "mean_confidence": self.mean_confidence,
                "log_loss": self.log_loss, "ece": self.ece, "bins": list(self.bins)}

    def coverage(self, threshold: float) -> tuple[float, float]:
        """(share of the faces whose answer's probability is at least `threshold`, their accuracy),
        from the bins: exact where threshold is a bin edge."""
        kept = [b for b in self.bins if b["low"] >= threshold - 1e-9 and b["n"]]
        n = sum(b["n"] for b in kept)
        hits = sum(b["accuracy"] * b["n"] for b in kept)
        return (n / self.n if self.n else 0.0), (hits / n if n else float("nan"))


def calibration(truth: Sequence[str], probabilities: Sequence[Mapping[str, float] | None],
                n_bins: int = CONFIDENCE_BINS) -> Calibration:
    """The Calibration of per-face probabilities ({class: probability}, None where a step
    failed) against the true classes (emotions, or AU codes)."""
    if len(truth) != len(probabilities):
        raise ValueError(f"{len(truth)} true labels but {len(probabilities)} probability sets")
    pairs = [(t, p) for t, p in zip(truth, probabilities) if p]
    if not pairs:
        raise ValueError("no face has probabilities")
    confidence = np.array([max(p.values()) for _, p in pairs])
    hit = np.array([max(p, key=p.get) == t for t, p in pairs], dtype=np.float64)
    true_p = np.array([p.get(t, 0.0) for t, p in pairs])
    edges = np.linspace(0.0, 1.0, n_bins + 1)
    which = np.clip(np.digitize(confidence, edges[1:-1], right=False), 0, n_bins - 1)
    bins, ece = [], 0.0
    for b in range(n_bins):
        m = which == b
        row = {"low": round(float(edges[b]), 4), "high": round(float(edges[b + 1]), 4), "n": int(m.sum()),
               "confidence": float(confidence[m].mean()) if m.any() else None,
               "accuracy": float(hit[m].mean()) if m.any() else None}
        if m.any():
            ece += m.mean() * abs(row["accuracy"] - row["confidence"])
        bins.append(row)
    return Calibration(len(pairs), float(hit.mean()), float(confidence.mean()),
                       float(-np.log(np.clip(true_p, 1e-15, 1.0)).mean()), float(ece), tuple(bins))


# --------------------------------------------------------------------------- #
# Plots
# --------------------------------------------------------------------------- #


def pyplot():
    """matplotlib.pyplot on the Agg backend (it needs no display), imported on first use so that
    importing emrec stays fast."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path, dpi: int = 100) -> Path:
    """Write a figure atomically, in the format its file name's suffix names (PNG without one)."""
    fmt = Path(path).suffix[1:].lower() or "png"
    return write_atomically(path, lambda tmp: fig.savefig(tmp, format=fmt, dpi=dpi, bbox_inches="tight"))


def plot_confusion_matrix(evaluation: Evaluation, path, title: str = "") -> Path:
    """Draw the confusion matrix as an annotated heat map (Figure 6.6).

    Parameters
    ----------
    evaluation : Evaluation
    path : str or os.PathLike
        Image file to write; the format follows the suffix (PNG if none).
        Missing parent directories are created. Written atomically.
    title : str, optional

    Returns
    -------
    pathlib.Path
        `path`.
    """
    plt = pyplot()
    ev = evaluation
    n = len(ev.classes)
    show_failed = ev.n_failed > 0
    columns = list(ev.columns if show_failed else ev.classes)
    data = np.asarray(ev.matrix[:, : len(columns)])

    fig, ax = plt.subplots(figsize=(1.0 + 0.9 * len(columns), 1.0 + 0.8 * n))
    try:
        image = ax.imshow(data, cmap="Blues", vmin=0, vmax=max(int(data.max(initial=0)), 1))
        ax.set_xticks(range(len(columns)), columns, rotation=45, ha="right")
        ax.set_yticks(range(n), list(ev.classes))
        ax.set_xlabel("recognised class")
        ax.set_ylabel("true class")
        threshold = data.max(initial=0) / 2.0
        for i in range(data.shape[0]):
            for j in range(data.shape[1]):
                ax.text(
                    j, i, str(int(data[i, j])), ha="center", va="center",
                    color="white" if data[i, j] > threshold else "black",
                )
        fig.colorbar(image, ax=ax, fraction=0.046, pad=0.04)
        summary = f"accuracy {100.0 * ev.accuracy:.2f}% ({ev.n_correct}/{ev.n_images})"
        ax.set_title(f"{title}\n{summary}" if title else summary)
        return save_figure(fig, path)
    finally:
        plt.close(fig)


_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
_COLOURS = ("tab:blue", "tab:red", "tab:green", "tab:orange", "tab:purple", "tab:brown")


def plot_roc(evaluations: Mapping[str, Evaluation], path, title: str = "") -> Path:
    """Draw a ROC graph, one point per emotion and evaluation (Figures 6.8-6.12).

    Parameters
    ----------
    evaluations : mapping of str to Evaluation
        Named evaluations, e.g. ``{"distances": ev1, "angles": ev2}`` as in
        Figure 6.12; each gets its own marker and colour, each point is
        labelled with its class. A bare :class:`Evaluation` is accepted too.
    path : str or os.PathLike
        Image file to write; the format follows the suffix (PNG if none).
        Missing parent directories are created. Written atomically.
    title : str, optional

    Returns
    -------
    pathlib.Path
        `path`.

    Notes
    -----
    x is the false positive rate (equation 6.4), y the true positive rate
    (recall, equation 6.2). Points on the dashed diagonal ``y = x`` are no
    better than random guessing; ``(0, 1)`` is a perfect classifier.
    """
    if isinstance(evaluations, Evaluation):
        evaluations = {"": evaluations}
    if not evaluations:
        raise ValueError("plot_roc needs at least one evaluation")
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 6.0))
    try:
        ax.plot([0.0, 1.0], [0.0, 1.0], linestyle="--", color="grey", linewidth=1)
        for k, (name, ev) in enumerate(evaluations.items()):
            points = ev.roc_points()
            xs = [p[0] for p in points.values()]
            ys = [p[1] for p in points.values()]
            ax.scatter(
                xs, ys, marker=_MARKERS[k % len(_MARKERS)],
                color=_COLOURS[k % len(_COLOURS)], label=name or None, zorder=3,
            )
            for emotion, (x, y) in points.items():
                ax.annotate(emotion, (x, y), textcoords="offset points", xytext=(4, 4),
                            fontsize=8, color=_COLOURS[k % len(_COLOURS)])
        ax.set_xlim(-0.02, 1.02)
        ax.set_ylim(-0.02, 1.02)
        ax.set_aspect("equal")
        ax.set_xlabel("false positive rate")
        ax.set_ylabel("true positive rate (recall)")
        ax.grid(True, linewidth=0.5, alpha=0.5)
        if any(evaluations):
            ax.legend(loc="lower right")
        if title:
            ax.set_title(title)
        return save_figure(fig, path)
    finally:
        plt.close(fig)


def plot_reliability(calibrations: Mapping[str, Calibration], path, title: str = "") -> Path:
    """Draw a reliability diagram: per bin of the answer's probability, how often the answer was
    right, one line per named Calibration (e.g. a stage, or a stage before and after its
    temperature), the faces per bin below. On the dashed diagonal the probabilities mean what
    they say; under it the stage is overconfident. Written atomically, like the other plots."""
    if not calibrations:
        raise ValueError("plot_reliability needs at least one calibration")
    plt = pyplot()
    fig, (ax, counts) = plt.subplots(2, 1, figsize=(6.0, 7.0), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    try:
        ax.plot([0.0, 1.0], [0.0, 1.0], linestyle="--", color="grey", linewidth=1)
        width = 1.0 / (len(calibrations) + 1)
        for k, (name, c) in enumerate(calibrations.items()):
            used = [b for b in c.bins if b["n"]]
            colour = _COLOURS[k % len(_COLOURS)]
            ax.plot([b["confidence"] for b in used], [b["accuracy"] for b in used], marker=_MARKERS[k % len(_MARKERS)],
                    color=colour, label=f"{name} (ECE {c.ece:.3f}, n {c.n})" if name else f"ECE {c.ece:.3f}")
            step = c.bins[0]["high"] - c.bins[0]["low"]
            counts.bar([b["low"] + step * width * (k + 0.5) for b in c.bins], [b["n"] for b in c.bins],
                       width=step * width, align="edge", color=colour)
        ax.set_xlim(0.0, 1.0)
        ax.set_ylim(0.0, 1.0)
        ax.set_ylabel("share of answers right")
        ax.grid(True, linewidth=0.5, alpha=0.5)
        ax.legend(loc="upper left", fontsize=8)
        counts.set_xlabel("probability of the answer")
        counts.set_ylabel("faces")
        if title:
            ax.set_title(title)
        return save_figure(fig, path)
    finally:
        plt.close(fig)
