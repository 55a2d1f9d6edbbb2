"""The experiments of chapter 6 on any labelled set: `emrec experiment DATA --out REPORT_DIR`.

Features are extracted once per image and shared by every run. For each partition of Table 6.2
(person-independent, balanced by emotion) and each seed the five SVMs are trained and the test
persons evaluated; beside them the ablations of section 6.2.4 and leave-one-person-out. The
numbers go to metrics.json; emrec.report turns them into report.md / report.html with plots.
"""

from __future__ import annotations

import csv
import logging
import statistics
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from . import facs
from .datasets import THESIS_PARTITIONS, Dataset, load_dataset, person_split
from .errors import DatasetError, StepError
from .evaluation import Evaluation, metrics_from_matrix
from .parameters import PARAMETER_TYPES, ROIS, Parameters
from .recognizer import Recognizer

log = logging.getLogger(__name__)

#: The thesis's own figures (RaFD, 57 adults, 399 images), for the comparison table.
THESIS_RESULTS = {
    "distances": {0.40: 0.5798, 0.55: 0.6209, 0.60: 0.6087},
    "angles": {0.50: 0.5051, 0.60: 0.4348},
    "best": 0.6209,
    "scaling_partition_5": {"scaled": {"distances": 0.6087, "angles": 0.4348},
                            "unscaled": {"distances": 0.5776, "angles": 0.4286}},
    "symmetric_mean_over_partitions": {"separate": 0.6021, "averaged": 0.5672},
    "roi_partition_5": {"distances": {"roi1": 0.4348, "roi2": 0.6087}, "angles": {"roi1": 0.3851, "roi2": 0.4348}},
    "seconds_per_image": {"training": 0.79, "testing": 0.56},
    # Figure 6.16: distances, 55% trained / 45% tested; rows true, columns recognised, EMOTIONS order.
    "confusion_partition_4": [
        [23, 0, 0, 0, 0, 3, 0],
        [0, 20, 1, 3, 0, 1, 1],
        [0, 0, 6, 10, 4, 4, 2],
        [0, 3, 0, 17, 1, 1, 4],
        [0, 1, 1, 1, 16, 1, 6],
        [0, 0, 0, 0, 0, 24, 2],
        [0, 0, 3, 7, 8, 1, 7],
    ],
}

#: Partition at which the ablations run (Table 6.2 number 4, the thesis's best).
ABLATION_PARTITION = 0.55
SVM_NAMES = ("roi1_distances", "roi2_distances", "roi1_angles", "roi2_angles", "emotion")


@dataclass(frozen=True)
class ExperimentConfig:
    """What to run. search: "per-partition" selects C and gamma by person-grouped grid search on
    the first seed's training set of each partition and reuses them for its other seeds (and,
    for leave-one-person-out, those of the largest partition); "per-split" searches on every
    training set (the thesis's way, several times slower)."""

    seeds: int = 10
    partitions: tuple[float, ...] = THESIS_PARTITIONS
    folds: int = 5
    search: str = "per-partition"
    leave_one_person_out: bool = True
    ablations: bool = True
    n_jobs: int | None = 2
    points: str = "contour"
    align: bool = False


