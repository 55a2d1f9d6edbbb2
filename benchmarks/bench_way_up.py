"""Which way up is a face the fallback detector finds turned? The decision of emrec.blazeface.upright
alone (its four quarter-turn looks, the best one taken where it scores TURN_MARGIN over the face as
it lies) against the same with the Haar cascade's second opinion where the looks score alike and
disagree (confirm = emrec.acquisition.cascade_sees_upright), image by image in the same run.

    .venv/bin/python benchmarks/bench_way_up.py [--angles 0,45,90,135,180] [--sets london,masked,taiwanese] [--limit N] [--json out.json]

Each image is turned about its centre by +angle and by -angle (emrec.groundtruth.rotated, borders
replicated); BlazeFace's most confident face (at the default smallest face, a fifth of the shorter
side) is looked at both ways, and a decision counts as right where the roll of the detection it
gives (emrec.blazeface.roll) is within 30 degrees of the truth; the median error is the final
decision's (with the cascade), over all faces found. Sets: frl_london's 204 images;
the same with bench_occlusion's surgical mask (drawn from each face's 68 landmarks: BlazeFace
scores a masked face alike either way up, so the margin must hold there); every fourth taiwanese
image, another population (research-only data, read in place, skipped where absent). No model
is trained: nothing here was fitted to these images but the exploration that chose the
cascade's settings (CONFIRM_NEIGHBOURS), on London's masked faces.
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
from bench_occlusion import mask, placements  # noqa: E402

from emrec import blazeface  # noqa: E402
from emrec.acquisition import cascade_sees_upright, equalised_grey  # noqa: E402
from emrec.atomic import write_text_atomically  # noqa: E402
from emrec.datasets import load_dataset  # noqa: E402
from emrec.groundtruth import rotated  # noqa: E402

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "datasets"
ANGLES = (0.0, 45.0, 90.0, 135.0, 180.0)
SETS = ("london", "masked", "taiwanese")
#: A decision is right where the face's roll is read within this many degrees of the truth.
RIGHT_WITHIN = 30.0


def images(name: str, limit: int) -> list[tuple[str, np.ndarray]] | None:
    """(name, BGR image) of a set; None where its data is absent."""
    if name == "taiwanese":
        root = SHARED / "taiwanese"
        if not root.exists():
            print(f"taiwanese: skipped, {root} not found (research-only data, not shipped)")
            return None
        paths = [Path(s.path) for s in load_dataset(root).samples][::4]
    else:
        root = SHARED / "frl_london"
        if not root.exists():
            print(f"{name}: skipped, {root} not found")
            return None
        paths = sorted((root / "neutral").glob("*.jpg")) + sorted((root / "smiling").glob("*.jpg"))
    paths = paths[:limit] if limit else paths
    if name != "masked":
        return [(p.name, cv2.imread(str(p))) for p in paths]
    marks = placements([str(p) for p in paths])
    return [(p.name, mask(cv2.imread(str(p)), marks[str(p)])) for p in paths if isinstance(marks[str(p)], np.ndarray)]


def decide(image: np.ndarray, degrees: float) -> tuple[bool, bool, float] | None:
    """Whether the looks alone, and with the cascade's opinion, read the turned face's roll
    right, and how far the latter's roll is from the truth (degrees); None where BlazeFace finds
    no face."""
    grey = equalised_grey(rotated(image, np.zeros((1, 2)), degrees)[0] if degrees else image)
    found = blazeface.detect(grey, 0.2 * min(grey.shape[:2]))
    if not found:
        return None
    truth = -degrees  # rotated turns counter-clockwise on screen; roll is the rotation that levels
    consulted = []

    def confirm(d) -> bool:
        consulted.append(d)
        return cascade_sees_upright(grey, d)

    asked = blazeface.upright(grey, found[0], confirm=confirm)[0]
    # One run of the four looks for both: upright consults confirm only where, without it, it
    # returns the detection as given; elsewhere its answer is the one it gives without.
    alone = found[0] if consulted else asked
    errors = [blazeface.angle_between(blazeface.roll(d.keypoints), truth) for d in (alone, asked)]
    return errors[0] < RIGHT_WITHIN, errors[1] < RIGHT_WITHIN, errors[1]


def run(items: list[tuple[str, np.ndarray]], angles) -> dict:
    out = {}
    for angle in angles:
        decisions = [d for _, img in items for deg in ({angle, -angle}) if (d := decide(img, deg)) is not None]
        n = len(decisions)
        out[f"{angle:g}"] = {"faces": n, "looked_for": len(items) * len({angle, -angle}),
                      "right_alone": sum(a for a, _, _ in decisions) / n if n else None,
                      "right_with_cascade": sum(b for _, b, _ in decisions) / n if n else None,
                      "changed": sum(a != b for a, b, _ in decisions),
                      "median_error": float(np.median([e for _, _, e in decisions])) if n else None}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--angles", default=",".join(f"{a:g}" for a in ANGLES), help="comma-separated degrees")
    ap.add_argument("--sets", default=",".join(SETS), help=f"comma-separated, of {', '.join(SETS)}")
    ap.add_argument("--limit", type=int, default=0, help="only the first N images of each set (0: all)")
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args()
    angles = [float(a) for a in args.angles.split(",")]
    sets = args.sets.split(",")
    if unknown := [s for s in sets if s not in SETS]:
        ap.error(f"unknown set {', '.join(unknown)}: the sets are {', '.join(SETS)}")
    cv2.setNumThreads(1)
    print(f"command: {' '.join([Path(sys.executable).name, *sys.argv])}")
    results = {}
    print("\n| set | degrees | faces | right, looks alone | right, with the cascade | changed | median error, degrees |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for name in sets:
        t = time.perf_counter()
        items = images(name, args.limit)
        if items is None:
            continue
        results[name] = run(items, angles)
        for angle, f in list(results[name].items()):
            alone, asked = (f"{v:.3f}" if v is not None else "-" for v in (f["right_alone"], f["right_with_cascade"]))
            error = f"{f['median_error']:.1f}" if f["median_error"] is not None else "-"
            print(f"| {name} | {'±' if angle != '0' else ''}{angle} | {f['faces']} of {f['looked_for']} | {alone} | {asked} "
                  f"| {f['changed']} | {error} |", flush=True)
        results[name]["seconds"] = time.perf_counter() - t
    if args.json:
        write_text_atomically(args.json, json.dumps({"command": sys.argv, "results": results}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
