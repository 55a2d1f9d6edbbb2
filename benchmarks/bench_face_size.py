"""Small faces: how the shipped models read a face of a given size, as a camera sees a person further away.

    .venv/bin/python benchmarks/bench_face_size.py [--sides 32 40 48 56 64 80 96 128] [--limit N] [--json out.json]

frl_london's 204 images (Face Research Lab London Set, CC BY 4.0), each shrunk so that the face the
Haar cascade finds on the whole image is --sides pixels, and placed with its surroundings in the
middle of a 640x480 grey frame (a person a few metres from a VGA camera: a face of ~60 px at 3 m
with a 60 degree lens). Recognised with the smallest face searched at 0.05 of the shorter side (24
px, the cascade's window); for each backend's shipped model (trained on taiwanese only, never on
London): the share of images recognised, of the 7-class answers that are the posed emotion, and of
the images where the model's stage scores the posed one of neutral and happy higher; then the
steps that refused the others (faces under constants.MIN_FACE_SIZE are refused by the
normalisation).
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

from emrec import Recognizer, constants
from emrec.acquisition import DetectorOptions
from emrec.atomic import write_text_atomically
from emrec.recognizer import default_model_path

from bench_crops import london_faces, score  # noqa: E402  (this folder, the script's own)

FRAME = (480, 640)
BACKGROUND = 120


def placed(image: np.ndarray, box, side: int) -> np.ndarray:
    """The image shrunk so that `box` is `side` pixels, its face in the middle of a 640x480 frame."""
    s = side / box.w
    small = cv2.resize(image, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
    frame = np.full((*FRAME, 3), BACKGROUND, np.uint8)
    x0 = FRAME[1] // 2 - int((box.x + box.w / 2) * s)
    y0 = FRAME[0] // 2 - int((box.y + box.h / 2) * s)
    h, w = small.shape[:2]
    xs, ys = max(0, -x0), max(0, -y0)
    xe, ye = min(w, FRAME[1] - x0), min(h, FRAME[0] - y0)
    frame[y0 + ys:y0 + ye, x0 + xs:x0 + xe] = small[ys:ye, xs:xe]
    return frame


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sides", type=int, nargs="+", default=[32, 40, 48, 56, 64, 80, 96, 128],
                    help="face sizes (the Haar box's side, pixels)")
    ap.add_argument("--points", nargs="+", default=["landmarks", "contour"], choices=["landmarks", "contour"])
    ap.add_argument("--limit", type=int, default=0, help="only the first N images of each class (0: all 102)")
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args()
    if args.limit < 0 or any(not 24 <= s <= 400 for s in args.sides):
        ap.error("--limit must be 0 or more, the sides 24-400 px")
    cv2.setNumThreads(1)
    print(f"command: {' '.join([Path(sys.executable).name, *sys.argv])}")
    faces = london_faces(args.limit)
    if faces is None:
        return 0
    limit = constants.MIN_FACE_SIZE
    print(f"{len(faces)} London faces placed in a {FRAME[1]}x{FRAME[0]} frame; the normalisation's smallest face "
          f"(constants.MIN_FACE_SIZE) {limit} px")
    out: dict = {"images": len(faces), "min_face_size": limit, "points": {}}
    detector = DetectorOptions(min_face_fraction=0.05)
    for points in args.points:
        rec = Recognizer(default_model_path(points), detector=detector).warm_up()
        print(f"\n== {default_model_path(points).name}: recognised / 7-class / neutral vs happy ==")
        rows = {}
        for side in args.sides:
            row = score(rec, [(placed(image, box, side), label) for image, box, label in faces])
            rows[str(side)] = row
            below = " (under the limit)" if side < limit else ""
            print(f"  face {side:3d} px{below:18s}{row['recognised']:8.1%}{row['seven_class']:8.1%}"
                  f"{row['neutral_vs_happy']:8.1%}  refused: {row['failed_steps'] or 'none'}", flush=True)
        out["points"][points] = rows
    if args.json:
        write_text_atomically(args.json, json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
