"""Face crops: images that are little more than the face, as another detector or a dataset of
cropped faces gives them.

    .venv/bin/python benchmarks/bench_crops.py [--margins -0.1 -0.05 0 0.15 0.4] [--side 256] [--limit N] [--json out.json]

The Haar cascade needs the head around a face: on a crop it finds the inner face, a fifth
smaller and lower, or none, and every later step reads the wrong part of the face. emrec then
searches again with a replicated border (DetectorOptions.crop_border, emrec.acquisition.detect_faces).

Crops: frl_london's 204 images (Face Research Lab London Set, CC BY 4.0), each cut to a square
around the face the cascade finds on the whole image: its side (1 + 2 x margin) times the box's,
centred on the box's centre across and at 0.6 of its height (so that the chin is in), shrunk to
--side pixels. Margin 0 is a crop to the cascade's own box; dlib's and BlazeFace's boxes are
tighter (about -0.05 and -0.1). For each backend's shipped model (trained on taiwanese only, never
on London), with the bordered search off (crop_border 0) and on (the default), and on the whole
images for reference: the share of images recognised, of the 7-class answers that are the posed
emotion, and of the images where the model's stage scores the posed one of neutral and happy
higher (the issue's neutral vs happy); then the median face_acquisition time per crop.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse
import json
import statistics
import sys
from pathlib import Path

import cv2
import numpy as np

from emrec import Recognizer
from emrec.acquisition import Box, DetectorOptions, crop_padded, detect_faces, equalised_grey
from emrec.atomic import write_text_atomically
from emrec.emotion import published_key
from emrec.errors import StepError
from emrec.imageio import read_image
from emrec.recognizer import default_model_path

from bench_accuracy import SHARED  # noqa: E402  (this folder, the script's own)

SETTINGS = {"no border": DetectorOptions(crop_border=0.0), "bordered search (default)": DetectorOptions()}


def crop(image: np.ndarray, box: Box, margin: float, side: int = 256) -> tuple[np.ndarray, Box]:
    """The square crop of `margin` around the face's box (module docstring), `side` pixels, and
    the box in the crop's pixels (where the face of the whole image lies in it)."""
    half = box.w * (0.5 + margin)
    cx, cy = box.x + box.w / 2, box.y + 0.6 * box.h
    square = Box(int(round(cx - half)), int(round(cy - half)), int(round(2 * half)), int(round(2 * half)))
    region = crop_padded(image, square)
    interpolation = cv2.INTER_AREA if region.shape[0] > side else cv2.INTER_LINEAR
    s = side / square.w
    inside = Box(int(round((box.x - square.x) * s)), int(round((box.y - square.y) * s)), int(round(box.w * s)),
                 int(round(box.h * s)))
    return cv2.resize(region, (side, side), interpolation=interpolation), inside


def london_faces(limit: int = 0) -> list[tuple[np.ndarray, Box, str]] | None:
    """frl_london's images (the first `limit` of each class; 0: all) whose face the cascade finds
    on the whole image: (image, that face's box, "neutral" or "happy"); None without the set."""
    root = SHARED / "frl_london"
    if not root.exists():
        print(f"skipped: {root} not found")
        return None
    faces = []
    for folder, label in (("neutral", "neutral"), ("smiling", "happy")):
        for path in sorted((root / folder).glob("*.jpg"))[: limit or None]:
            image = read_image(path)
            found = detect_faces(equalised_grey(image))
            if found:
                faces.append((image, found[0], label))
    return faces


def score(rec: Recognizer, images: list[tuple[np.ndarray, str]]) -> dict:
    """Recognised share, 7-class and neutral-vs-happy accuracy of the model's stage, the steps
    that refused the others, the median face_acquisition ms."""
    key = published_key(rec.emotion_stage)
    done = seven = two = 0
    times, steps = [], {}
    for image, label in images:
        try:
            r = rec.recognize(image, max_faces=1)
        except StepError as exc:
            steps[exc.step] = steps.get(exc.step, 0) + 1
            continue
        done += 1
        times.append(r.timings_ms["face_acquisition"])
        seven += r.emotion == label
        s = r.scores[key]["emotion"]
        two += (s["happy"] > s["neutral"]) == (label == "happy")
    n = len(images)
    return {"recognised": done / n, "seven_class": seven / n, "neutral_vs_happy": two / n, "failed_steps": steps,
            "face_acquisition_ms": statistics.median(times) if times else None}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--margins", type=float, nargs="+", default=[-0.1, -0.05, 0.0, 0.15, 0.4],
                    help="crop margins around the face's box, shares of its side (0: the box itself)")
    ap.add_argument("--side", type=int, default=256, help="pixels of the square crops")
    ap.add_argument("--points", nargs="+", default=["landmarks", "contour"], choices=["landmarks", "contour"])
    ap.add_argument("--limit", type=int, default=0, help="only the first N images of each class (0: all 102)")
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args()
    if args.side < 64 or args.limit < 0 or any(not -0.25 <= m <= 1 for m in args.margins):
        ap.error("--side must be 64 or more, --limit 0 or more, margins in [-0.25, 1]")
    cv2.setNumThreads(1)
    print(f"command: {' '.join([Path(sys.executable).name, *sys.argv])}")
    faces = london_faces(args.limit)
    if faces is None:
        return 0
    whole = [(image, label) for image, _, label in faces]
    print(f"{len(faces)} London images with a face found on the whole image, cropped to {args.side} px squares")
    out: dict = {"images": len(faces), "side": args.side, "points": {}}
    for points in args.points:
        model = default_model_path(points)
        print(f"\n== {model.name}: recognised / 7-class / neutral vs happy (median face_acquisition ms) ==")
        recs = {name: Recognizer(model, detector=options).warm_up() for name, options in SETTINGS.items()}
        res: dict = {"whole image": score(recs["bordered search (default)"], whole)}
        w = res["whole image"]
        print(f"  {'whole image':14s}{w['recognised']:8.1%}{w['seven_class']:8.1%}{w['neutral_vs_happy']:8.1%}")
        print(f"  {'margin':14s}" + "".join(f"{name:>40s}" for name in SETTINGS))
        for margin in args.margins:
            crops = [(crop(image, box, margin, args.side)[0], label) for image, box, label in faces]
            row = {name: score(rec, crops) for name, rec in recs.items()}
            res[f"margin {margin:g}"] = row
            print(f"  {margin:<14g}" + "".join(
                f"{r['recognised']:13.1%}{r['seven_class']:8.1%}{r['neutral_vs_happy']:8.1%} ({r['face_acquisition_ms'] or 0:5.1f} ms)"
                for r in row.values()), flush=True)
        out["points"][points] = res
    if args.json:
        write_text_atomically(args.json, json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
