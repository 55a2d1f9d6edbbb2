"""Emotion stages: the thesis's third SVM, and two beside it.

- "thesis" (section 5.2.3): the ROI SVMs' AU codes, zero-padded into the AU vector of equation 5.4,
  go to the third SVM. With the extra ROI1 x ROI2 combinations it follows ROI2's answer alone
  (6.2.4); this is facs.py and Recognizer.classify.
- "fusion": a classifier on the per-class scores of all four ROI SVMs (both ROIs, both parameter
  types) and the two wrinkle states, trained on scores the ROI SVMs gave to faces they were not
  trained on (held-out folds), so that it learns how far each SVM can be trusted on strangers.
- "single": one classifier on the face directly (the single-phase systems of section 3.4): the
  canonical face's points, its HOG and Gabor jets at its points, and with the 68 landmarks the HOG
  of its shape-free face and Gabor jets at the wrinkle zones (emrec.canonical), and the class
  logits of a pretrained expression CNN on the Haar face (emrec.expression_cnn), trained on the
  faces and their mirror images.

How sure each stage is: emrec.confidence.
"""

from __future__ import annotations

import numpy as np

from . import expression_cnn
from .canonical import (
    CanonicalFace,
    gabor_jets,
    shape_free_face,
    shape_template,
    shape_vector,
    texture_vector,
    wrinkle_zone_points,
)
from .classifier import TrainedSVM
from .parameters import PARAMETER_TYPES, ROIS, Parameters

# scikit-learn is imported by the functions that train (3-4 s on a slow machine, emrec.decision):
# recognising reads only this module's feature functions.

#: The ROI SVMs whose scores the fusion stage reads, in this order.
FUSED_SVMS = tuple(f"{roi}_{kind}" for kind in PARAMETER_TYPES for roi in ROIS)
#: The single-phase classifier's C, fixed, because a search of a linear SVM on 8,000 features per
#: training costs minutes. Chosen on taiwanese person-independent 55/45 splits, the smallest of the
#: best two (the stronger regularisation, for faces unlike the training set's): first 0.1 (seeds
#: 0-2, among 0.03, 0.1, 0.3); with the expression CNN's logits (thirteenth session, 10 seeds,
#: among 0.03, 0.05, 0.07, 0.08, 0.1, 0.2: 69.30, 69.86, 70.33, 70.48, 70.44, 70.32%) 0.08. On
#: frl_london, never trained on, 0.08 against 0.1 gives 7-class 64.7% / 61.8%, neutral vs happy
#: 89.2% / 88.7% (docs/accuracy.md).
SINGLE_C = 0.08
#: The single-phase classifier's feature blocks and each block's total weight (see _block_scaler).
#: The Gabor jets at half weight (docs/accuracy.md): at full weight they gain 3 points on taiwanese
#: (10 person-independent splits) but cost 12 points of 7-class accuracy on frl_london, people of
#: another population; at half weight they gain 1.9 points there and cost London 4 (neutral vs
#: happy unchanged).
#: The shape-free face's HOG and the wrinkle zones' jets (fifth session, docs/accuracy.md): at these
#: weights taiwanese 67.15% -> 67.80% on the 10 person-independent splits, leave-one-person-out
#: 68.51% -> 68.99%, frl_london unchanged (7-class 53.4%, neutral vs happy 88.2%).
#: The expression CNN's seven log-probabilities at full weight (eleventh session, docs/accuracy.md):
#: taiwanese 67.80% -> 69.78% on the 10 splits (leave-one-person-out 68.99% -> 71.10%), frl_london
#: 7-class 53.4% -> 60.8%, neutral vs happy 88.2% -> 89.2%. The weight and the input crop were
#: chosen in an exploration run with the features cached (there: 70.15% on 10 splits; at 0.75
#: 70.44% / 61.3% / 89.2% on 5; its 112 spatial class maps at 0.5 70.42% on 10, but London 59.3% /
#: 88.2%).
#: Its logits instead of its log-probabilities (twelfth session, docs/accuracy.md): the
#: log-probabilities are the logits less their log-sum-exp, which drops the network's overall
#: confidence in a face. Taiwanese 69.78% -> 70.29% on the 10 splits (contour 65.82% -> 66.19%),
#: frl_london 7-class 60.8% -> 62.3%, neutral vs happy 89.2% -> 88.7% (one image of 204).
SINGLE_BLOCKS = {"shape": 1.0, "hog": 1.0, "gabor": 0.5, "shape_free_hog": 0.5, "wrinkle_jets": 0.25,
                 "expression_logits": 1.0}
