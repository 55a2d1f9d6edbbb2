"""Images without a face: how long the search takes to say so, with and without the screen.

    .venv/bin/python benchmarks/bench_no_face.py [--repeats 5] [--min-face 0.2] [--check] [--limit N] [--json out.json]

A robot's camera shows nobody most of the time, and a folder of photos has some without a face.
Where the Haar cascade's first search finds no face, the search went on: the cascade's finer
retry on an image twice as large, the bordered search for face crops (with its own retry), with
the rotation alignment the four rotated searches (each all of that again), then the fallback
detector. With the screen (DetectorOptions.screen, on by default with the fallback; Glance in
emrec/acquisition.py) the fallback detector looks at the image as soon as the first search finds
nothing, and where it sees no face the search ends there.

Speed: the nine images of tests/fixtures_no_face (scikit-image's sample images: textures,
objects, a cat, a launch; CC0 and public domain) and bench_core's 1024x681 face image, with each
backend's shipped model, the screen off and on taking turns image by image, median ms per image
over --repeats runs and their ratio; --min-face the smallest face searched (0.1: these photos'
smallest faces are under the 80 px from which the screen trusts the fallback, and every photo is
searched in full either way).

Faces lost (--check): every taiwanese and frl_london image whole; the frl_london ones also
rotated by 25, 45 and 60 degrees (the sign alternating by image), cropped at margins -0.1, -0.05
and 0 to 256 and 512 px (bench_crops.py), placed at 32, 40 and 56 px in a 640x480 frame with the
smallest face 0.05 and at 96 and 128 px with the default 0.2 (bench_face_size.py) and masked
(bench_occlusion.py); each recognised with the screen off and on,
both models, and the images whose result (every field but the times) differs counted.

False faces (--check, the same sets; and the speed's "face found (verify off)"): with the
verification (DetectorOptions.verify, on by default with the fallback) the cascade's faces of the
searches after the first (its retry, the bordered search, the rotated searches) are kept only
where the fallback detector finds the face too. Each image is recognised with it off as well, and
every result it changes is listed with both, to look at: a false face dropped, a false face
replaced by the true one a later search finds, or a face lost.

Turned faces (--check, the same sets): with DetectorOptions.upright (on by default with the
fallback) the fallback's faces turned by more than 25 degrees are turned upright, and a verified
face must be the right way up. Each image is recognised with it off as well, and every result
it changes is listed with both (benchmarks/bench_rotation.py measures what it is for, on faces
turned by 90-180 degrees). About 65 minutes for all three comparisons (--compare picks some);
--limit N takes the first N images of each set.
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
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from emrec import Recognizer
from emrec.acquisition import DetectorOptions
from emrec.atomic import write_text_atomically
from emrec.errors import StepError
from emrec.groundtruth import rotated
from emrec.imageio import read_image
from emrec.recognizer import default_model_path

from bench_accuracy import SHARED  # noqa: E402  (this folder, the script's own)
from bench_core import rafd_sized_image  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
NO_FACE = REPO / "tests" / "fixtures_no_face"
POINTS = ("landmarks", "contour")


def pair(points: str, detector: DetectorOptions = DetectorOptions()) -> dict[str, Recognizer]:
    """The backend's shipped model with the screen off and on."""
    model = default_model_path(points)
    return {"screen off": Recognizer(model, detector=replace(detector, screen=False)).warm_up(),
            "screen on": Recognizer(model, detector=replace(detector, screen=True)).warm_up()}


def turned_off(points: str, setting: str, detector: DetectorOptions = DetectorOptions()) -> Recognizer:
    """The backend's shipped model with one of the detector's settings (COMPARISONS) off."""
    return Recognizer(default_model_path(points), detector=replace(detector, **{setting: False})).warm_up()


#: What --check compares the default with, each setting turned off: the key of its list of changes
#: in the JSON (the screen's is of image names, with their count "differ"; the others' of both results).
COMPARISONS = {"screen": "differing", "verify": "verified", "upright": "upright"}


def answer(rec: Recognizer, image) -> dict | str:
    """The result without its times, or the error's text."""
    try:
        r = rec.recognize(image).to_dict()
    except StepError as exc:
        return str(exc)
    r.pop("timings_ms", None)
    for face in r["faces"]:
        face.pop("timings_ms", None)
    return r


