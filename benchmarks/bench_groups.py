"""Several faces in one image, one of them masked: which detector finds which face, at what cost.

    .venv/bin/python benchmarks/bench_groups.py [--size 3] [--limit N] [--repeats 30] [--json out.json]

The thesis recognises the closest face of an image (Algorithm 2); emrec recognises every face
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

from emrec import Recognizer
from emrec.acquisition import DetectorOptions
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
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args()
    if args.size < 2 or args.limit < 0 or args.repeats < 1:
        ap.error("--size must be 2 or more, --limit 0 or more, --repeats 1 or more")
    cv2.setNumThreads(1)
    print(f"command: {' '.join([Path(sys.executable).name, *sys.argv])}")
    root = SHARED / "frl_london"
    if not root.exists():
        print(f"skipped: {root} not found")
        return 0
    paths = sorted((root / "neutral").glob("*.jpg")) + sorted((root / "smiling").glob("*.jpg"))
    made = groups(paths[: args.limit or None], args.size)
    middle = args.size // 2
    out: dict = {"groups": len(made), "size": args.size, "settings": {}}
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
