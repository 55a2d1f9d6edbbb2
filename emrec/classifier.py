"""The three SVMs (section 5.2.3) and their training like OpenCV's train_auto (section 6.2.4).

Per parameter type, one 7-class RBF SVM per ROI maps the ROI's parameter vector to an
AU-combination code of Table 5.3; a third SVM maps the zero-padded AU vector (equation 5.4) to
the emotion. scikit-learn's SVC wraps LibSVM, the library OpenCV's SVM is based on, and adds
grouped cross-validation (no person in two folds) and a safe file format (skops).
"""

from __future__ import annotations

import copy
import functools
import logging
import warnings
from dataclasses import dataclass, field

import numpy as np
import sklearn
from sklearn.exceptions import FitFailedWarning
from sklearn.linear_model._base import LinearClassifierMixin
from sklearn.model_selection import GridSearchCV, StratifiedGroupKFold, StratifiedKFold
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC
from sklearn.svm import _libsvm

from .constants import C_GRID, CV_FOLDS, GAMMA_GRID
from .errors import DatasetError

log = logging.getLogger(__name__)


@dataclass
class TrainedSVM:
    """One trained SVM (or the pipeline of an emotion stage beyond the thesis, emrec.emotion) and
    how its C and gamma were chosen."""

    svc: SVC
    C: float
    gamma: float
    selection: str  # e.g. "grid search, 10-fold cross-validation, person-grouped"
    cv_accuracy: float | None  # mean accuracy of the chosen C, gamma over the folds
    _ovo: SVC | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def classes(self) -> list:
        return self.svc.classes_.tolist()

    def predict(self, X: np.ndarray) -> np.ndarray:
        return self.svc.predict(np.atleast_2d(X))

    def predict_with_scores(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Labels and one-vs-rest scores from one decision_function call.

        The label is the class of the highest score: the most one-vs-one votes (LibSVM's rule),
        and where votes tie the higher summed confidence rather than LibSVM's lower class index.
        """
        s = self.scores(X)
        return self.svc.classes_[np.argmax(s, axis=1)], s

    def scores(self, X: np.ndarray) -> np.ndarray:
        """One-vs-rest decision values, (n, n_classes) in `classes` order: higher = more likely.

        For an SVC, LibSVM's one-vs-one values turned into scikit-learn's one-vs-rest ones
        (votes plus a confidence below one) by ovo_to_ovr, whose matrix products take a tenth of
        the time of scikit-learn's loop over class pairs (0.35 ms per call, four calls per face);
        the one-vs-one values come from LibSVM without scikit-learn's input checks (_ovo_values).
        """
        X = np.atleast_2d(X)
        if isinstance(self.svc, SVC) and len(self.svc.classes_) > 2:
            if self._ovo is None:  # the fitted SVC giving raw one-vs-one values (a shallow copy)
                self._ovo = copy.copy(self.svc)
                self._ovo.decision_function_shape = "ovo"
            return ovo_to_ovr(_ovo_values(self._ovo, X), len(self.svc.classes_))
        linear = _scaled_linear(self.svc, X)
        if linear is not None:
            return linear.reshape(len(X), -1)
        if np.issubdtype(X.dtype, np.number) and np.isfinite(X).all():
            # Checked here once: scikit-learn's check of every step of a pipeline is skipped.
            with sklearn.config_context(assume_finite=True):
                return self.svc.decision_function(X).reshape(len(X), -1)
        return self.svc.decision_function(X).reshape(len(X), -1)

    def info(self) -> dict:
        return {"C": self.C, "gamma": self.gamma, "selection": self.selection, "cv_accuracy": self.cv_accuracy,
                "classes": [c if isinstance(c, str) else int(c) for c in self.classes],
                "support_vectors": int(self.svc.support_vectors_.shape[0]) if hasattr(self.svc, "support_vectors_") else None}




def _scaled_linear(model, X: np.ndarray) -> np.ndarray | None:
    """decision_function of a Pipeline([StandardScaler, a linear classifier]) (the fusion and
    single stages of emrec.emotion) computed as those two do it, (X - mean) / scale @ coef.T +
    intercept, without their input checks (~0.1 ms a step on one row); None where the model is
    not such a pipeline or X not a finite numeric matrix of its width (scikit-learn then)."""
    steps = getattr(model, "steps", None)
    if not steps or len(steps) != 2:
        return None
    scaler, clf = steps[0][1], steps[1][1]
    if type(scaler) is not StandardScaler or not isinstance(clf, LinearClassifierMixin):
        return None
    coef, intercept = getattr(clf, "coef_", None), getattr(clf, "intercept_", None)
    if (coef is None or intercept is None or X.ndim != 2 or not np.issubdtype(X.dtype, np.number)
            or X.shape[1] != coef.shape[1] or getattr(scaler, "n_features_in_", None) != X.shape[1]):
        return None
    X = np.array(X, dtype=np.float64)
    if not np.isfinite(X).all():
        return None
    if scaler.with_mean:
        X -= scaler.mean_
    if scaler.with_std:
        X /= scaler.scale_
    scores = X @ coef.T + intercept
    return scores.reshape(-1) if scores.shape[1] == 1 else scores


def _ovo_values(svc: SVC, X: np.ndarray) -> np.ndarray:
    """svc.decision_function(X) of a fitted SVC of more than two classes with
    decision_function_shape="ovo" (no sign flip), by LibSVM's own call where it can.

    scikit-learn's checks of the input (feature names, data frames, dtype, finiteness) take 0.2 ms
    of a 0.04 ms call; a face is four such calls of one row. Here the input is checked for what
    LibSVM needs (a C-ordered float64 matrix of the fitted width, finite values), then given to
    the function scikit-learn's _dense_decision_function calls, with the same arguments. Anything
    else (a sparse or callable-kernel SVC, another scikit-learn whose private names differ, an
    input that fails the checks) goes through scikit-learn's decision_function, which raises its
    errors as before.
    """
    try:
        ok = (not svc._sparse and isinstance(svc.kernel, str) and svc.kernel != "precomputed"
              and X.ndim == 2 and X.shape[1] == svc.shape_fit_[1] and np.issubdtype(X.dtype, np.number))
        if ok:
            X = np.ascontiguousarray(X, dtype=np.float64)
            ok = bool(np.isfinite(X).all())
        if ok:
            return _libsvm.decision_function(
                X, svc.support_, svc.support_vectors_, svc._n_support, svc._dual_coef_, svc._intercept_,
                svc._probA, svc._probB, svm_type=_LIBSVM_IMPL.index(svc._impl), kernel=svc.kernel,
                degree=svc.degree, cache_size=svc.cache_size, coef0=svc.coef0, gamma=svc._gamma)
    except (AttributeError, TypeError, ValueError):
        pass
    return svc.decision_function(X)


try:  # LibSVM's svm types in the order of its svm_type argument
    from sklearn.svm._base import LIBSVM_IMPL as _LIBSVM_IMPL
except ImportError:  # pragma: no cover - another scikit-learn: _ovo_values falls back
    _LIBSVM_IMPL = []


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


def _svc(C: float, gamma: float) -> SVC:
    # decision_function_shape="ovr" gives one score per class; LibSVM itself votes one-vs-one,
    # like OpenCV's SVM, so the predicted class is the same.
    return SVC(kernel="rbf", C=C, gamma=gamma, decision_function_shape="ovr")


def train_svm(
    X: np.ndarray,
    y: np.ndarray,
    *,
    groups: np.ndarray | None = None,
    folds: int = CV_FOLDS,
    fixed: tuple[float, float] | None = None,
    seed: int = 0,
    n_jobs: int | None = None,
    name: str = "svm",
) -> TrainedSVM:
    """Train an RBF SVM, choosing C and gamma like train_auto: grid search with k-fold CV.

    The grids are train_auto's: C = 0.1 * 5^k and gamma = 1e-5 * 15^k (constants.py). With
    `groups` (the person of each row) the folds are person-grouped, so that the chosen C and gamma
    are those that generalise to people not in training. Where the smallest class has fewer rows
    than `folds` the number of folds shrinks to it; below two rows per class (or two persons), or
    when `fixed` is given, the fixed (C, gamma) are used, as the thesis did for its small partitions.
    """
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y)
    classes, counts = np.unique(y, return_counts=True)
    if len(classes) < 2:
        raise DatasetError(f"{name}: training needs at least two classes, got {classes.tolist()}")
    k = min(folds, int(counts.min()))
    if groups is not None:
        k = min(k, len(np.unique(groups)))
    if fixed is None and k < 2:
        raise DatasetError(f"{name}: too few images per class for cross-validation; give fixed C and gamma")
    if fixed is not None:
        C, gamma = fixed
        svc = _svc(C, gamma).fit(X, y)
        return TrainedSVM(svc, C, gamma, "fixed parameters", None)
    if groups is not None:
        cv = StratifiedGroupKFold(n_splits=k, shuffle=True, random_state=seed)
        how = f"grid search, {k}-fold cross-validation, person-grouped"
    else:
        cv = StratifiedKFold(n_splits=k, shuffle=True, random_state=seed)
        how = f"grid search, {k}-fold cross-validation"
    if k < folds:
        how += f" (fewer folds than {folds}: smallest class or person count)"
        log.warning("%s: %s", name, how)
    search = GridSearchCV(
        _svc(1.0, 1.0), {"C": list(C_GRID), "gamma": list(GAMMA_GRID)}, cv=cv, n_jobs=n_jobs, refit=True, error_score=0.0
    )
    with warnings.catch_warnings():
        # A fold lacking a class is fine for selection; sklearn warns about it.
        warnings.simplefilter("ignore", category=UserWarning)
        warnings.simplefilter("ignore", category=FitFailedWarning)
        search.fit(X, y, groups=groups)
    C, gamma = float(search.best_params_["C"]), float(search.best_params_["gamma"])
    log.info("%s: C=%g gamma=%g (%s, CV accuracy %.3f)", name, C, gamma, how, search.best_score_)
    return TrainedSVM(search.best_estimator_, C, gamma, how, float(search.best_score_))