def timed(recs: dict[str, Recognizer], images: dict[str, np.ndarray], repeats: int) -> dict:
    """{image: {setting: median ms}}, the settings taking turns image by image."""
    runs: dict = {name: {s: [] for s in recs} for name in images}
    for _ in range(repeats):
        for name, image in images.items():
            for setting, rec in recs.items():
                t = time.perf_counter()
                answer(rec, image)
                runs[name][setting].append((time.perf_counter() - t) * 1e3)
    return {name: {s: statistics.median(v) for s, v in per.items()} for name, per in runs.items()}


def speed(repeats: int, min_face: float) -> dict:
    images = {p.stem: read_image(p) for p in sorted(NO_FACE.glob("*.jpg"))}
    with tempfile.TemporaryDirectory() as folder:
        images["face (bench_core's 1024x681)"] = read_image(rafd_sized_image(Path(folder)))
    out = {}
    for points in POINTS:
        recs = pair(points, DetectorOptions(min_face_fraction=min_face))
        ms = timed(recs, images, repeats)
        found = {name: not isinstance(answer(recs["screen on"], image), str) for name, image in images.items()}
        verify_off = turned_off(points, "verify", DetectorOptions(min_face_fraction=min_face))
        found_unverified = {name: not isinstance(answer(verify_off, image), str) for name, image in images.items()}
        print(f"\n== {default_model_path(points).name}, smallest face {min_face:g}: ms per image, median of {repeats} ==")
        print(f"  {'image':32s}{'shape':>12s}{'screen off':>12s}{'screen on':>12s}{'ratio':>8s}  face found (verify off)")
        for name, image in images.items():
            off, on = ms[name]["screen off"], ms[name]["screen on"]
            print(f"  {name:32s}{'x'.join(map(str, image.shape[1::-1])):>12s}{off:12.1f}{on:12.1f}{on / off:8.3f}"
                  f"  {found[name]} ({found_unverified[name]})")
        out[points] = {"ms": ms, "face_found": found, "face_found_verify_off": found_unverified}
        faceless = [n for n in images if not found[n]]
        if faceless:
            off = statistics.median(ms[n]["screen off"] for n in faceless)
            on = statistics.median(ms[n]["screen on"] for n in faceless)
            print(f"  median of the {len(faceless)} images without a face found: {off:.1f} -> {on:.1f} ms (ratio {on / off:.3f})")
            out[points]["faceless_median_ms"] = {"screen off": off, "screen on": on}
    return out


