"""Several faces in one image, one of them masked: which detector finds which face, at what cost.

    .venv/bin/python benchmarks/bench_groups.py [--size 3] [--limit N] [--repeats 30] [--json out.json]

First the size below which BlazeFace misses faces (blazeface.SMALLEST_SHARE, where its windows
start). The thesis recognises the closest face of an image (Algorithm 2); emrec recognises every face
the detector finds (Recognizer.recognize, `emrec recognize --all-faces`), and the Haar cascade
misses a masked face (docs/occlusion.md). The fallback detector (emrec.blazeface) looks only
where the cascade found no face, so a masked person beside others is missed unless both
detectors run (DetectorOptions.both_detectors, `--both-detectors`).

Group images: frl_london's 204 faces (Face Research Lab London Set, CC BY 4.0), each shrunk to a
400x400 tile, --size tiles side by side (1200x400 for 3); in every group the middle face wears the
surgical mask bench_occlusion.py draws (placed by dlib's landmarks on the unmasked face), and
the same groups unmasked. For each detection setting (the cascade alone, the default, both
detectors) the share of the faces found (a box centred in the face's tile), boxes beyond one a
tile, and the median time to recognise every face of a group image; then the time per image on
bench_core.py's 1024x681 one-face image, default and both detectors taking turns.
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

from emrec import Recognizer, blazeface
from emrec.acquisition import DetectorOptions, detect_faces
from emrec.atomic import write_text_atomically
from emrec.errors import StepError
from emrec.imageio import read_image

from bench_accuracy import SHARED  # noqa: E402  (this folder, the script's own)
from bench_core import rafd_sized_image, time_stages  # noqa: E402
from bench_occlusion import mask, placements  # noqa: E402

TILE = 400
SETTINGS = {
    "cascade alone": DetectorOptions(fallback=False),
    "default (fallback where none)": DetectorOptions(),
    "both detectors": DetectorOptions(both_detectors=True),
}


def groups(paths: list[Path], size: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(unmasked, middle face masked) group images of `size` tiles, from consecutive images whose
    landmarks were found (the mask is placed by them)."""
    marks = placements([str(p) for p in paths])
    usable = [p for p in paths if not isinstance(marks[str(p)], StepError)]
    out = []
    for i in range(0, len(usable) - size + 1, size):
        tiles, masked = [], []
        for k, p in enumerate(usable[i:i + size]):
            img = read_image(str(p))
            shown = mask(img, marks[str(p)]) if k == size // 2 else img
            tiles.append(cv2.resize(img, (TILE, TILE), interpolation=cv2.INTER_AREA))
            masked.append(cv2.resize(shown, (TILE, TILE), interpolation=cv2.INTER_AREA))
        out.append((np.hstack(tiles), np.hstack(masked)))
    return out