def _human_labels(root: Path) -> dict[str, str]:
    """{absolute path: majority label of the human raters} from a manifest_extra.csv, if any."""
    extra = root / "manifest_extra.csv"
    if not extra.exists():
        return {}
    out = {}
    with open(extra, newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            label = facs.canonical_emotion(row.get("observer_majority_emotion") or "")
            if label and row.get("file"):
                out[str((root / row["file"]).resolve())] = label
    return out


def _human_agreement(test: Dataset, human: dict[str, str]) -> float | None:
    """Share of the non-neutral test images whose raters' majority label is the posed one.

    Neutral images are left out: the raters' majority rarely says neutral for them (taiwanese:
    73 of 78 rated happy), so the posed label can't be checked that way."""
    pairs = [(s.emotion, human[s.path]) for s in test.samples if s.emotion != "neutral" and s.path in human]
    return sum(a == b for a, b in pairs) / len(pairs) if pairs else None


def _mean_std(values: list[float]) -> dict[str, float]:
    return {"mean": float(np.mean(values)), "std": float(np.std(values)), "n": len(values)}


class Experiment:
    """One experiment over one dataset; run() returns the metrics dictionary."""

    def __init__(self, data: str | Path | Dataset, config: ExperimentConfig = ExperimentConfig(),
                 progress: Callable[[Iterable, str], Iterable] | None = None):
        self.dataset = data if isinstance(data, Dataset) else load_dataset(data)
        if not self.dataset.has_subjects:
            raise DatasetError("experiments split by person: every image needs its person (manifest subject or RaFD names)")
        if config.search not in ("per-partition", "per-split"):
            raise ValueError("search must be 'per-partition' or 'per-split'")
        self.config = config
        self.progress = progress or (lambda items, desc: items)
        self.recognizer = Recognizer(model=None, points=config.points, align=config.align)
        self.features: dict[str, Parameters | StepError] = {}

    # --- steps ---------------------------------------------------------------------------------

    def extract(self) -> dict:
        t = time.perf_counter()
        for sample, p in self.recognizer.extract_all(self.dataset.samples, lambda it: self.progress(it, "features")):
            self.features[sample.path] = p
        seconds = time.perf_counter() - t
        failed = {path: p for path, p in self.features.items() if isinstance(p, StepError)}
        return {
            "seconds": seconds, "seconds_per_image": seconds / max(len(self.features), 1),
            "failed": len(failed), "failed_by_step": dict(Counter(p.step for p in failed.values())),
            "failures": [p.to_dict() for p in failed.values()],
        }

    def _train_eval(self, train: Dataset, test: Dataset, seed: int, fixed=None, **options) -> dict:
        features = self.features
        t = time.perf_counter()
        # Chapter 6's experiments are the thesis's SVMs: the stages beyond it (emrec.emotion) are
        # not trained here (benchmarks/bench_accuracy.py measures them).
        training = self.recognizer.train(train, features=features, grouped=True, folds=self.config.folds, seed=seed,
                              fixed_parameters=fixed or False, n_jobs=self.config.n_jobs, stages=(), **options)
        train_s = time.perf_counter() - t
        t = time.perf_counter()
        report = self.recognizer.evaluate(test, features=features)
        test_s = time.perf_counter() - t
        return {
            "seed": seed, "n_train": len(train), "n_train_used": training.n_images, "n_test": len(test),
            "train_persons": sorted(set(train.subjects)), "test_persons": sorted(set(test.subjects)),
            "accuracy": {k: e.accuracy for k, e in report.evaluations.items()},
            "roi_accuracy": report.roi_accuracy,
            "matrix": {k: e.matrix.tolist() for k, e in report.evaluations.items()},
            "svms": {n: {"C": s.C, "gamma": s.gamma, "selection": s.selection} for n, s in self.recognizer.model.svms.items()},
            "train_seconds": train_s, "test_seconds": test_s,
        }

    def _selected(self, run: dict) -> dict[str, tuple[float, float]]:
        return {n: (v["C"], v["gamma"]) for n, v in run["svms"].items()}

    def partitions(self, human: dict[str, str]) -> list[dict]:
        out = []
        cfg = self.config
        jobs = [(f, s) for f in cfg.partitions for s in range(cfg.seeds)]
        runs: dict[float, list[dict]] = {f: [] for f in cfg.partitions}
        selected: dict[float, dict] = {}
        for fraction, seed in self.progress(jobs, "partitions"):
            train_idx, test_idx = person_split(self.dataset, fraction, seed=seed)
            train, test = self.dataset.subset(train_idx), self.dataset.subset(test_idx)
            fixed = selected.get(fraction) if cfg.search == "per-partition" else None
            run = self._train_eval(train, test, seed, fixed=fixed)
            run["human_agreement"] = _human_agreement(test, human)
            if fraction not in selected:
                selected[fraction] = self._selected(run)
            runs[fraction].append(run)
        for fraction in cfg.partitions:
            rs = runs[fraction]
            pooled = {k: metrics_from_matrix(np.sum([r["matrix"][k] for r in rs], axis=0)) for k in PARAMETER_TYPES}
            humans = [r["human_agreement"] for r in rs if r["human_agreement"] is not None]
            out.append({
                "train_fraction": fraction,
                "label": f"{round(fraction * 100)}/{round((1 - fraction) * 100)}",
                "runs": rs,
                "accuracy": {k: _mean_std([r["accuracy"][k] for r in rs]) for k in PARAMETER_TYPES},
                "roi_accuracy": {k: {roi: _mean_std([r["roi_accuracy"][k][roi] for r in rs]) for roi in ROIS}
                                 for k in PARAMETER_TYPES},
                "pooled": {k: e.to_dict() for k, e in pooled.items()},
                "svm_parameters": {n: {"C": selected[fraction][n][0], "gamma": selected[fraction][n][1],
                                       "selection": rs[0]["svms"][n]["selection"]} for n in SVM_NAMES},
                "human_agreement": float(np.mean(humans)) if humans else None,
                "n_train_mean": statistics.mean(r["n_train"] for r in rs),
                "n_test_mean": statistics.mean(r["n_test"] for r in rs),
                "train_seconds_mean": statistics.mean(r["train_seconds"] for r in rs),
                "test_seconds_mean": statistics.mean(r["test_seconds"] for r in rs),
            })
        self._selected_by_partition = selected
        return out

    def ablations(self) -> dict:
        """Section 6.2.4 at partition 4: scaling, symmetric averaging, the extra emotion rows."""
        cfg = self.config
        fraction = ABLATION_PARTITION if ABLATION_PARTITION in cfg.partitions else cfg.partitions[-1]
        fixed = self._selected_by_partition.get(fraction) if cfg.search == "per-partition" else None
        variants = {
            "thesis (scaled, sides separate, extra combinations)": {},
            "unscaled": {"scaled": False},
            "symmetric parameters averaged": {"symmetric": "averaged"},
            "emotion SVM without the extra ROI1 x ROI2 combinations": {"extra_combinations": False},
        }
        results: dict[str, list[dict]] = {v: [] for v in variants}
        searched: dict[str, dict] = {}
        for variant, seed in self.progress([(v, s) for v in variants for s in range(cfg.seeds)], "ablations"):
            train_idx, test_idx = person_split(self.dataset, fraction, seed=seed)
            options = variants[variant]
            # Unscaled or averaged vectors are other SVM inputs: their C and gamma are searched anew
            # (on the first seed, in per-partition mode); the other variants keep the partition's.
            new_inputs = "scaled" in options or "symmetric" in options
            f = (searched.get(variant) if new_inputs else fixed) if cfg.search == "per-partition" else None
            run = self._train_eval(self.dataset.subset(train_idx), self.dataset.subset(test_idx), seed, fixed=f, **options)
            searched.setdefault(variant, self._selected(run))
            results[variant].append(run)
        return {
            "train_fraction": fraction,
            "variants": {
                v: {
                    "accuracy": {k: _mean_std([r["accuracy"][k] for r in rs]) for k in PARAMETER_TYPES},
                    "roi_accuracy": {k: {roi: _mean_std([r["roi_accuracy"][k][roi] for r in rs]) for roi in ROIS}
                                     for k in PARAMETER_TYPES},
                }
                for v, rs in results.items()
            },
        }

    def leave_one_person_out(self) -> dict:
        """Every person once the test set, trained on all others: what a user meeting strangers sees."""
        cfg = self.config
        persons = self.dataset.distinct_subjects
        fixed = None
        if cfg.search == "per-partition" and self._selected_by_partition:
            fixed = self._selected_by_partition[max(self._selected_by_partition)]
        matrices = {k: [] for k in PARAMETER_TYPES}
        per_person = {}
        for person in self.progress(persons, "leave one person out"):
            test_idx = [i for i, s in enumerate(self.dataset.samples) if s.subject == person]
            train_idx = [i for i, s in enumerate(self.dataset.samples) if s.subject != person]
            run = self._train_eval(self.dataset.subset(train_idx), self.dataset.subset(test_idx), 0, fixed=fixed)
            for k in PARAMETER_TYPES:
                matrices[k].append(run["matrix"][k])
            per_person[person] = run["accuracy"]
        pooled = {k: metrics_from_matrix(np.sum(matrices[k], axis=0)) for k in PARAMETER_TYPES}
        return {
            "n_persons": len(persons),
            "accuracy": {k: pooled[k].accuracy for k in PARAMETER_TYPES},
            "per_person": per_person,
            "pooled": {k: e.to_dict() for k, e in pooled.items()},
            "parameters": "C and gamma of the largest partition's selection" if fixed else "grid search per fold",
        }

    def run(self) -> dict:
        t0 = time.perf_counter()
        human = _human_labels(Path(self.dataset.root))
        metrics: dict = {
            "dataset": {"root": self.dataset.root, "source": self.dataset.source, "n_images": len(self.dataset),
                        "n_persons": len(self.dataset.distinct_subjects), "per_emotion": self.dataset.counts(),
                        "unlabelled": [{"file": u.path, "reason": u.reason} for u in self.dataset.unlabelled],
                        "human_labels": bool(human)},
            "config": {"seeds": self.config.seeds, "partitions": list(self.config.partitions), "folds": self.config.folds,
                       "search": self.config.search, "grouped_folds": True,
                       "points": self.config.points, "align": self.config.align},
        }
        metrics["features"] = self.extract()
        metrics["partitions"] = self.partitions(human)
        if self.config.ablations:
            metrics["ablations"] = self.ablations()
        if self.config.leave_one_person_out:
            metrics["leave_one_person_out"] = self.leave_one_person_out()
        metrics["thesis"] = {**THESIS_RESULTS, "distances": {str(k): v for k, v in THESIS_RESULTS["distances"].items()},
                             "angles": {str(k): v for k, v in THESIS_RESULTS["angles"].items()}}
        metrics["seconds"] = time.perf_counter() - t0
        return metrics


def evaluation_from_dict(d: dict) -> Evaluation:
    """An Evaluation back from its to_dict() form (metrics.json)."""
    return metrics_from_matrix(np.array(d["matrix"]))