def check_sets(limit: int):
    """(name, detector, [(key, image)]) of every set the check compares, images made on demand."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_crops import crop, london_faces
    from bench_face_size import placed
    from bench_occlusion import mask, placements

    cut = limit or None
    taiwanese = sorted((SHARED / "taiwanese").glob("images/*.jpg"))[:cut]
    london = [p for folder in ("neutral", "smiling") for p in sorted((SHARED / "frl_london" / folder).glob("*.jpg"))[:cut]]
    if not taiwanese:
        print(f"check: taiwanese skipped, {SHARED / 'taiwanese'} not found (research-only data, not shipped)")
    if not london:
        print(f"check: frl_london skipped, {SHARED / 'frl_london'} not found")
    default = DetectorOptions()
    yield "whole images", default, ((str(p), read_image(p)) for p in taiwanese + london)
    if not london:
        return
    # Each set's images are made by a generator function, so that its arguments are bound when the
    # set is yielded (a generator expression would read the loop's variables when iterated).
    for angle in (25, 45, 60):
        yield f"rotated {angle}", default, _rotated(london, angle)
    faces = london_faces(limit) or []
    # 256 px crops are searched in full (their smallest face, 51 px, is under SCREEN_MIN_FACE);
    # 512 px ones are screened, by the look at the image with a border too.
    for side, margin in ((256, -0.1), (256, -0.05), (256, 0.0), (512, -0.1), (512, -0.05), (512, 0.0)):
        yield f"crop {margin:g}, {side} px", default, _made(faces, lambda image, box, m=margin, s=side: crop(image, box, m, s)[0])
    # Faces far away: searched down to 0.05 of the frame in full; at the default smallest face,
    # screened from 96 px (0.2 of the frame's 480 px) on.
    for side, options in ((32, DetectorOptions(min_face_fraction=0.05)), (40, DetectorOptions(min_face_fraction=0.05)),
                          (56, DetectorOptions(min_face_fraction=0.05)), (96, default), (128, default)):
        yield f"{side} px face, {options.min_face_fraction:g}", options, _made(faces, lambda image, box, s=side: placed(image, box, s))
    marks = placements(london)
    yield "masked", default, ((p, mask(read_image(p), m)) for p, m in marks.items() if not isinstance(m, StepError))


def _rotated(paths: list[Path], angle: float):
    """(path, image) of each image turned by `angle` degrees, the sign alternating by image."""
    for i, p in enumerate(paths):
        yield str(p), rotated(read_image(p), np.zeros((0, 2)), angle if i % 2 == 0 else -angle)[0]


def _made(faces: list, make):
    """(index, image) of each of bench_crops.london_faces made into a test image by make(image, box)."""
    for i, (image, box, _) in enumerate(faces):
        yield str(i), make(image, box)


def brief(answer: dict | str) -> str:
    """One line of a result: the published emotion and where its face was found, or the error."""
    if isinstance(answer, str):
        return answer
    face = answer["face"]
    return (f"{answer['emotion']}, face {face['box']} by {face['detector']}"
            + (f" turned {face['rotation']:g}" if face["rotation"] else "") + f", {len(answer['faces'])} in all")


def check(limit: int, compare: tuple[str, ...] = tuple(COMPARISONS)) -> dict:
    """Per set and model: with "screen" in `compare`, the images whose result differs with the
    screen off (faces lost: "differ", "differing"); with "verify" those whose result differs with
    the verification off (DetectorOptions.verify: "verified", each with both results, to look
    at); with "upright", with DetectorOptions.upright off ("upright", the same way)."""
    out = {}
    print(f"\n== {', '.join(compare)}: results that differ with each turned off (of the images, both models) ==")
    made: dict[DetectorOptions, dict] = {}  # the recognisers of each detector, loaded once
    for name, detector, images in check_sets(limit):
        images = list(images)
        if detector not in made:
            made[detector] = {points: {"default": Recognizer(default_model_path(points), detector=detector).warm_up(),
                                       **{c: turned_off(points, c, detector) for c in compare}}
                              for points in POINTS}
        row = {"images": len(images)}
        for points, recs in made[detector].items():
            changed: dict[str, list] = {c: [] for c in compare}
            for key, image in images:
                result = answer(recs["default"], image)
                for c in compare:
                    off = answer(recs[c], image)
                    if off != result:
                        changed[c].append({"image": str(key), f"{c} off": brief(off), f"{c} on": brief(result)})
            row[points] = {COMPARISONS[c]: changed[c] for c in compare}
            if "screen" in compare:  # the screen's lists are long and alike: its images only, counted
                row[points].update(differ=len(changed["screen"]), differing=[v["image"] for v in changed["screen"]])
        print(f"  {name:20s}{len(images):6d} images: "
              + "; ".join(f"{c}: " + ", ".join(f"{p} {len(row[p][COMPARISONS[c]])} changed" for p in POINTS)
                          for c in compare), flush=True)
        for c in (c for c in compare if c != "screen"):
            for points in POINTS:
                for v in row[points][COMPARISONS[c]]:
                    print(f"      {c}: {points} {v['image']}: {v[c + ' off']}  ->  {v[c + ' on']}")
        out[name] = row
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5, help="timed runs of each image and setting")
    ap.add_argument("--min-face", type=float, default=0.2, help="smallest face searched, share of the shorter side")
    ap.add_argument("--check", action="store_true", help="also compare every result with the screen off and on")
    ap.add_argument("--limit", type=int, default=0, help="with --check: the first N images of each set (0: all)")
    ap.add_argument("--compare", default=",".join(COMPARISONS),
                    help=f"with --check: comma-separated, of {', '.join(COMPARISONS)}: the settings turned off to compare")
    ap.add_argument("--json", help="also write the figures to this file")
    args = ap.parse_args()
    compare = tuple(c for c in args.compare.split(",") if c)
    if args.repeats < 1 or args.limit < 0 or not 0 < args.min_face <= 1 or not compare or set(compare) - set(COMPARISONS):
        ap.error(f"--repeats must be 1 or more, --limit 0 or more, --min-face in (0, 1], --compare of {', '.join(COMPARISONS)}")
    cv2.setNumThreads(1)
    print(f"command: {' '.join([Path(sys.executable).name, *sys.argv])}")
    out = {"speed": speed(args.repeats, args.min_face)}
    if args.check:
        out["check"] = check(args.limit, compare)
    if args.json:
        write_text_atomically(args.json, json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