def smallest_face(paths: list[Path], shares=(0.3, 0.2, 0.16, 0.15, 0.12, 0.1)) -> dict[str, float]:
    """The share of faces BlazeFace finds (emrec.blazeface, one run on the whole square) with the
    face's Haar box at each share of a 1000 px grey square's side: the basis of SMALLEST_SHARE."""
    faces = []
    for p in paths:
        grey = cv2.cvtColor(read_image(str(p)), cv2.COLOR_BGR2GRAY)
        boxes = detect_faces(cv2.equalizeHist(grey))
        if boxes:
            faces.append((grey, boxes[0]))
    out = {}
    for share in shares:
        found = 0
        for grey, box in faces:
            scale = share * 1000 / box.w
            small = cv2.resize(grey, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
            square = np.full((1000, 1000), 110, np.uint8)  # the face's centre at the square's
            ox, oy = int(500 - (box.x + box.w / 2) * scale), int(500 - (box.y + box.h / 2) * scale)
            x0, y0 = max(0, ox), max(0, oy)
            x1, y1 = min(1000, ox + small.shape[1]), min(1000, oy + small.shape[0])
            square[y0:y1, x0:x1] = small[y0 - oy:y1 - oy, x0 - ox:x1 - ox]
            found += any(abs(d.keypoints[:2].mean(axis=0)[0] - 500) < share * 500 for d in blazeface.detect(square))
        out[f"{share:g}"] = found / len(faces)
    return out


def count(rec: Recognizer, images: list[np.ndarray], size: int) -> dict:
    """Faces found per tile position, boxes beyond one a tile, and ms per image."""
    found = np.zeros(size, int)
    extra, times, detectors = 0, [], {"haar": 0, "blazeface": 0}
    for img in images:
        t = time.perf_counter()
        try:
            faces = rec.recognize(img).faces
        except StepError:
            faces = []
        times.append((time.perf_counter() - t) * 1000.0)
        tiles = [int((f.face["box"][0] + f.face["box"][2] / 2) // TILE) for f in faces]
        for k in set(tiles):
            found[k] += 1
        extra += len(tiles) - len(set(tiles))
        for f in faces:
            detectors[f.face["detector"]] = detectors.get(f.face["detector"], 0) + 1
    return {"found_per_position": (found / len(images)).tolist(), "extra_boxes": extra,
            "detectors": detectors, "ms_per_image": statistics.median(times)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=int, default=3, help="faces a group, side by side (odd: the middle one masked)")
    ap.add_argument("--limit", type=int, default=0, help="only the first N frl_london images (0: all 204)")
    ap.add_argument("--repeats", type=int, default=30, help="runs of the one-face image's timing")
    ap.add_argument("--sizes", type=int, default=60, help="faces placed at each size of the smallest-face check")
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args()
    if args.size < 2 or args.limit < 0 or args.repeats < 1 or args.sizes < 1:
        ap.error("--size must be 2 or more, --limit 0 or more, --repeats and --sizes 1 or more")
    cv2.setNumThreads(1)
    print(f"command: {' '.join([Path(sys.executable).name, *sys.argv])}")
    root = SHARED / "frl_london"
    if not root.exists():
        print(f"skipped: {root} not found")
        return 0
    paths = sorted((root / "neutral").glob("*.jpg")) + sorted((root / "smiling").glob("*.jpg"))
    print(f"\n== the smallest face BlazeFace finds: the first {args.sizes} London neutral faces placed in a "
          f"1000 px square, their Haar box at a share of its side (blazeface.SMALLEST_SHARE {blazeface.SMALLEST_SHARE}) ==")
    by_share = smallest_face(paths[: args.sizes])
    print("  " + "  ".join(f"{share}: {found:.0%}" for share, found in by_share.items()), flush=True)
    made = groups(paths[: args.limit or None], args.size)
    middle = args.size // 2
    out: dict = {"smallest_face": by_share, "groups": len(made), "size": args.size, "settings": {}}
    print(f"\n== {len(made)} groups of {args.size} faces ({args.size * TILE}x{TILE}), the middle one masked, "
          f"and the same groups unmasked; landmark backend (the default model) ==")
    print(f"  {'detection':32s}{'masked: found':>15s}{'others found':>14s}{'extra':>7s}{'ms':>8s}"
          f"{'unmasked: found':>17s}{'extra':>7s}{'ms':>8s}")
    for name, options in SETTINGS.items():
        rec = Recognizer(detector=options).warm_up()
        plain = count(rec, [g for g, _ in made], args.size)
        masked = count(rec, [m for _, m in made], args.size)
        others = np.mean([v for k, v in enumerate(masked["found_per_position"]) if k != middle])
        print(f"  {name:32s}{masked['found_per_position'][middle]:15.1%}{others:14.1%}{masked['extra_boxes']:7d}"
              f"{masked['ms_per_image']:8.1f}{np.mean(plain['found_per_position']):17.1%}{plain['extra_boxes']:7d}"
              f"{plain['ms_per_image']:8.1f}", flush=True)
        out["settings"][name] = {"masked_groups": masked, "unmasked_groups": plain}

    print(f"\n== one face, 1024x681 (bench_core.py's image), median of {args.repeats} runs, taking turns (ms) ==")
    with tempfile.TemporaryDirectory() as tmp:
        img = rafd_sized_image(Path(tmp))
        runs = time_stages({"default": Recognizer(), "both detectors": Recognizer(detector=SETTINGS["both detectors"])},
                           img, args.repeats)
    for stage in ("face_acquisition", "total"):
        print(f"  {stage:18s} default {runs['default'][stage]:6.2f}  both detectors {runs['both detectors'][stage]:6.2f} "
              f"({runs['both detectors'][stage] / runs['default'][stage]:.2f}x)")
    out["one_face_ms"] = runs
    if args.json:
        write_text_atomically(args.json, json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
