"""The three SVMs (section 5.2.3) and their training like OpenCV's train_auto (section 6.2.4).

Per parameter type, one 7-class RBF SVM per ROI maps the ROI's parameter vector to an
AU-combination code of Table 5.3; a third SVM maps the zero-padded AU vector (equation 5.4) to
the emotion. scikit-learn's SVC wraps LibSVM, the library OpenCV's SVM is based on, and adds
grouped cross-validation (no person in two folds) and a safe file format (skops).
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from . import decision as decisions
from .constants import C_GRID, CV_FOLDS, GAMMA_GRID
from .errors import DatasetError

# scikit-learn is imported by the functions that train (3-4 s on a slow machine): recognising
# computes the trained SVMs' decision functions from their arrays (emrec.decision).

log = logging.getLogger(__name__)


@dataclass
class TrainedSVM:
    """One trained SVM (or the pipeline of an emotion stage beyond the thesis, emrec.emotion) and
    how its C and gamma were chosen.

    svc is the fitted scikit-learn estimator; a model read from its file (emrec.model) has its
    decision function's arrays (emrec.decision) and decodes the estimator (skops) only where asked
    for it, by load_svc. Scores and labels come from the decision function where the estimator has
    one (every SVM emrec trains), from scikit-learn otherwise.
    """

    _svc: Any
    C: float
    gamma: float
    selection: str  # e.g. "grid search, 10-fold cross-validation, person-grouped"
    cv_accuracy: float | None  # mean accuracy of the chosen C, gamma over the folds
    decision: decisions.Decision | None = field(default=None, repr=False, compare=False)
    load_svc: Callable[[], Any] | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.decision is None and self._svc is not None:
            self.decision = decisions.of_estimator(self._svc)

    @property
    def svc(self) -> Any:
        """The fitted scikit-learn estimator (decoded from the model file on first use)."""
        if self._svc is None and self.load_svc is not None:
            self._svc = self.load_svc()
        return self._svc

    @property
    def classes(self) -> list:
        return self._classes.tolist()

    @property
    def _classes(self) -> np.ndarray:
        return self.decision.classes if self.decision is not None else self.svc.classes_

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Labels as the estimator's predict gives them (an SVC: LibSVM's one-vs-one votes)."""
        if self.decision is not None:
            return self.decision.predict(X)
        return self.svc.predict(np.atleast_2d(X))

    def predict_with_scores(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Labels and one-vs-rest scores from one decision_function call.

        The label is the class of the highest score: the most one-vs-one votes (LibSVM's rule),
        and where votes tie the higher summed confidence rather than LibSVM's lower class index.
        """
        s = self.scores(X)
        return self._classes[np.argmax(s, axis=1)], s

    def scores(self, X: np.ndarray) -> np.ndarray:
        """One-vs-rest decision values, (n, n_classes) in `classes` order: higher = more likely.

        For an SVC, LibSVM's one-vs-one values turned into scikit-learn's one-vs-rest ones (votes
        plus a confidence below one); for a scaled linear pipeline its decision_function, with two
        classes as (0, the value) (emrec.decision). ValueError for an input of the wrong width or
        with values that are not finite.
        """
        if self.decision is not None:
            return self.decision.scores(X)
        X = np.atleast_2d(X)
        return self.svc.decision_function(X).reshape(len(X), -1)

    def info(self) -> dict:
        if self.decision is not None:  # without decoding the estimator
            sv = len(self.decision.support_vectors) if isinstance(self.decision, decisions.RBFDecision) else None
        else:
            sv = int(self.svc.support_vectors_.shape[0]) if hasattr(self.svc, "support_vectors_") else None
        return {"C": self.C, "gamma": self.gamma, "selection": self.selection, "cv_accuracy": self.cv_accuracy,
                "classes": [c if isinstance(c, str) else int(c) for c in self.classes], "support_vectors": sv}


def _svc(C: float, gamma: float):
    from sklearn.svm import SVC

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
    from sklearn.exceptions import FitFailedWarning
    from sklearn.model_selection import GridSearchCV, StratifiedGroupKFold, StratifiedKFold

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
