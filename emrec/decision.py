"""The trained classifiers' decision functions on numpy arrays: what recognising needs of a model.

A model's SVMs are trained with scikit-learn and kept in its file in skops format (emrec.model),
but importing scikit-learn and skops takes 3-4 s on a slow machine, ~90% of the time `emrec
recognize` takes for one image (docs/bench_startup.txt). So the model file keeps each one's
decision function as plain arrays too, and recognising computes it from them here:

- an RBF SVC (the thesis's three SVMs, section 5.2.3): LibSVM's one-vs-one decision values
  (svm_predict_values: per class pair, the pair's support vectors' coefficients times the RBF
  kernel, minus rho), turned into one-vs-rest scores as scikit-learn does (ovo_to_ovr) and into a
  label by LibSVM's votes;
- a StandardScaler followed by a linear classifier (the fusion and single stages, emrec.emotion;
  the regional AU stage, emrec.regional): (X - mean) / scale @ coef.T + intercept, as those two
  compute it, in the same order.

The values equal scikit-learn's to the last bits a sum in another order gives (~1e-15; the tests
compare them); the answers are the same.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import jsonarrays

#: Rows of X whose kernel values against every support vector are computed at a time (256 rows x
#: ~1,000 support vectors x 9 values: ~18 MB).
ROWS_AT_A_TIME = 256


@functools.lru_cache(maxsize=8)
def _pair_matrices(n_classes: int) -> tuple[np.ndarray, np.ndarray]:
    """(pairs, n_classes) one-hot matrices of each one-vs-one pair's first and second class, in
    LibSVM's pair order (0-1, 0-2, ..., 1-2, ...)."""
    pairs = [(i, j) for i in range(n_classes) for j in range(i + 1, n_classes)]
    first, second = np.zeros((len(pairs), n_classes)), np.zeros((len(pairs), n_classes))
    for k, (i, j) in enumerate(pairs):
        first[k, i] = second[k, j] = 1.0
    return first, second


def ovo_to_ovr(ovo: np.ndarray, n_classes: int) -> np.ndarray:
    """scikit-learn's one-vs-rest transform of one-vs-one values (sklearn.utils.multiclass.
    _ovr_decision_function with predictions = ovo < 0 and confidences = -ovo): per class its
    votes plus its summed confidence squashed into (-1/3, 1/3), so votes decide and confidence
    breaks ties."""
    first, second = _pair_matrices(n_classes)
    ovo = np.atleast_2d(ovo)
    votes = (ovo >= 0) @ first + (ovo < 0) @ second
    confidence = ovo @ first - ovo @ second
    return votes + confidence / (3 * (np.abs(confidence) + 1))


def _checked_rows(X: Any, width: int) -> np.ndarray:
    """X as a C-ordered float64 (n, width) matrix; ValueError where it is not one or not finite
    (scikit-learn's errors for such inputs are ValueErrors too)."""
    X = np.atleast_2d(np.asarray(X))
    if X.ndim != 2 or not np.issubdtype(X.dtype, np.number):
        raise ValueError(f"expected a numeric (n, {width}) matrix, got shape {X.shape} of {X.dtype}")
    if X.shape[1] != width:
        raise ValueError(f"X has {X.shape[1]} features, but the classifier was trained on {width}")
    X = np.ascontiguousarray(X, dtype=np.float64)
    if not np.isfinite(X).all():
        raise ValueError("X contains NaN or infinite values")
    return X


