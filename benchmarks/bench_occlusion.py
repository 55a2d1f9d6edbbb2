"""Occluded faces, future work of section 7.3: glasses, sunglasses and a face mask drawn on the faces.

    .venv/bin/python benchmarks/bench_occlusion.py [--seeds 3] [--points contour landmarks]
        [--occlusions wire_glasses glasses sunglasses mask] [--limit N] [--figure out.jpg] [--json out.json]

The thesis asks that "it should be tested if the presented system already recognizes emotions
correctly, even if the eyes are occluded. Since the system favors the output of ROI2, occlusion
errors of ROI1 should be avoided" (7.3), and names glasses and sunglasses. Here each face is
occluded in turn by

- wire_glasses, glasses: two dark lens rims (1 mm and 2.5 mm thick, at a 63 mm eye distance), a
  bridge and the temples' start (the eyes stay visible);
- sunglasses: two dark lenses over the eyes and a bridge (ROI1's eyes hidden, the brows not);
- mask: a light surgical mask from the nose's ridge to below the chin (ROI2's nose and mouth hidden),

drawn on the input image where dlib's 68 landmarks put the eyes and the jaw on the *unoccluded*
image (so that every backend gets the same occluded images; the landmarks of a face that isn't
found place no occluder, and it counts as failed).

- taiwanese, the thesis setup (Table 6.2 partition 4): 55% of the persons train on their
  unoccluded images, the other 45% test, unoccluded and under each occlusion, over --seeds
  splits; per backend (contour; landmarks, aligned) the share of faces still found and
  measured, each stage's accuracy and the AU accuracy per ROI (by distances, and the regional
  stage's). Failures count as errors.
- frl_london: the shipped models (trained on unoccluded taiwanese faces) on all 204 images,
  7-class and neutral vs happy (as bench_accuracy.py).

The default face detection falls back on BlazeFace where the Haar cascade finds no face
(DetectorOptions.fallback, emrec.blazeface); the masked faces are also measured with the cascade
alone ("mask, cascade only"), as the thesis detected them.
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
from emrec.acquisition import DetectorOptions
from emrec.atomic import write_text_atomically
from emrec.datasets import person_split
from emrec.errors import StepError
from emrec.emotion import published_key
from emrec.imageio import read_image, write_image_atomic
from emrec.recognizer import default_model_path

# The stages, each backend's alignment and the data as bench_accuracy.py measures them.
from bench_accuracy import ALIGN, ANSWERS, SHARED  # noqa: E402  (this folder, the script's own)
#: BGR colours: the glasses' rims and the sunglasses' lenses near black, the mask a light blue.
DARK = (28, 28, 28)
MASK = (232, 214, 190)


def _eyes(marks: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The two eye centres (iBUG 36-41, 42-47; the person's right eye first), the inter-ocular
    distance and the eye line's angle in degrees."""
    right, left = marks[36:42].mean(axis=0), marks[42:48].mean(axis=0)
    d = left - right
    return right, left, float(np.hypot(*d)), float(np.degrees(np.arctan2(d[1], d[0])))


def _lenses(image: np.ndarray, marks: np.ndarray, thickness: int, bridge: int) -> np.ndarray:
    """Two lenses of a pair of glasses centred on the eyes and a bridge `bridge` px thick, the
    lenses drawn filled (thickness -1) or as rims; a lens is 0.8 x 0.56 inter-ocular distances, as
    a 50 x 35 mm lens beside a 63 mm eye distance."""
    out = image.copy()
    right, left, iod, angle = _eyes(marks)
    axes = (int(round(0.4 * iod)), int(round(0.28 * iod)))
    for centre in (right, left):
        cv2.ellipse(out, (int(round(centre[0])), int(round(centre[1]))), axes, angle, 0, 360, DARK, thickness, cv2.LINE_AA)
    unit = (left - right) / max(iod, 1e-6)
    ends = [right + unit * 0.38 * iod, left - unit * 0.38 * iod]
    cv2.line(out, *[tuple(int(round(v)) for v in p) for p in ends], DARK, bridge, cv2.LINE_AA)
    return out


def glasses(image: np.ndarray, marks: np.ndarray, rim_share: float = 0.04) -> np.ndarray:
    """Clear glasses: the lenses' rims, the bridge and the temples' start towards the ears, all
    rim_share inter-ocular distances thick (0.04: a plastic frame's 2.5 mm)."""
    right, left, iod, _ = _eyes(marks)
    rim = max(1, int(round(rim_share * iod)))
    out = _lenses(image, marks, rim, rim)
    unit = (left - right) / max(iod, 1e-6)
    for centre, side in ((right, -1.0), (left, 1.0)):
        start = centre + side * unit * 0.4 * iod
        end = start + side * unit * 0.25 * iod
        cv2.line(out, tuple(int(round(v)) for v in start), tuple(int(round(v)) for v in end), DARK, rim, cv2.LINE_AA)
    return out


def wire_glasses(image: np.ndarray, marks: np.ndarray) -> np.ndarray:
    """Clear glasses with a wire frame: rims 0.015 inter-ocular distances (about 1 mm) thick."""
    return glasses(image, marks, rim_share=0.015)


