"""How sure the stages beyond the thesis are: their scores as probabilities.

The single stage's and the regional AU stage's scores are linear SVM margins, not probabilities.
Their probabilities are the softmax of the scores at a temperature T fitted on faces of persons
held out of training (temperature scaling, C. Guo et al. 2017, "On Calibration of Modern Neural
Networks"): one number per SVM, so the answer, the highest score, stays the same. Training
(Recognizer.train) holds each of CONFIDENCE_FOLDS person-grouped folds out in turn, trains both
stages on the rest as it trains them on all (emrec.emotion.train_single's table, with the fold's
own shape-free template; emrec.regional.train_regional on the same table), scores the held-out
faces, and fits each SVM's T on those scores; the model's metadata "confidence" keeps them.

The fusion stage is a multinomial logistic regression, whose scores are already log-odds
(temperature 1): a temperature fitted on its own held-out folds (its regression trained without
each fold, on the same held-out ROI scores) made it as far under-confident as it is
over-confident without one (exploration, two taiwanese splits: mean probability 0.40 for 49-56%
right, ECE 0.09-0.15, against 0.11 at temperature 1 over five). The thesis's stage has none: its
third SVM votes on an AU vector.
"""

from __future__ import annotations

import numpy as np

from .canonical import CanonicalFace
from .emotion import fit_blocks, person_folds, single_blocks, single_parts, single_table, single_template
from .facs import ROI_CODES
from .parameters import ROIS
from .regional import region_columns, regional_vector, train_regional

#: Folds of the held-out scores the temperatures are fitted on (person-grouped).
CONFIDENCE_FOLDS = 5
#: The SVMs of a model that get a temperature: the single stage, the regional stage's two.
CALIBRATED = ("single", *(f"{roi}_regional" for roi in ROIS))


def probabilities(scores: np.ndarray, temperature: float) -> np.ndarray:
    """softmax(scores / temperature) along the last axis: an SVM's scores as probabilities.
    Written out because scipy.special.softmax's checks cost as much as its arithmetic on seven
    values (12 against 6 microseconds), and a face takes four (tests hold the two equal)."""
    z = np.asarray(scores, dtype=np.float64) / temperature
    e = np.exp(z - z.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def fit_temperature(scores: np.ndarray, labels: np.ndarray) -> float:
    """The temperature T whose softmax(scores / T) gives the labels (indices of the score columns)
    the least negative log-likelihood. Searched as log T in [-5, 5] (T from 0.007 to 148).
    scikit-learn's own (CalibratedClassifierCV(method="temperature")) refits clones of the stage
    on its folds, which would drop the single stage's block weights and shape-free template
    (emotion._block_scaler, single_template); its temperature class is private. The
    minimisation is this."""
    from scipy.optimize import minimize_scalar  # imported where a model is trained, not where one recognises
    from scipy.special import log_softmax

    scores, labels = np.asarray(scores, dtype=np.float64), np.asarray(labels)

    def nll(log_t: float) -> float:
        return float(-log_softmax(scores / np.exp(log_t), axis=1)[np.arange(len(labels)), labels].mean())

    return float(np.exp(minimize_scalar(nll, bounds=(-5.0, 5.0), method="bounded").x))


def held_out_scores(faces: list[CanonicalFace], emotions: np.ndarray, groups: np.ndarray | None, seed: int,
                    regions: dict[str, dict[str, list[int]]]) -> tuple[dict[str, tuple[np.ndarray, np.ndarray]], dict] | None:
    """Each face's scores by the single and regional stages trained without the face's fold, as
    Recognizer.train trains them (the fold's own template, its faces and their mirror images):
    ({svm name of CALIBRATED: (scores, the index of the face's true class among its columns)},
    {"folds", "grouped"}). None where an emotion has fewer than two faces, or a fold would train
    without one."""
    emotions = np.asarray(emotions)
    classes, counts = np.unique(emotions, return_counts=True)
    if counts.min() < 2:
        return None
    blocks = single_blocks(len(faces[0].points))
    # The true class of each face for each SVM of CALIBRATED, in its order.
    labels = {"single": emotions, **{f"{roi}_regional": np.array([ROI_CODES[roi][e] for e in emotions]) for roi in ROIS}}
    columns = {roi: region_columns(blocks, regions[roi]) for roi in ROIS}
    scores = {name: np.zeros((len(faces), len(np.unique(y)))) for name, y in labels.items()}
    cv, groups = person_folds(emotions, groups, CONFIDENCE_FOLDS, seed)
    for train_idx, test_idx in cv.split(emotions, emotions, groups):
        if len(np.unique(emotions[train_idx])) < len(classes):  # a grouped fold took an emotion's every person
            return None
        fold = [faces[i] for i in train_idx]
        template = single_template(fold, blocks)
        table = single_table(fold, blocks, template)
        fold_emotions = np.concatenate([emotions[train_idx]] * 2)  # the faces, then their mirror images
        svms = {"single": fit_blocks(table, blocks, fold_emotions), **train_regional(table, blocks, fold_emotions, regions)}
        parts = [single_parts(faces[i], blocks, template) for i in test_idx]
        scores["single"][test_idx] = svms["single"].svc.decision_function(np.vstack([np.concatenate(p) for p in parts]))
        for roi in ROIS:
            name = f"{roi}_regional"
            scores[name][test_idx] = svms[name].svc.decision_function(
                np.vstack([regional_vector(p, columns[roi]) for p in parts]))
    truth = {name: np.searchsorted(np.unique(y), y) for name, y in labels.items()}
    return {name: (scores[name], truth[name]) for name in labels}, {"folds": cv.get_n_splits(), "grouped": groups is not None}


def fit_confidence(faces: list[CanonicalFace], emotions: np.ndarray, groups: np.ndarray | None, seed: int,
                   regions: dict[str, dict[str, list[int]]]) -> dict:
    """The model's metadata "confidence": {svm name of CALIBRATED: {"temperature", "folds",
    "grouped", "n_faces", "held_out_accuracy", "held_out_log_loss"}} fitted on held-out folds
    (held_out_scores); {} where the set is too small to hold faces out."""
    held = held_out_scores(faces, emotions, groups, seed, regions)
    if held is None:
        return {}
    out = {}
    for name, (scores, labels) in held[0].items():
        temperature = fit_temperature(scores, labels)
        p = probabilities(scores, temperature)
        out[name] = {"temperature": round(temperature, 6), **held[1], "n_faces": len(labels),
                     "held_out_accuracy": round(float(np.mean(p.argmax(axis=1) == labels)), 4),
                     "held_out_log_loss": round(float(-np.log(p[np.arange(len(labels)), labels]).mean()), 4)}
    return out
