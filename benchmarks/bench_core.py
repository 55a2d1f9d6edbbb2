"""Benchmark of the core system: accuracy on the thesis setup and time per stage.

    .venv/bin/python benchmarks/bench_core.py [--seeds 5] [--repeats 30] [--json out.json]

Accuracy: Table 6.2 partition 4 (55% of the persons train, 45% test, balanced by emotion,
person-independent) on ../shared/datasets/taiwanese, over --seeds random splits; by distances and
by angles, with the ROI1 / ROI2 AU accuracy and the majority-class baseline.
Speed: one thread, median per stage over --repeats runs on a 1024x681 image (RaFD's size) made
from a Face Research Lab London image, for both feature-point backends, against the contour
pipeline with the thesis's face detection (OpenCV's default detectMultiScale on the full image)
as the baseline of the same run; the three take turns image by image. The thesis: 62.09%, 0.56 s
per image.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from emrec import Recognizer, load_dataset
from emrec.atomic import write_text_atomically
from emrec.acquisition import DetectorOptions
from emrec.datasets import person_split
from emrec.recognizer import sample_image_path

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "datasets"


def rafd_sized_image(folder: Path) -> Path:
    """A 1024x681 colour image with a face, made from a London image (or the shipped sample)."""
    london = SHARED / "frl_london" / "smiling" / "001_08.jpg"
    img = cv2.imread(str(london if london.exists() else sample_image_path()))
    img = cv2.resize(img, (1024, 1024), interpolation=cv2.INTER_AREA)
    img = img[150 : 150 + 681]  # 1024 wide, 681 high, face inside
    path = folder / "rafd_sized_1024x681.jpg"
    cv2.imwrite(str(path), img, [cv2.IMWRITE_JPEG_QUALITY, 92])
    return path


def time_stages(recognizers: dict[str, Recognizer], path: Path, repeats: int) -> dict[str, dict[str, float]]:
    """Median ms per stage of each recognizer, and the quartiles of its total ("total_p25",
    "total_p75"). The recognizers take turns, one image each, so that a change of the machine's
    speed during the run (it is shared) falls on all of them alike and their ratios hold."""
    for rec in recognizers.values():
        rec.recognize(path)  # warm-up: cascade load, first allocations
    runs: dict[str, list[dict[str, float]]] = {name: [] for name in recognizers}
    for _ in range(repeats):
        for name, rec in recognizers.items():
            runs[name].append(rec.recognize(path).timings_ms)
    out = {}
    for name, rs in runs.items():
        out[name] = {k: statistics.median(r[k] for r in rs) for k in rs[0]}
        q = statistics.quantiles([r["total"] for r in rs], n=4)
        out[name].update(total_p25=q[0], total_p75=q[2])
    return out


def accuracy(seeds: int, points: str = "contour", align: bool = False) -> dict | None:
    root = SHARED / "taiwanese"
    if not root.exists():
        print(f"accuracy: skipped, {root} not found (research-only data, not shipped)")
        return None
    ds = load_dataset(root)
    rec = Recognizer(model=None, points=points, align=align)
    t = time.perf_counter()
    features = dict((s.path, p) for s, p in rec.extract_all(ds.samples))
    extract_s = time.perf_counter() - t
    failed = sum(1 for p in features.values() if not hasattr(p, "values"))
    rows, train_times = [], []
    for seed in range(seeds):
        train_idx, test_idx = person_split(ds, 0.55, seed)
        train, test = ds.subset(train_idx), ds.subset(test_idx)
        t = time.perf_counter()
        rec.train(train, features=features, grouped=True, seed=seed, confidence=False)
        train_times.append(time.perf_counter() - t)
        rep = rec.evaluate(test, features=features)
        majority = max(test.counts().values()) / len(test)
        rows.append([rep.evaluations["distances"].accuracy, rep.evaluations["angles"].accuracy,
                     rep.roi_accuracy["distances"]["roi1"], rep.roi_accuracy["distances"]["roi2"],
                     rep.roi_accuracy["angles"]["roi1"], rep.roi_accuracy["angles"]["roi2"], majority])
        print(f"  seed {seed}: train {len(train)} images ({len(set(train.subjects))} persons), test {len(test)}: "
              f"distances {rows[-1][0]:.2%}, angles {rows[-1][1]:.2%}")
    a = np.array(rows)
    names = ["distances", "angles", "roi1_distances", "roi2_distances", "roi1_angles", "roi2_angles", "majority_class"]
    return {
        "images": len(ds), "failed_feature_extraction": failed, "seeds": seeds,
        "feature_extraction_s_per_image": extract_s / len(ds),
        "svm_training_s": statistics.median(train_times),
        "mean": dict(zip(names, a.mean(0).tolist())), "std": dict(zip(names, a.std(0).tolist())),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=5, help="random person splits (0: speed only)")
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--json", help="also write the figures to this file")
    ap.add_argument("--min-faces", type=float, nargs="*", default=(), metavar="SHARE",
                    help="also time the landmark path at these smallest faces (DetectorOptions.min_face_fraction), "
                         "against the default 0.2 in the same run")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    print(f"command: {' '.join([Path(sys.executable).name, *sys.argv])}")
    out: dict = {}

    print("\n== speed: one thread, 1024x681 image, median of", args.repeats, "runs (ms) ==")
    with tempfile.TemporaryDirectory() as tmp:
        img = rafd_sized_image(Path(tmp))
        runs = time_stages({
            "contour": Recognizer(points="contour"),
            "landmarks": Recognizer(points="landmarks"),
            "contour, thesis detection": Recognizer(points="contour", detector=DetectorOptions.thesis()),
        }, img, args.repeats)
    print(f"{'stage':20s}" + "".join(f"{k:>27s}" for k in runs))
    for stage in runs["contour"]:
        print(f"{stage:20s}" + "".join(f"{r.get(stage, 0.0):27.2f}" for r in runs.values()))
    base = runs["contour, thesis detection"]["total"]
    for k in ("contour", "landmarks"):
        print(f"{k}: {runs[k]['total']:.1f} ms per image (quartiles {runs[k]['total_p25']:.1f}-{runs[k]['total_p75']:.1f}; "
              f"target <= 20 ms); the thesis's detectMultiScale arguments "
              f"{base:.1f} ms (ratio {base / runs[k]['total']:.2f}x); the thesis's 560 ms (ratio {560 / runs[k]['total']:.1f}x)")
    out["speed_ms"] = runs
    if args.min_faces:
        print(f"\n== the smallest face searched: landmark path, median of {args.repeats} runs (ms) ==")
        with tempfile.TemporaryDirectory() as tmp:
            img = rafd_sized_image(Path(tmp))
            shares = [DetectorOptions.min_face_fraction, *args.min_faces]
            by_share = time_stages({f"{m:g}": Recognizer(points="landmarks", detector=DetectorOptions(min_face_fraction=m))
                                    for m in shares}, img, args.repeats)
        default = by_share[f"{shares[0]:g}"]
        for name, r in by_share.items():
            print(f"min_face {name:>5s}: face_acquisition {r['face_acquisition']:6.2f} ms "
                  f"({r['face_acquisition'] / default['face_acquisition']:.2f}x the default's), "
                  f"total {r['total']:6.2f} ms ({r['total'] / default['total']:.2f}x)")
        out["min_face_ms"] = by_share

    for points, align in (("contour", False), ("landmarks", True)):
        if args.seeds <= 0:
            break
        print(f"\n== accuracy, {points} points{' (aligned)' if align else ''}: taiwanese, person-independent 55/45 "
              f"(Table 6.2 partition 4), {args.seeds} seeds ==")
        acc = accuracy(args.seeds, points, align)
        if not acc:
            break
        m, s = acc["mean"], acc["std"]
        print(f"emotion by distances {m['distances']:.2%} +- {s['distances']:.2%} (target >= 40%; thesis 62.09% on RaFD)")
        print(f"emotion by angles    {m['angles']:.2%} +- {s['angles']:.2%}")
        print(f"AU accuracy, distances: ROI1 {m['roi1_distances']:.2%}, ROI2 {m['roi2_distances']:.2%}; "
              f"angles: ROI1 {m['roi1_angles']:.2%}, ROI2 {m['roi2_angles']:.2%}")
        print(f"majority-class baseline {m['majority_class']:.2%}; feature extraction failed on "
              f"{acc['failed_feature_extraction']} of {acc['images']} images (scored as errors)")
        print(f"feature extraction {acc['feature_extraction_s_per_image'] * 1000:.1f} ms per image (256x256); "
              f"SVM training (5 SVMs, grid search, 10 person-grouped folds) {acc['svm_training_s']:.1f} s")
        out[f"accuracy_{points}"] = acc
    if args.json:
        write_text_atomically(args.json, json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
