"""How well can the single stage's features tell London's neutral faces from its smiling ones at all?

    .venv/bin/python benchmarks/bench_london_ceiling.py [--folds 5] [--repeats 3] [--json out.json]

A diagnostic of the neutral-vs-happy target (docs/accuracy.md, "Thirteenth session"), not a
model: the shipped models are never trained on frl_london. Here throw-away two-class models are,
to learn whether the features themselves hold the difference:

- frl_london, trained on frl_london: person-grouped folds over its 102 persons (each has one
  neutral and one smiling image, so no person is in a fold's training and test part); per fold the
  single stage's training as `emrec train` does it (emrec.emotion: the shape-free template from the
  training faces, the faces and their mirror images, block-scaled features, the linear SVM of
  SINGLE_C), on all its blocks together and on each block alone; the accuracy pooled over the
  folds, the mean and spread over --repeats random fold assignments.
- taiwanese, the same on its neutral and happy images (skipped where the research-only set is
  absent): how well the features tell a posed smile from a neutral face in their own population.
- the shipped default model on frl_london (never trained on it), as bench_accuracy.py scores it.

If the London-trained figure is no higher than the shipped model's, the target is not held back by
the training data's population but by what the features see in these faces.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np
from sklearn.model_selection import StratifiedGroupKFold

from bench_accuracy import SHARED, london
from emrec import Recognizer, load_dataset
from emrec import emotion
from emrec.atomic import write_text_atomically
from emrec.datasets import group_labels
from emrec.errors import StepError
from emrec.recognizer import default_model_path

LABELS = ("neutral", "happy")


def canonical_faces(samples, rec: Recognizer) -> tuple[list, np.ndarray, np.ndarray]:
    """The canonical faces of the neutral and happy samples, their labels and persons (faces whose
    extraction fails are left out and counted)."""
    faces, labels, persons, failed = [], [], [], 0
    wanted = [s for s in samples if s.emotion in LABELS]
    for s, group in zip(wanted, group_labels(wanted)):
        try:
            faces.append(rec.parameters(s.path, canonical=True).canonical)
        except StepError as exc:
            print(f"  left out: {exc}")
            failed += 1
            continue
        labels.append(s.emotion)
        persons.append(group)
    print(f"  {len(faces)} faces ({failed} failed)", flush=True)
    return faces, np.array(labels), np.array(persons)


def in_domain(faces, labels, persons, folds: int, seed: int) -> dict[str, float]:
    """Pooled person-grouped cross-validated two-class accuracy, all blocks and each block alone."""
    blocks = emotion.single_blocks(len(faces[0].points))
    hits = {name: 0 for name in ("all", *blocks)}
    cv = StratifiedGroupKFold(n_splits=folds, shuffle=True, random_state=seed)
    for train, test in cv.split(labels, labels, persons):
        train_faces = [faces[i] for i in train]
        template = emotion.single_template(train_faces, blocks)
        table = emotion.single_table(train_faces, blocks, template)
        test_table = emotion.single_table([faces[i] for i in test], blocks, template, mirrored=False)
        y = np.concatenate([labels[train], labels[train]])
        for name in hits:
            chosen = blocks if name == "all" else (name,)
            idx = [blocks.index(b) for b in chosen]
            svm = emotion.fit_blocks([table[i] for i in idx], chosen, y).svc
            hits[name] += int((svm.predict(np.hstack([test_table[i] for i in idx])) == labels[test]).sum())
    return {name: h / len(labels) for name, h in hits.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--folds", type=int, default=5, help="person-grouped folds (at least 2)")
    ap.add_argument("--repeats", type=int, default=3, help="random fold assignments (at least 1)")
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args()
    if args.folds < 2 or args.repeats < 1:
        ap.error("--folds must be 2 or more, --repeats 1 or more")
    cv2.setNumThreads(1)
    print(f"command: {' '.join([Path(sys.executable).name, *sys.argv])}")
    rec = Recognizer(points="landmarks")  # the default model's extraction: landmarks, aligned
    out: dict = {}
    for name in ("frl_london", "taiwanese"):
        root = SHARED / name
        if not root.exists():
            print(f"\n{name}: skipped, {root} not found")
            continue
        print(f"\n== {name}: neutral vs happy, trained on {name} itself, {args.folds} person-grouped folds, "
              f"{args.repeats} repeats ==", flush=True)
        faces = canonical_faces(load_dataset(root).samples, rec)
        runs = [in_domain(*faces, args.folds, seed) for seed in range(args.repeats)]
        res = {block: {"mean": float(np.mean([r[block] for r in runs])), "std": float(np.std([r[block] for r in runs]))}
               for block in runs[0]}
        for block, acc in res.items():
            print(f"  {block:18s} {acc['mean']:.1%} +- {acc['std']:.1%}")
        out[name] = res
    shipped = london(default_model_path())
    if shipped is not None:
        print(f"\n== frl_london: the shipped default model ({shipped['model']}, trained on taiwanese only) ==")
        print(f"  neutral vs happy {shipped['neutral_vs_happy']['single']:.1%} "
              f"({len(shipped['failed'])} of {shipped['images']} failed, scored as errors)")
        out["shipped_default_on_frl_london"] = shipped["neutral_vs_happy"]["single"]
    if args.json:
        write_text_atomically(args.json, json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
