"""Accuracy of every emotion stage, person-independent, and on people of another population.

    .venv/bin/python benchmarks/bench_accuracy.py [--seeds 10] [--lopo] [--points contour landmarks] [--json out.json]

- taiwanese, the thesis setup (Table 6.2 partition 4): 55% of the persons train, 45% test,
  balanced by emotion, over --seeds random splits; per backend (contour; landmarks, aligned) the
  emotion accuracy of each stage (the thesis's by distances and by angles, fusion, single; see
  emrec/emotion.py) and the AU accuracy per ROI.
- --lopo: leave-one-person-out (29 folds), C and gamma searched once on all images (person-grouped
  folds) and kept for every fold; the pooled accuracy per stage.
- frl_london, neutral vs happy: the shipped models (trained on taiwanese only; never on London) on
  all 204 images: the share whose 7-class emotion is the posed one, and the share where the model
  scores the posed one of the two (neutral, happy) higher than the other. Images where a step
  fails count as wrong.
The trainings here don't fit the single stage's confidence (Recognizer.train(confidence=False)):
it changes no answer, and benchmarks/bench_confidence.py measures it.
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

import cv2
import numpy as np

from emrec import Recognizer, load_dataset
from emrec.atomic import write_text_atomically
from emrec.datasets import person_split
from emrec.emotion import published_key
from emrec.errors import StepError
from emrec.facs import ROI_CODES
from emrec.recognizer import default_model_path

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "datasets"
ANSWERS = ("distances", "angles", "fusion", "single")
ALIGN = {"contour": False, "landmarks": True}


def splits(ds, features, rec: Recognizer, seeds: int) -> dict:
    rows = []
    for seed in range(seeds):
        train_idx, test_idx = person_split(ds, 0.55, seed)
        rec.train(ds.subset(train_idx), features=features, grouped=True, seed=seed, confidence=False)
        rep = rec.evaluate(ds.subset(test_idx), features=features)
        row = {k: rep.evaluations[k].accuracy for k in ANSWERS}
        row.update({f"au_{kind}_{roi}": acc for kind, per_roi in rep.roi_accuracy.items() for roi, acc in per_roi.items()})
        rows.append(row)
        print(f"  seed {seed}: " + ", ".join(f"{k} {row[k]:.2%}" for k in ANSWERS), flush=True)
    keys = rows[0].keys()
    return {"mean": {k: float(np.mean([r[k] for r in rows])) for k in keys},
            "std": {k: float(np.std([r[k] for r in rows])) for k in keys}, "seeds": seeds}


def leave_one_person_out(ds, features, rec: Recognizer) -> dict:
    rec.train(ds, features=features, grouped=True, confidence=False)
    fixed = {name: (svm.C, svm.gamma) for name, svm in rec.model.svms.items() if name not in ("fusion", "single")}
    persons = sorted(set(ds.subjects))
    hits = {k: 0 for k in ANSWERS}
    n = 0
    for i, person in enumerate(persons):
        test = [j for j, s in enumerate(ds.samples) if s.subject == person]
        train = [j for j, s in enumerate(ds.samples) if s.subject != person]
        rec.train(ds.subset(train), features=features, grouped=True, fixed_parameters=fixed, confidence=False)
        rep = rec.evaluate(ds.subset(test), features=features)
        for k in ANSWERS:
            hits[k] += rep.evaluations[k].accuracy * len(test)
        for kind, per_roi in rep.roi_accuracy.items():
            for roi, acc in per_roi.items():
                hits[f"au_{kind}_{roi}"] = hits.get(f"au_{kind}_{roi}", 0) + acc * len(test)
        n += len(test)
        print(f"  {i + 1}/{len(persons)} {person}: " + ", ".join(f"{k} {rep.evaluations[k].accuracy:.0%}" for k in ANSWERS), flush=True)
    return {k: v / n for k, v in hits.items()} | {"persons": len(persons), "images": n}


def london(model_path: Path) -> dict | None:
    root = SHARED / "frl_london"
    if not root.exists():
        print(f"london: skipped, {root} not found")
        return None
    rec = Recognizer(model_path)
    stage = rec.emotion_stage
    images = [(p, "neutral") for p in sorted((root / "neutral").glob("*.jpg"))] + \
             [(p, "happy") for p in sorted((root / "smiling").glob("*.jpg"))]
    seven = {k: 0 for k in ANSWERS}
    two = {k: 0 for k in ANSWERS}
    au = {}  # AU accuracy per kind and ROI: the codes of Table 5.3 of the posed emotion
    failed, predicted = [], {}
    for path, label in images:
        try:
            r = rec.recognize(path)
        except StepError as exc:
            failed.append(f"{path.name}: {exc.step}: {exc.reason}")
            continue
        for k in ANSWERS:
            if k not in r.emotions:
                continue
            seven[k] += r.emotions[k] == label
            s = r.scores[k]["emotion"]
            two[k] += (s["happy"] > s["neutral"]) == (label == "happy")
        for kind, codes in r.au_codes.items():
            for roi, code in codes.items():
                au[f"{kind}_{roi}"] = au.get(f"{kind}_{roi}", 0) + (code == ROI_CODES[roi][label])
        predicted.setdefault(label, []).append(r.emotion)
    n = len(images)
    return {"model": model_path.name, "emotion_stage": stage, "images": n, "failed": failed,
            "seven_class": {k: v / n for k, v in seven.items()}, "neutral_vs_happy": {k: v / n for k, v in two.items()},
            "au_accuracy": {k: v / n for k, v in au.items()},
            "predicted": {lab: {e: v.count(e) for e in sorted(set(v))} for lab, v in predicted.items()},
            "published": published_key(stage)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=10, help="random person splits (0: frl_london only)")
    ap.add_argument("--lopo", action="store_true", help="also leave-one-person-out (landmarks only unless --points says)")
    ap.add_argument("--points", nargs="+", default=["contour", "landmarks"], choices=list(ALIGN))
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    print(f"command: {' '.join([Path(sys.executable).name, *sys.argv])}")
    out: dict = {}
    root = SHARED / "taiwanese"
    if args.seeds < 0:
        ap.error("--seeds must be 0 or more")
    if args.seeds == 0:
        print("taiwanese: skipped (--seeds 0)")
    elif root.exists():
        ds = load_dataset(root)
        for points in args.points:
            rec = Recognizer(model=None, points=points, align=ALIGN[points])
            t = time.perf_counter()
            features = dict((s.path, p) for s, p in rec.extract_all(ds.samples))
            failed = sum(isinstance(p, StepError) for p in features.values())
            print(f"\n== {points} points{' (aligned)' if ALIGN[points] else ''}: taiwanese 55/45 by person, "
                  f"{args.seeds} seeds ({failed} of {len(ds)} images fail feature extraction, scored as errors; "
                  f"extraction {time.perf_counter() - t:.0f} s) ==", flush=True)
            res = {"failed": failed, "splits": splits(ds, features, rec, args.seeds)}
            m, s = res["splits"]["mean"], res["splits"]["std"]
            for k in ANSWERS:
                print(f"  {k:10s} {m[k]:.2%} +- {s[k]:.2%}")
            print("  AU accuracy: " + ", ".join(f"{k[3:]} {m[k]:.2%}" for k in m if k.startswith("au_")))
            if args.lopo and (points == "landmarks" or len(args.points) == 1):
                print(f"\n== {points}: leave-one-person-out ==", flush=True)
                res["lopo"] = leave_one_person_out(ds, features, rec)
                print("  pooled: " + ", ".join(f"{k} {res['lopo'][k]:.2%}" for k in ANSWERS))
                print("  AU accuracy: " + ", ".join(f"{k[3:]} {v:.2%}" for k, v in res["lopo"].items() if k.startswith("au_")))
            out[points] = res
    else:
        print(f"taiwanese: skipped, {root} not found (research-only data, not shipped)")
    print("\n== frl_london neutral vs happy, shipped models (trained on taiwanese only) ==")
    for path in (default_model_path("contour"), default_model_path("landmarks")):
        res = london(path)
        if res is None:
            break
        default = " (the default model)" if path == default_model_path() else ""
        print(f"  {res['model']}{default} (stage {res['emotion_stage']}): failed {len(res['failed'])} of {res['images']}")
        for k in ANSWERS:
            if k in res["seven_class"]:
                print(f"    {k:10s} 7-class {res['seven_class'][k]:.1%}, neutral-vs-happy {res['neutral_vs_happy'][k]:.1%}")
        print("    AU accuracy: " + ", ".join(f"{k} {v:.1%}" for k, v in res["au_accuracy"].items()))
        print(f"    published answer per posed label: {res['predicted']}")
        out.setdefault("london", {})[res["model"]] = res
    if args.json:
        write_text_atomically(args.json, json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