#: Blocks of earlier models, not trained by default: the eleventh session's log-probabilities.
FORMER_BLOCKS = {"expression_cnn": 1.0}
#: Every block single_parts makes, with its weight.
BLOCK_WEIGHTS = {**FORMER_BLOCKS, **SINGLE_BLOCKS}
#: The blocks that need the 68 landmarks: the contour backend's 19 points place no wrinkle zones,
#: and too few triangles for a shape-free face.
LANDMARK_BLOCKS = ("shape_free_hog", "wrinkle_jets")
#: The blocks of models trained before the Gabor jets (their metadata names no blocks).
SINGLE_BLOCKS_BEFORE_GABOR = ("shape", "hog")
#: The fusion classifier's C (multinomial logistic regression on 30 inputs; not sensitive).
FUSION_C = 1.0
#: Folds of the held-out ROI scores the fusion stage trains on.
FUSION_FOLDS = 5


def published_key(stage: str) -> str:
    """The key of a stage's answer in Classification.emotions: the thesis publishes the emotion by
    distances (appendix E.2)."""
    return "distances" if stage == "thesis" else stage


def fusion_vector(roi_scores: dict[str, np.ndarray], wrinkles: np.ndarray) -> np.ndarray:
    """The fusion stage's input: (n, 4 x 7 + 2) from {svm name: (n, 7) scores} and (n, 2) wrinkles."""
    return np.hstack([np.atleast_2d(roi_scores[n]) for n in FUSED_SVMS] + [np.atleast_2d(wrinkles)])


def wrinkle_states(parameters: Parameters) -> np.ndarray:
    """(2,) the ROI1 and ROI2 wrinkle states (0/1), the last entry of every parameter vector."""
    return np.array([parameters.values["distances"][roi][-1] for roi in ROIS], dtype=np.float64)


def single_blocks(n_points: int) -> tuple[str, ...]:
    """The single-phase blocks a face of n_points canonical points has (68: all of SINGLE_BLOCKS)."""
    return tuple(b for b in SINGLE_BLOCKS if n_points == 68 or b not in LANDMARK_BLOCKS)


def single_parts(face: CanonicalFace, blocks: tuple[str, ...], template: np.ndarray | None = None) -> list[np.ndarray]:
    """The named blocks of one face, in order (single_vector's parts); the two jet blocks in one Gabor pass."""
    jet_blocks = [b for b in blocks if b in ("gabor", "wrinkle_jets")]
    done: dict[str, np.ndarray] = {}
    if jet_blocks:
        points = [face.points if b == "gabor" else wrinkle_zone_points(face.points) for b in jet_blocks]
        jets = gabor_jets(face, np.vstack(points))
        for b, part in zip(jet_blocks, np.split(jets, np.cumsum([len(p) for p in points])[:-1])):
            done[b] = part.ravel()
    if "shape_free_hog" in blocks:
        if template is None:
            raise ValueError("the shape-free HOG needs the template shape the stage was trained with")
        done["shape_free_hog"] = texture_vector(shape_free_face(face, template))
    if any(b in expression_cnn.BLOCKS for b in blocks):
        if face.expression_crop is None:
            raise ValueError("the expression CNN's block needs the face's expression_crop (expression_cnn.face_crop)")
        done["expression_logits"] = expression_cnn.logits(face.expression_crop)
        if "expression_cnn" in blocks:  # the block of models trained before the logits
            from scipy.special import log_softmax

            # fer's own file ends in the softmax; this logarithm of it agrees with the log of its
            # output to ~2e-7.
            done["expression_cnn"] = log_softmax(done["expression_logits"])
    if "shape" in blocks:
        done["shape"] = shape_vector(face)
    if "hog" in blocks:
        done["hog"] = texture_vector(face)
    return [done[b] for b in blocks]


def single_vector(face: CanonicalFace, blocks: tuple[str, ...], template: np.ndarray | None = None) -> np.ndarray:
    """The single-phase classifier's input: the named blocks in order (see canonical.py); template:
    the shape the shape-free face is warped onto (the trained stage's, see train_single)."""
    return np.concatenate(single_parts(face, blocks, template))


def _block_scaler(X: np.ndarray, sizes: list[int], weights: list[float]):
    """A StandardScaler that also gives each block of features its total weight: each of a block's
    features is divided by sqrt(block size) / weight, so 8,100 HOG values don't drown 136 shape values."""
    from sklearn.preprocessing import StandardScaler

    scaler = StandardScaler().fit(X)
    scaler.scale_ = scaler.scale_ * np.concatenate([np.full(n, np.sqrt(n) / w) for n, w in zip(sizes, weights)])
    return scaler