def sunglasses(image: np.ndarray, marks: np.ndarray) -> np.ndarray:
    """Sunglasses: the lenses filled dark, hiding the eyes (ROI1's eyes; the brows stay)."""
    _, _, iod, _ = _eyes(marks)
    return _lenses(image, marks, -1, max(2, int(round(0.05 * iod))))


def mask(image: np.ndarray, marks: np.ndarray) -> np.ndarray:
    """A surgical mask: the jaw line from cheek to cheek (iBUG 1-15) closed over the nose's ridge
    (iBUG 28), filled: the nose base, the mouth and the chin are hidden (ROI2)."""
    out = image.copy()
    outline = np.vstack([marks[1:16], marks[28:29]])
    cv2.fillPoly(out, [np.round(outline).astype(np.int32)], MASK, cv2.LINE_AA)
    return out


OCCLUSIONS = {"wire_glasses": wire_glasses, "glasses": glasses, "sunglasses": sunglasses, "mask": mask}
#: Occlusions measured a second time with the Haar cascade alone (no fallback detector).
CASCADE_ONLY = ("mask",)
HAAR_ONLY = DetectorOptions(fallback=False)
#: The name of such a second run: "mask, cascade only".
ALONE = ", cascade only"


def placements(paths) -> dict[str, np.ndarray | StepError]:
    """Each image's 68 landmarks (input pixels) on the unoccluded image, or the StepError that
    stopped the landmark backend: where the occluders go."""
    rec = Recognizer(model=None, points="landmarks", align=True)
    out: dict[str, np.ndarray | StepError] = {}
    for path in paths:
        try:
            out[path] = rec.analyse(path, canonical=False).landmarks
        except StepError as exc:
            out[path] = exc
    return out


def occluded_features(rec: Recognizer, marks: dict, kind: str) -> dict:
    """Every image's parameters under one occlusion (or its StepError), keyed by path; a kind
    "X, cascade only" is occlusion X with the Haar cascade alone."""
    if kind.endswith(ALONE):
        kind = kind.removesuffix(ALONE)
        rec = Recognizer(model=None, points=rec.points, align=rec.align, detector=HAAR_ONLY)
    draw = OCCLUSIONS[kind]
    out = {}
    for path, m in marks.items():
        if isinstance(m, StepError):
            out[path] = m
            continue
        try:
            out[path] = rec.parameters(draw(read_image(path), m))
        except StepError as exc:
            out[path] = exc.with_source(path)
    return out


def taiwanese(args) -> dict | None:
    root = SHARED / "taiwanese"
    if not root.exists():
        print(f"taiwanese: skipped, {root} not found (research-only data, not shipped)")
        return None
    ds = load_dataset(root)
    t = time.perf_counter()
    marks = placements([s.path for s in ds.samples])
    print(f"occluders placed on {sum(not isinstance(m, StepError) for m in marks.values())} of {len(ds)} "
          f"taiwanese faces ({time.perf_counter() - t:.0f} s)", flush=True)
    out = {}
    for points in args.points:
        rec = Recognizer(model=None, points=points, align=ALIGN[points])
        t = time.perf_counter()
        variants = {"none": {s.path: p for s, p in rec.extract_all(ds.samples)}}
        for kind in _kinds(args)[1:]:
            variants[kind] = occluded_features(rec, marks, kind)
        print(f"\n== {points} points{' (aligned)' if ALIGN[points] else ''}: taiwanese 55/45 by person, trained "
              f"unoccluded, {args.seeds} seeds (features {time.perf_counter() - t:.0f} s) ==", flush=True)
        rows: dict[str, list[dict]] = {k: [] for k in variants}
        for seed in range(args.seeds):
            train_idx, test_idx = person_split(ds, 0.55, seed)
            rec.train(ds.subset(train_idx), features=variants["none"], grouped=True, seed=seed, confidence=False)
            test = ds.subset(test_idx)
            for kind, features in variants.items():
                rep = rec.evaluate(test, features=features)
                row = {k: rep.evaluations[k].accuracy for k in ANSWERS}
                row["measured"] = 1 - len(rep.failures) / len(test)
                row.update({f"au_{kind_}_{roi}": acc for kind_, per_roi in rep.roi_accuracy.items()
                            for roi, acc in per_roi.items() if kind_ in ("distances", "regional")})
                rows[kind].append(row)
            print(f"  seed {seed}: single " + ", ".join(f"{k} {r[-1]['single']:.1%}" for k, r in rows.items()), flush=True)
        res = {k: {m: float(np.mean([r[m] for r in rs])) for m in rs[0]} for k, rs in rows.items()}
        _print_table(res)
        out[points] = {"seeds": args.seeds, "mean": res}
    return out


def _kinds(args) -> list[str]:
    """"none", then each occlusion asked for, with the cascade-only run after those of CASCADE_ONLY."""
    kinds = ["none"]
    for kind in args.occlusions:
        kinds += [kind, kind + ALONE] if kind in CASCADE_ONLY else [kind]
    return kinds


