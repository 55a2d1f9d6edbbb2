"""Rotation alignment benchmark: the 19 points and the emotion on faces rotated in the image plane.

    PYTHONPATH=$PWD python benchmarks/bench_rotation.py [--limit N] [--angles 0,1,5,10,15,25] [--json out.json]

Each frl_london image is rotated in memory (emrec.groundtruth.rotated: cv2.warpAffine about the
image centre, borders replicated) by each angle, the sign alternating by image (even images of the
sorted list counter-clockwise on screen, odd ones clockwise), and its manual points with the same
matrix. For each backend, with the rotation alignment off and on (Recognizer(points=...,
align=...), the backend's shipped model):

- points, on the 102 delineated neutral faces (as bench_points: error / inter-ocular distance, a
  failed image or a chosen face that is not the annotated one counts as not found, and as above
  0.10): share of faces found, mean NME of the measured faces, share of all faces < 0.10;
- emotion, on the 204 neutral / smiling images: the share whose emotion (Result.emotion: the
  answer of the model's emotion stage, the single-phase one for the shipped models) is the same as on the unrotated image with the same recognizer, of the
  images recognised unrotated (a failure at an angle counts as changed); and the share of all
  images recognised as their label (neutral, happy).

--taiwanese-every N: also the emotion alone (as above; taiwanese has no manual points) of every
Nth taiwanese image (another population, research-only, read in place, skipped where absent),
with the default model; it was trained on these faces, so "as unrotated" is the measure.
--backends "" runs that alone.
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

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_points import SHARED, frl_items, locate  # noqa: E402

from emrec import Recognizer, load_dataset  # noqa: E402
from emrec.atomic import write_text_atomically  # noqa: E402
from emrec.errors import StepError  # noqa: E402
from emrec.groundtruth import rotated  # noqa: E402
from emrec.constants import POINT_BACKENDS  # noqa: E402

#: 1 degree is the noise floor: it changes the Haar box and the pixels a little, the tilt hardly.
ANGLES = (0.0, 1.0, 5.0, 10.0, 15.0, 25.0)
#: The labels of frl_london's two folders.
LABELS = {"neutral": "neutral", "smiling": "happy"}


def signed(angle: float, index: int) -> float:
    return angle if index % 2 == 0 or not angle else -angle


def emotion(rec: Recognizer, analysis) -> str:
    return rec.classify(analysis.parameters).emotion


def run(rec: Recognizer, items, smiling: list[Path], angles) -> dict:
    """{angle: figures} of one recognizer; emotions of every image per angle (None: failed)."""
    n = len(items)
    emotions: dict[float, dict[str, str | None]] = {a: {} for a in angles}
    points: dict[float, dict] = {}
    t = time.perf_counter()
    for i, (path, truth, iod) in enumerate(items):
        img = cv2.imread(str(path))
        for angle in angles:
            deg = signed(angle, i)
            image, true_pts = rotated(img, truth, deg) if deg else (img, truth)
            a, result = locate(rec, image, path.name, true_pts, iod)
            p = points.setdefault(angle, {"errors": [], "failures": []})
            if a is None:
                p["failures"].append(dict(result, degrees=deg))
                emotions[angle][f"neutral/{path.name}"] = _emotion_of(rec, image)  # the emotion needs no annotated face
            else:
                p["errors"].append(float(result.mean()))
                emotions[angle][f"neutral/{path.name}"] = emotion(rec, a)
    for angle, found in _turned_emotions(rec, smiling, angles).items():
        emotions[angle].update({f"smiling/{path.name}": e for path, e in found.items()})
    labels = {k: LABELS[k.split("/")[0]] for k in emotions[angles[0]]}
    out = {}
    for angle in angles:
        e = np.array(points[angle]["errors"])
        out[angle] = {
            "n_images": n, "found": len(e) / n if n else None,
            "mean_nme": float(e.mean()) if len(e) else None,
            "share_below_0.10": float(np.sum(e < 0.10) / n) if n else None,
            "n_emotion_images": len(emotions[angle]),
            **_emotion_shares(emotions[angle], emotions[angles[0]], labels),
            "failures": points[angle]["failures"],
        }
    out["seconds"] = time.perf_counter() - t
    return out


def run_emotions(rec: Recognizer, samples, angles) -> dict:
    """{angle: figures} of one recognizer on labelled images without points ((path, label) pairs,
    the sign alternating as above): the share answered as unrotated and as labelled."""
    t = time.perf_counter()
    emotions = _turned_emotions(rec, [path for path, _ in samples], angles)
    labels = dict(samples)
    out = {angle: {"n_images": len(samples), "found": sum(v is not None for v in em.values()) / len(em) if em else None,
                   **_emotion_shares(em, emotions[angles[0]], labels)}
           for angle, em in emotions.items()}
    out["seconds"] = time.perf_counter() - t
    return out


def _turned_emotions(rec: Recognizer, paths: list[Path], angles) -> dict[float, dict[Path, str | None]]:
    """{angle: {path: emotion, None where a step failed}} of images without points, each turned by
    its signed angle."""
    emotions: dict[float, dict[Path, str | None]] = {a: {} for a in angles}
    for i, path in enumerate(paths):
        img = cv2.imread(str(path))
        for angle in angles:
            deg = signed(angle, i)
            emotions[angle][path] = _emotion_of(rec, rotated(img, np.zeros((0, 2)), deg)[0] if deg else img)
    return emotions


def _emotion_shares(em: dict, base: dict, labels: dict) -> dict:
    """The images recognised unrotated (base), the share of them answered as unrotated, and the
    share of all answered as labelled; em, base and labels keyed alike."""
    recognised = [k for k, v in base.items() if v is not None]
    return {"n_recognised_unrotated": len(recognised),
            "emotion_same": sum(em[k] == base[k] for k in recognised) / len(recognised) if recognised else None,
            "emotion_correct": sum(v == labels[k] for k, v in em.items()) / len(em) if em else None}


def _emotion_of(rec: Recognizer, image) -> str | None:
    try:
        return emotion(rec, rec.analyse(image))
    except StepError:
        return None


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.3f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--backends", default=",".join(POINT_BACKENDS),
                    help="comma-separated: contour,landmarks (empty: none, with --taiwanese-every)")
    ap.add_argument("--angles", default=",".join(f"{a:g}" for a in ANGLES),
                    help="comma-separated degrees (0, the reference of 'emotion as unrotated', is run where not given)")
    ap.add_argument("--limit", type=int, default=0, help="only the first N persons (0: all 102)")
    ap.add_argument("--taiwanese-every", type=int, default=0, metavar="N",
                    help="also the emotion of every Nth taiwanese image (another population; no points), "
                         "the default model only (0: not run)")
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    print(f"command: {' '.join([Path(sys.executable).name, *sys.argv])}")
    angles = [float(a) for a in args.angles.split(",")]
    angles = [0.0, *(a for a in angles if a != 0.0)]  # the reference first: run() compares with angles[0]
    root = SHARED / "frl_london"
    backends = [b for b in args.backends.split(",") if b]  # "": taiwanese alone
    if not root.exists():
        print(f"frl_london: skipped, {root} not found")
        backends = []
    items = frl_items(root)[: args.limit or None] if backends else []
    smiling = [root / "smiling" / p.name.replace("_03.jpg", "_08.jpg") for p, _, _ in items]
    smiling = [p for p in smiling if p.exists()]
    results: dict[str, dict] = {}
    for backend in backends:
        for align in (False, True):
            key = f"{backend} align={'on' if align else 'off'}"
            results[key] = run(Recognizer(points=backend, align=align), items, smiling, angles)
            print(f"{key}: {results[key]['seconds']:.1f} s", flush=True)

    tw = None
    if args.taiwanese_every:
        taiwanese = SHARED / "taiwanese"
        if taiwanese.exists():
            samples = [(Path(s.path), s.emotion) for s in load_dataset(taiwanese).samples][:: args.taiwanese_every]
            tw = run_emotions(Recognizer(), samples, angles)
            print(f"taiwanese (every {args.taiwanese_every}th image, the default model): {tw['seconds']:.1f} s", flush=True)
        else:
            print(f"taiwanese: skipped, {taiwanese} not found (research-only data, not shipped)")

    if results:
        print(f"\n== {len(items)} delineated neutral faces (points), {len(items) + len(smiling)} neutral + smiling images"
              " (emotion); angle sign alternating by image ==")
        print("| backend | align | degrees | faces found | mean NME | faces < 0.10 | emotion as unrotated | emotion correct |")
        print("|---|---|---:|---:|---:|---:|---:|---:|")
    for key, r in results.items():
        backend, align = key.split(" align=")
        for angle in angles:
            f = r[angle]
            print(f"| {backend} | {align} | {'±' if angle else ''}{angle:g} | {_fmt(f['found'])} | {_fmt(f['mean_nme'])} | "
                  f"{_fmt(f['share_below_0.10'])} | {_fmt(f['emotion_same'])} | {_fmt(f['emotion_correct'])} |")
    if tw is not None:
        print(f"\n== taiwanese, every {args.taiwanese_every}th image ({tw[angles[0]]['n_images']}), the default model"
              " (landmarks, aligned); angle sign alternating by image ==")
        print("| degrees | faces found | emotion as unrotated | emotion correct |")
        print("|---:|---:|---:|---:|")
        for angle in angles:
            f = tw[angle]
            print(f"| {'±' if angle else ''}{angle:g} | {_fmt(f['found'])} | {_fmt(f['emotion_same'])} | {_fmt(f['emotion_correct'])} |")
    for key, r in results.items():
        base = r[angles[0]]
        print(f"\n{key}: emotion recognised on {base['n_recognised_unrotated']} of {base['n_emotion_images']} unrotated images")
        for angle in angles:
            fails = r[angle]["failures"]
            if fails:
                print(f"  {angle:g} deg: {len(fails)} points failures: "
                      + ", ".join(f"{x['file']} ({x['degrees']:+g}: {x['step']}: {x['reason'][:40]})" for x in fails[:6])
                      + (" ..." if len(fails) > 6 else ""))
    if args.json:
        write_text_atomically(args.json, json.dumps({"command": sys.argv, "results": {
            k: {str(a): v for a, v in r.items()} for k, r in {**results, **({"taiwanese": tw} if tw else {})}.items()}},
            indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