@dataclass(frozen=True, eq=False)
class RBFDecision:
    """An RBF SVC's decision function: LibSVM's model, as scikit-learn's SVC holds it."""

    classes: np.ndarray  # (n_classes,) in LibSVM's (sorted) order
    support_vectors: np.ndarray  # (n_sv, d), grouped by class in that order
    n_support: np.ndarray  # (n_classes,) support vectors per class
    dual_coef: np.ndarray  # (n_classes - 1, n_sv): LibSVM's sv_coef
    intercept: np.ndarray  # (n_pairs,): -rho, LibSVM's sign
    gamma: float

    @functools.cached_property
    def _pair_weights(self) -> np.ndarray:
        """(n_sv, n_pairs): the coefficient of each support vector in each pair's sum (LibSVM's
        svm_predict_values: class i's vectors by sv_coef[j - 1], class j's by sv_coef[i])."""
        n = len(self.classes)
        start = np.concatenate([[0], np.cumsum(self.n_support)])
        weights = np.zeros((len(self.support_vectors), n * (n - 1) // 2))
        p = 0
        for i in range(n):
            for j in range(i + 1, n):
                weights[start[i]:start[i + 1], p] = self.dual_coef[j - 1, start[i]:start[i + 1]]
                weights[start[j]:start[j + 1], p] = self.dual_coef[i, start[j]:start[j + 1]]
                p += 1
        return weights

    def ovo(self, X: Any) -> np.ndarray:
        """(n, n_pairs) one-vs-one decision values: > 0 votes for the pair's first class."""
        X = _checked_rows(X, self.support_vectors.shape[1])
        out = np.empty((len(X), len(self.intercept)))
        for start in range(0, len(X), ROWS_AT_A_TIME):
            d = X[start:start + ROWS_AT_A_TIME, None, :] - self.support_vectors[None, :, :]
            kernel = np.exp(-self.gamma * np.einsum("ijk,ijk->ij", d, d))
            out[start:start + ROWS_AT_A_TIME] = kernel @ self._pair_weights + self.intercept
        return out

    def scores(self, X: Any) -> np.ndarray:
        """(n, n_classes) one-vs-rest scores (scikit-learn's decision_function_shape="ovr")."""
        return ovo_to_ovr(self.ovo(X), len(self.classes))

    def predict(self, X: Any) -> np.ndarray:
        """LibSVM's label: the most one-vs-one votes (a pair's first class where its value is > 0),
        ties to the lower class index."""
        first, second = _pair_matrices(len(self.classes))
        ovo = self.ovo(X)
        votes = (ovo > 0) @ first + (ovo <= 0) @ second
        return self.classes[np.argmax(votes, axis=1)]


@dataclass(frozen=True, eq=False)
class LinearDecision:
    """A StandardScaler (mean and scale, either may be absent) followed by a linear classifier."""

    classes: np.ndarray  # (n_classes,)
    mean: np.ndarray | None  # (d,)
    scale: np.ndarray | None  # (d,)
    coef: np.ndarray  # (n_classes, d), or (1, d) for two classes: the second class's side
    intercept: np.ndarray  # (n_classes,) or (1,)

    def raw(self, X: Any) -> np.ndarray:
        """The classifier's decision_function: (n, n_classes), or (n,) for two classes."""
        X = _checked_rows(X, self.coef.shape[1])
        # New arrays, not in place: the caller's rows stay as given (the same operations as
        # StandardScaler's in-place ones, so the same values).
        if self.mean is not None:
            X = X - self.mean
        if self.scale is not None:
            X = X / self.scale
        scores = X @ self.coef.T + self.intercept
        return scores.reshape(-1) if scores.shape[1] == 1 else scores

    def scores(self, X: Any) -> np.ndarray:
        """(n, n_classes) scores, higher = more likely; for two classes (0, the decision value),
        so that a softmax of them is the logistic regression's own probability."""
        s = self.raw(X)
        return np.column_stack([np.zeros_like(s), s]) if s.ndim == 1 else s

    def predict(self, X: Any) -> np.ndarray:
        """scikit-learn's LinearClassifierMixin.predict: the highest score (two classes: > 0)."""
        s = self.raw(X)
        return self.classes[(s > 0).astype(int) if s.ndim == 1 else np.argmax(s, axis=1)]


Decision = RBFDecision | LinearDecision


def of_estimator(estimator: Any) -> Decision | None:
    """The decision function of a fitted scikit-learn estimator: an RBF SVC, or a Pipeline of a
    StandardScaler and a linear classifier; None for anything else (then scikit-learn computes it)."""
    from sklearn.linear_model._base import LinearClassifierMixin
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    if type(estimator) is SVC and estimator.kernel == "rbf" and not estimator._sparse:
        return RBFDecision(
            classes=estimator.classes_, support_vectors=np.ascontiguousarray(estimator.support_vectors_, np.float64),
            n_support=np.asarray(estimator._n_support, np.int64), dual_coef=np.asarray(estimator._dual_coef_, np.float64),
            intercept=np.asarray(estimator._intercept_, np.float64), gamma=float(estimator._gamma))
    steps = getattr(estimator, "steps", None) if isinstance(estimator, Pipeline) else None
    if steps and len(steps) == 2 and type(steps[0][1]) is StandardScaler and isinstance(steps[1][1], LinearClassifierMixin):
        scaler, clf = steps[0][1], steps[1][1]
        return LinearDecision(
            classes=clf.classes_, mean=None if scaler.mean_ is None or not scaler.with_mean else scaler.mean_,
            scale=None if scaler.scale_ is None or not scaler.with_std else scaler.scale_,
            coef=np.asarray(clf.coef_, np.float64), intercept=np.atleast_1d(np.asarray(clf.intercept_, np.float64)))
    return None


# The file form: JSON of the arrays (emrec.jsonarrays) and the classes, nothing that runs.
_RBF_ARRAYS = ("support_vectors", "n_support", "dual_coef", "intercept")
_LINEAR_ARRAYS = ("mean", "scale", "coef", "intercept")


def to_json(decision: Decision) -> dict:
    """The file form of a decision function."""
    classes = [c if isinstance(c, str) else int(c) for c in decision.classes.tolist()]
    if isinstance(decision, RBFDecision):
        return {"kind": "rbf", "classes": classes, "gamma": decision.gamma,
                **{k: jsonarrays.to_json(getattr(decision, k)) for k in _RBF_ARRAYS}}
    return {"kind": "linear", "classes": classes, **{k: jsonarrays.to_json(getattr(decision, k)) for k in _LINEAR_ARRAYS}}


def from_json(entry: Any) -> Decision:
    """A decision function from its file form; ValueError where the arrays don't fit together."""
    if not isinstance(entry, dict) or entry.get("kind") not in ("rbf", "linear"):
        raise ValueError("not a decision function entry")
    classes = entry.get("classes")
    if not isinstance(classes, list) or len(classes) < 2 or not all(isinstance(c, (str, int)) for c in classes):
        raise ValueError("its classes are not a list of two or more names or codes")
    classes = np.array(classes)
    n = len(classes)
    if entry["kind"] == "rbf":
        sv, n_support, dual, intercept = (jsonarrays.from_json(entry.get(k), k) for k in _RBF_ARRAYS)
        gamma = entry.get("gamma")
        if (any(a is None for a in (sv, n_support, dual, intercept)) or not isinstance(gamma, (int, float))
                or sv.ndim != 2 or n_support.shape != (n,) or int(n_support.sum()) != len(sv) or (n_support < 0).any()
                or dual.shape != (n - 1, len(sv)) or intercept.shape != (n * (n - 1) // 2,)):
            raise ValueError("its support vectors, coefficients and intercepts don't fit together")
        return RBFDecision(classes, np.asarray(sv, np.float64), n_support, dual, intercept, float(gamma))
    mean, scale, coef, intercept = (jsonarrays.from_json(entry.get(k), k) for k in _LINEAR_ARRAYS)
    rows = 1 if n == 2 else n
    if (coef is None or intercept is None or coef.shape[0] != rows or coef.ndim != 2 or intercept.shape != (rows,)
            or any(a is not None and a.shape != (coef.shape[1],) for a in (mean, scale))):
        raise ValueError("its coefficients, intercepts, mean and scale don't fit together")
    return LinearDecision(classes, mean, scale, coef, intercept)