def single_table(faces: list[CanonicalFace], blocks: tuple[str, ...], template: np.ndarray | None = None,
                 *, mirrored: bool = True) -> list[np.ndarray]:
    """The training table of the single-phase features: one (faces, values) matrix per block, the
    faces followed by their mirror images where mirrored (labels: the faces' labels twice)."""
    if mirrored:
        faces = list(faces) + [f.mirrored() for f in faces]
    per_face = [single_parts(f, blocks, template) for f in faces]
    return [np.vstack([v[k] for v in per_face]) for k in range(len(blocks))]


def fit_blocks(parts: list[np.ndarray], blocks: tuple[str, ...], y: np.ndarray, what: str = "") -> TrainedSVM:
    """A linear SVM on block-scaled features (one matrix per block of BLOCK_WEIGHTS, each given its
    weight), with balanced class weights (neutral is the rarest class of the taiwanese set, 6%,
    and the commonest face a robot sees) and the fixed SINGLE_C."""
    from sklearn.pipeline import Pipeline
    from sklearn.svm import LinearSVC

    X = np.hstack(parts)
    scaler = _block_scaler(X, [p.shape[1] for p in parts], [BLOCK_WEIGHTS[b] for b in blocks])
    # liblinear visits the samples in a random order: a fixed seed makes a training reproducible.
    svm = LinearSVC(C=SINGLE_C, class_weight="balanced", dual="auto", max_iter=5000, random_state=0)
    svm.fit(scaler.transform(X), np.asarray(y))
    return TrainedSVM(Pipeline([("scale", scaler), ("svm", svm)]), SINGLE_C, 0.0,
                      "fixed C, linear SVM, balanced classes" + what, None)


def train_single(faces: list[CanonicalFace], y: np.ndarray, *, mirrored: bool = True,
                 blocks: tuple[str, ...] | None = None, template: np.ndarray | None = None) -> TrainedSVM:
    """The single-phase classifier (fit_blocks) on the feature blocks (default: single_blocks of the
    faces' point count, which the model's metadata "single_features" names). template: the shape
    of the shape-free face, which the model's metadata "single_template" keeps (see single_template)."""
    blocks = single_blocks(len(faces[0].points)) if blocks is None else blocks
    parts = single_table(faces, blocks, template, mirrored=mirrored)
    y = np.concatenate([y, y]) if mirrored else np.asarray(y)
    return fit_blocks(parts, blocks, y, ", with mirrored faces" if mirrored else "")


def single_template(faces: list[CanonicalFace], blocks: tuple[str, ...]) -> np.ndarray | None:
    """The template shape of the shape-free face, from the training faces (None where the blocks
    don't read a shape-free face)."""
    return shape_template(faces) if "shape_free_hog" in blocks else None


def held_out_scores(svm: TrainedSVM, X: np.ndarray, y: np.ndarray, groups: np.ndarray | None, seed: int) -> np.ndarray:
    """Each row's scores by a copy of `svm` (same C and gamma) trained without the row's fold
    (person-grouped folds where the persons are known)."""
    from sklearn.base import clone
    from sklearn.model_selection import cross_val_predict

    cv, groups = person_folds(y, groups, FUSION_FOLDS, seed)
    return cross_val_predict(clone(svm.svc), X, y, groups=groups, cv=cv, method="decision_function")


def person_folds(y: np.ndarray, groups: np.ndarray | None, n_folds: int, seed: int):
    """(splitter, groups): stratified folds, at most n_folds and at least 2, person-grouped where
    the persons are known and enough (groups None otherwise)."""
    from sklearn.model_selection import StratifiedGroupKFold, StratifiedKFold

    _, counts = np.unique(y, return_counts=True)
    k = max(2, min(n_folds, int(counts.min())))
    if groups is not None and len(np.unique(groups)) >= k:
        return StratifiedGroupKFold(n_splits=k, shuffle=True, random_state=seed), groups
    return StratifiedKFold(n_splits=k, shuffle=True, random_state=seed), None


def train_fusion(Z: np.ndarray, emotions: np.ndarray) -> TrainedSVM:
    """The fusion classifier on held-out ROI scores and wrinkle states."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler

    model = Pipeline([("scale", StandardScaler()),
                      ("fuse", LogisticRegression(C=FUSION_C, class_weight="balanced", max_iter=5000))])
    model.fit(Z, emotions)
    return TrainedSVM(model, FUSION_C, 0.0, f"fixed C, multinomial logistic regression on {FUSION_FOLDS}-fold held-out ROI scores", None)
