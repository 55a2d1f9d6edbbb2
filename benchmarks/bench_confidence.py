"""Confidence of the emotion stages: do their probabilities mean what they say?

    .venv/bin/python benchmarks/bench_confidence.py [--seeds 5] [--limit N] [--json out.json] [--figure docs/confidence.png]

- taiwanese, the thesis setup (Table 6.2 partition 4: 55% of the persons train, 45% test), over
  --seeds splits, the default backend (landmarks, aligned). Each split's training
  (Recognizer.train) fits the single stage's temperature on persons held out of its own training
  half; the test half's persons were never seen. Per stage that gives probabilities (single,
  fusion, and the regional stage's AU codes per ROI against the posed emotion's, Table 5.3): accuracy, mean probability of the answer, log loss and expected calibration error
  (emrec.evaluation.calibration), and, as the baseline of the same run, the single stage's scores
  through a softmax at temperature 1 (what its margins say without the fitted temperature). The
  ROI SVMs take the thesis's fixed C and gamma (Table 6.5) instead of a grid search, to keep the
  run short: the single stage doesn't read them, the fusion stage does.
- frl_london, another population: the shipped models (trained on taiwanese only) on all 204
  images against the posed labels (neutral, happy), the same measures (--limit: the first N of
  each folder; --seeds 0 skips taiwanese).
- Both: the share of faces whose answer's probability reaches a threshold, and their accuracy
  (a robot that acts only on answers that sure).
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from emrec import Recognizer, load_dataset
from emrec.atomic import write_text_atomically
from emrec.datasets import person_split
from emrec.confidence import probabilities
from emrec.errors import StepError
from emrec.evaluation import Calibration, calibration, plot_reliability
from emrec.facs import ROI_CODES

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "datasets"
THRESHOLDS = (0.3, 0.5, 0.7, 0.9)
#: The baseline: the single stage's scores at temperature 1.
BASELINE = "single, temperature 1"
ROIS = ("roi1", "roi2")


def au_truth(emotion: str) -> dict[str, str]:
    """{"regional roi1": code, ...}: the AU code of each ROI of a posed emotion (Table 5.3)."""
    return {f"regional {roi}": str(ROI_CODES[roi][emotion]) for roi in ROIS}


def split_probabilities(rec: Recognizer, ds, features: dict, seed: int) -> tuple[dict[str, list], dict[str, list]]:
    """Train on one 55/45 split's training persons; per stage (and regional ROI) the test faces'
    true classes and their probabilities (None where a step failed)."""
    train_idx, test_idx = person_split(ds, 0.55, seed)
    rec.train(ds.subset(train_idx), features=features, grouped=True, seed=seed, fixed_parameters=True,
              emotion_stage="single")
    truth, probs = {}, {"single": [], "fusion": [], BASELINE: [], **{f"regional {roi}": [] for roi in ROIS}}
    for s in ds.subset(test_idx).samples:
        for name, label in {"single": s.emotion, "fusion": s.emotion, BASELINE: s.emotion, **au_truth(s.emotion)}.items():
            truth.setdefault(name, []).append(label)
        p = features[s.path]
        if isinstance(p, StepError):
            for v in probs.values():
                v.append(None)
            continue
        c = rec.classify(p)
        probs["single"].append(c.probabilities["single"])
        probs["fusion"].append(c.probabilities["fusion"])
        scores = c.scores["single"]["emotion"]
        probs[BASELINE].append(dict(zip(scores, probabilities(np.array(list(scores.values())), 1.0))))
        for roi in ROIS:
            probs[f"regional {roi}"].append(c.au_probabilities[roi])
    return truth, probs


def london_probabilities(rec: Recognizer, root: Path, limit: int | None) -> tuple[dict[str, list], dict[str, list]]:
    """Per stage ("single", "regional roi1", "regional roi2") the true classes and probabilities."""
    truth, probs = {}, {}
    for folder, emotion in (("neutral", "neutral"), ("smiling", "happy")):
        for image in sorted((root / folder).glob("*.jpg"))[:limit]:
            try:
                r = rec.recognize(image, max_faces=1)
                found = {"single": r.probabilities, **{f"regional {roi}": r.au_probabilities[roi] for roi in ROIS}}
            except StepError:
                found = {}
            for name, label in {"single": emotion, **au_truth(emotion)}.items():
                truth.setdefault(name, []).append(label)
                probs.setdefault(name, []).append(found.get(name))
    return truth, probs


def summary(c: Calibration) -> dict:
    return {**{k: v for k, v in c.to_dict().items() if k != "bins"},
            "coverage": {str(t): dict(zip(("share", "accuracy"), c.coverage(t))) for t in THRESHOLDS}}


def print_rows(rows: dict[str, dict]) -> None:
    width = max(map(len, rows))
    head = "".join(f"  p >= {t:<4g}  " for t in THRESHOLDS)
    print(f"  {'':{width}s} {'acc':>7s} {'mean p':>7s} {'log loss':>8s} {'ECE':>6s}  answered / right at {head}")
    for name, r in rows.items():
        cov = "".join(f"  {r['coverage'][str(t)]['share']:4.0%} / {r['coverage'][str(t)]['accuracy']:4.0%}" for t in THRESHOLDS)
        print(f"  {name:{width}s} {r['accuracy']:7.2%} {r['mean_confidence']:7.3f} {r['log_loss']:8.3f} {r['ece']:6.3f}  {' ' * 20}{cov}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--limit", type=int, help="London: the first N images of each folder")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--figure", type=Path, help="write the reliability diagram here (PNG)")
    args = ap.parse_args()
    out: dict = {"seeds": args.seeds}
    curves: dict[str, Calibration] = {}
    taiwanese, london = SHARED / "taiwanese", SHARED / "frl_london"
    if taiwanese.is_dir() and args.seeds > 0:
        ds = load_dataset(taiwanese)
        rec = Recognizer(model=None, points="landmarks", align=True)
        t = time.perf_counter()
        features = {s.path: p for s, p in rec.extract_all(ds.samples, canonical=True)}
        print(f"== taiwanese, 55/45 by person, {args.seeds} seeds, landmarks aligned "
              f"(features {time.perf_counter() - t:.0f} s) ==", flush=True)
        truth, probs = {}, {}
        temperatures = []
        for seed in range(args.seeds):
            t_seed, p_seed = split_probabilities(rec, ds, features, seed)
            temperatures.append(rec.model.metadata["confidence"]["single"]["temperature"])
            for k in p_seed:
                truth.setdefault(k, []).extend(t_seed[k])
                probs.setdefault(k, []).extend(p_seed[k])
            print(f"  seed {seed}: temperatures " + ", ".join(f"{n} {c['temperature']:.3f}" for n, c in
                                                          rec.model.metadata["confidence"].items()), flush=True)
        pooled = {k: calibration(truth[k], v) for k, v in probs.items()}
        rows = {k: summary(c) for k, c in pooled.items()}
        print(f"  (pooled test faces of the {args.seeds} splits; the single stage's fitted temperatures "
              f"{min(temperatures):.3f}-{max(temperatures):.3f}; regional: the ROI's AU code of the posed emotion, Table 5.3)")
        print_rows(rows)
        ratio = pooled["single"].ece / pooled[BASELINE].ece
        print(f"  the single stage's ECE with its temperature / at temperature 1: {ratio:.3f}")
        out["taiwanese"] = {"stages": rows, "temperatures": temperatures, "ece_ratio_single_to_baseline": ratio}
        curves.update({f"taiwanese, {BASELINE}": pooled[BASELINE], "taiwanese, single": pooled["single"],
                       "taiwanese, fusion": pooled["fusion"]})
    elif args.seeds > 0:
        print(f"skipped taiwanese: {taiwanese} is absent (research-only; see ../shared/datasets/README.md)")
    if london.is_dir():
        print(f"== frl_london, the shipped models (never trained on London), {'all' if args.limit is None else 2 * args.limit} "
              "images, neutral and happy posed ==")
        rows = {}
        for points in ("landmarks", "contour"):
            rec = Recognizer(points=points).warm_up()
            truth, probs = london_probabilities(rec, london, args.limit)
            for stage in probs:
                c = calibration(truth[stage], probs[stage])
                rows[f"{rec.model_path.name}, {stage}"] = summary(c)
                if stage == "single":
                    curves[f"frl_london, {rec.model_path.name}"] = c
        print_rows(rows)
        out["frl_london"] = rows
    else:
        print(f"skipped frl_london: {london} is absent")
    if args.figure and curves:
        plot_reliability(curves, args.figure, title="Probability of the answer against its accuracy (unseen persons)")
        print(f"reliability diagram: {args.figure}")
    if args.json:
        write_text_atomically(args.json, json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