def _print_table(res: dict) -> None:
    cols = ["measured", *ANSWERS, "au_distances_roi1", "au_distances_roi2", "au_regional_roi1", "au_regional_roi2"]
    names = ["measured", *ANSWERS, "AU1 dist", "AU2 dist", "AU1 reg", "AU2 reg"]
    print("  " + f"{'occlusion':20s}" + "".join(f"{n:>10s}" for n in names))
    for kind, m in res.items():
        print("  " + f"{kind:20s}" + "".join(f"{m[c]:10.1%}" if c in m else f"{'':>10s}" for c in cols))


def london(args) -> dict | None:
    root = SHARED / "frl_london"
    if not root.exists():
        print(f"london: skipped, {root} not found")
        return None
    images = [(p, "neutral") for p in sorted((root / "neutral").glob("*.jpg"))[: args.limit or None]] + \
             [(p, "happy") for p in sorted((root / "smiling").glob("*.jpg"))[: args.limit or None]]
    marks = placements([str(p) for p, _ in images])
    paths = (default_model_path("contour"), default_model_path("landmarks"))
    models = {path.name: Recognizer(path) for path in paths}
    haar_only = {path.name: Recognizer(path, detector=HAAR_ONLY) for path in paths}
    kinds = _kinds(args)
    # [found, 7-class right, neutral vs happy right] per model and occlusion; each image is read
    # once and drawn on once per occlusion, for both models.
    counts = {key: {kind: [0, 0, 0] for kind in kinds} for key in models}
    for p, label in images:
        m = marks[str(p)]
        if isinstance(m, StepError):
            continue
        img = read_image(str(p))
        drawn = {"none": img, **{kind: OCCLUSIONS[kind](img, m) for kind in args.occlusions}}
        for kind in kinds:
            alone = kind.endswith(ALONE)
            shown = drawn[kind.removesuffix(ALONE)]
            for key, rec in (haar_only if alone else models).items():
                try:
                    r = rec.recognize(shown, max_faces=1)
                except StepError:
                    continue
                s = r.scores[published_key(r.emotion_stage)]["emotion"]
                c = counts[key][kind]
                c[0] += 1
                c[1] += r.emotion == label
                c[2] += (s["happy"] > s["neutral"]) == (label == "happy")
    n = len(images)
    out = {}
    print("\n== frl_london, the shipped models (trained on unoccluded taiwanese faces) ==")
    for key, per_kind in counts.items():
        out[key] = {}
        for kind, (found, seven, two) in per_kind.items():
            out[key][kind] = {"measured": found / n, "seven_class": seven / n, "neutral_vs_happy": two / n}
            print(f"  {key:22s} {kind:20s} measured {found / n:6.1%}  7-class {seven / n:6.1%}  "
                  f"neutral vs happy {two / n:6.1%}", flush=True)
    return out


def figure(path: str) -> None:
    """The occlusions on the shipped sample (a Face Research Lab London Set face, CC BY 4.0), side by side."""
    from emrec.recognizer import sample_image_path

    img = read_image(str(sample_image_path()))
    marks = Recognizer(points="landmarks").analyse(img, canonical=False).landmarks
    x0, y0 = marks.min(axis=0) - 0.35 * np.ptp(marks, axis=0)
    x1, y1 = marks.max(axis=0) + 0.2 * np.ptp(marks, axis=0)
    box = tuple(int(round(v)) for v in (max(0, y0), y1, max(0, x0), x1))
    tiles = [cv2.resize(v[box[0]:box[1], box[2]:box[3]], (240, 270), interpolation=cv2.INTER_AREA)
             for v in [img] + [OCCLUSIONS[k](img, marks) for k in OCCLUSIONS]]
    for tile, name in zip(tiles, ["none", *OCCLUSIONS]):
        for colour, width in (((0, 0, 0), 4), ((255, 255, 255), 1)):  # white on a dark outline
            cv2.putText(tile, name, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, colour, width, cv2.LINE_AA)
    row = np.hstack(tiles)
    write_image_atomic(path, row)
    print(f"figure: {path}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3, help="random person splits of taiwanese (0: frl_london only)")
    ap.add_argument("--points", nargs="+", default=["contour", "landmarks"], choices=list(ALIGN))
    ap.add_argument("--occlusions", nargs="+", default=list(OCCLUSIONS), choices=list(OCCLUSIONS))
    ap.add_argument("--limit", type=int, default=0, help="frl_london: only the first N images of each class (0: all)")
    ap.add_argument("--figure", help="also write the occlusions drawn on the shipped sample to this JPEG")
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args()
    if args.seeds < 0 or args.limit < 0:
        ap.error("--seeds and --limit must be 0 or more")
    cv2.setNumThreads(1)
    print(f"command: {' '.join([Path(sys.executable).name, *sys.argv])}")
    out = {"occlusions": args.occlusions}
    if args.seeds:
        out["taiwanese"] = taiwanese(args)
    else:
        print("taiwanese: skipped (--seeds 0)")
    out["london"] = london(args)
    if args.figure:
        figure(args.figure)
    if args.json:
        write_text_atomically(args.json, json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
