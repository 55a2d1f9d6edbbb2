"""Large photos (a phone's 9-12 MP): what their shrinks cost, and that halving first loses nothing.

    .venv/bin/python benchmarks/bench_large.py [--scale 2] [--limit N] [--repeats 5] [--json out.json]

Every stage reads a shrunk copy of the image: the cascade a copy where the smallest face searched
is 24 px, the normalisation the face at 270x300, the expression CNN at 64x64, BlazeFace at 128x128.
OpenCV's area averaging (cv2.INTER_AREA) by a factor that is not whole costs ~3 ns a source pixel:
~30 ms for a 3024x3024 photo's copy for detection alone. From LARGE_SHRINK_PIXELS (2 MP) on,
emrec.acquisition.area_shrink halves first (OpenCV's fast path) and takes the rest in one step;
smaller images, every taiwanese and frl_london one among them, are shrunk in one step as before.
This script compares the two on images over the limit, with each backend's shipped model:

- accuracy: the 204 frl_london images enlarged --scale times (2: 2700x2700, 7.3 MP; bicubic), the
  settings "one step" (LARGE_SHRINK_PIXELS set past every image) and "halving" (the default):
  recognised / 7-class / neutral vs happy (as bench_accuracy.py), and the 19 points' mean error
  against the manual points of the 102 neutral faces (as bench_points.py, the manual points
  scaled alike), with the images at their own size (1350x1350, under the limit: one step either
  way) for reference;
- speed: a 4032x3024 photo (12 MP, made from bench_core's 1024x681 image, bicubic) as a JPEG
  file, read and recognised, the two settings taking turns, median ms per stage over --repeats.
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
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np

from emrec import Recognizer, acquisition
from emrec.atomic import write_text_atomically
from emrec.constants import POINT_BACKENDS
from emrec.emotion import published_key
from emrec.errors import StepError
from emrec.groundtruth import inter_ocular_frl, mpeg4_from_frl, normalised_errors, read_tem
from emrec.points import POINT_IDS
from emrec.recognizer import default_model_path

from bench_accuracy import SHARED  # noqa: E402  (this folder, the script's own)
from bench_core import rafd_sized_image  # noqa: E402

SETTINGS = ("one step", "halving")


@contextmanager
def shrinking(setting: str):
    """The shrinks as `setting` makes them: "one step" raises the limit past every image."""
    limit = acquisition.LARGE_SHRINK_PIXELS
    acquisition.LARGE_SHRINK_PIXELS = limit if setting == "halving" else 1 << 62
    try:
        yield
    finally:
        acquisition.LARGE_SHRINK_PIXELS = limit


def london(limit: int) -> list[tuple[Path, str, np.ndarray | None, float | None]]:
    """(image, posed label, the 19 manual points or None, inter-ocular distance or None)."""
    root = SHARED / "frl_london"
    items = []
    for folder, label in (("neutral", "neutral"), ("smiling", "happy")):
        for p in sorted((root / folder).glob("*.jpg"))[: limit or None]:
            tem = p.with_suffix(".tem")
            frl = read_tem(tem) if tem.exists() else None
            items.append((p, label, None if frl is None else mpeg4_from_frl(frl), None if frl is None else inter_ocular_frl(frl)))
    return items


def enlarged(image: np.ndarray, scale: float) -> np.ndarray:
    return image if scale == 1 else cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_CUBIC)


def accuracy(rec: Recognizer, items, scale: float) -> dict:
    """{row: recognised / 7-class / neutral vs happy of the model's answer and the mean point
    error}: the images at their own size, and enlarged `scale` times with each setting (each image
    read and enlarged once)."""
    runs = {"own size (1350 px)": (1.0, "one step"), **{f"x{scale:g}, {s}": (scale, s) for s in SETTINGS}}
    tally = {row: {"found": 0, "seven": 0, "two": 0, "errors": []} for row in runs}
    for path, label, truth, iod in items:
        image = cv2.imread(str(path))
        large = enlarged(image, scale)
        for row, (factor, setting) in runs.items():
            with shrinking(setting):
                try:
                    r = rec.recognize(image if factor == 1 else large, max_faces=1)
                except StepError:
                    continue
            t = tally[row]
            t["found"] += 1
            t["seven"] += r.emotion == label
            s = r.scores[published_key(rec.emotion_stage)]["emotion"]
            t["two"] += (s["happy"] > s["neutral"]) == (label == "happy")
            if truth is not None:
                # A pixel's centre x of the original is (x + 0.5) * factor - 0.5 of the enlarged one.
                true = (truth + 0.5) * factor - 0.5
                points = np.array([r.points[p] for p in POINT_IDS], np.float64)
                t["errors"].append(normalised_errors(points, true, iod * factor).mean())
    n = len(items)
    return {row: {"images": n, "recognised": t["found"] / n, "seven_class": t["seven"] / n, "neutral_vs_happy": t["two"] / n,
                  "point_error": float(np.mean(t["errors"])) if t["errors"] else None, "point_faces": len(t["errors"])}
            for row, t in tally.items()}


def speed(recs: dict[str, Recognizer], path: Path, repeats: int) -> dict:
    """{setting: {stage: median ms}} for the image file, the settings taking turns."""
    runs: dict = {s: [] for s in SETTINGS}
    for _ in range(repeats):
        for setting in SETTINGS:
            with shrinking(setting):
                t = time.perf_counter()
                r = recs[setting].recognize(path, max_faces=1)
                timings = dict(r.timings_ms, total=(time.perf_counter() - t) * 1e3)
            runs[setting].append(timings)
    return {s: {k: statistics.median(t[k] for t in v) for k in v[0]} for s, v in runs.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scale", type=float, default=2.0, help="frl_london's images enlarged this many times")
    ap.add_argument("--limit", type=int, default=0, help="the first N images of each class (0: all 102)")
    ap.add_argument("--repeats", type=int, default=5, help="timed runs of the 12 MP photo per setting")
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args()
    if not 1 <= args.scale <= 4 or args.limit < 0 or args.repeats < 1:
        ap.error("--scale must be in [1, 4], --limit 0 or more, --repeats 1 or more")
    cv2.setNumThreads(1)
    print(f"command: {' '.join([Path(sys.executable).name, *sys.argv])}")
    out: dict = {"speed": {}, "accuracy": {}}
    with tempfile.TemporaryDirectory() as folder:
        photo = Path(folder) / "photo_4032x3024.jpg"
        cv2.imwrite(str(photo), cv2.resize(cv2.imread(str(rafd_sized_image(Path(folder)))), (4032, 3024),
                                           interpolation=cv2.INTER_CUBIC), [cv2.IMWRITE_JPEG_QUALITY, 92])
        for points in POINT_BACKENDS:
            recs = {s: Recognizer(default_model_path(points)).warm_up() for s in SETTINGS}
            ms = speed(recs, photo, args.repeats)
            out["speed"][points] = ms
            print(f"\n== {default_model_path(points).name}: a 4032x3024 JPEG, read and recognised, median of {args.repeats} (ms) ==")
            print(f"  {'stage':22s}" + "".join(f"{s:>12s}" for s in SETTINGS))
            for stage in ms[SETTINGS[0]]:
                print(f"  {stage:22s}" + "".join(f"{ms[s][stage]:12.1f}" for s in SETTINGS))
            print(f"  ratio halving / one step: {ms['halving']['total'] / ms['one step']['total']:.2f}", flush=True)
    items = london(args.limit) if (SHARED / "frl_london").exists() else []
    if not items:
        print(f"accuracy: skipped, {SHARED / 'frl_london'} not found")
    for points in POINT_BACKENDS if items else ():
        rec = Recognizer(default_model_path(points)).warm_up()
        rows = accuracy(rec, items, args.scale)
        out["accuracy"][points] = rows
        print(f"\n== {default_model_path(points).name}: frl_london ({len(items)} images): recognised / 7-class / "
              f"neutral vs happy / point error (of the neutral faces) ==")
        for name, row in rows.items():
            error = "-" if row["point_error"] is None else f"{row['point_error']:.4f}"
            print(f"  {name:22s}{row['recognised']:8.1%}{row['seven_class']:8.1%}{row['neutral_vs_happy']:8.1%}"
                  f"{error:>9s} ({row['point_faces']} faces)", flush=True)
    if args.json:
        write_text_atomically(args.json, json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
