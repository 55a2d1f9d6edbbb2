"""The benchmark scripts against the code they measure: each one starts (its imports and
arguments), and the neutral-vs-happy diagnostic's cross-validation runs on real faces.

The benchmarks themselves take minutes and print figures (README, docs/); these tests keep them
from falling out of step with the package's API between the sessions that run them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from emrec import Recognizer, emotion
from emrec.datasets import Sample
from emrec.points import POINT_IDS

REPO = Path(__file__).resolve().parents[1]
BENCHMARKS = REPO / "benchmarks"


@pytest.mark.parametrize("script", sorted(p.name for p in BENCHMARKS.glob("*.py")))
def test_benchmark_script_starts(script):
    done = subprocess.run([sys.executable, str(BENCHMARKS / script), "--help"], cwd=REPO,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage:")


def test_london_ceiling_cross_validates_by_person(monkeypatch, fixture_images):
    """bench_london_ceiling's folds on the six London fixtures (three persons, neutral and happy):
    every block and all of them together get a pooled accuracy over all six faces."""
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    import bench_london_ceiling as ceiling

    samples = [Sample(str(p), "happy" if p.stem.endswith("happy") else "neutral", p.stem.split("_")[1])
               for p in fixture_images]
    faces, labels, persons = ceiling.canonical_faces(samples, Recognizer(points="landmarks"))
    assert len(faces) == 6 and sorted(set(persons)) == ["001", "002", "003"]
    accuracy = ceiling.in_domain(faces, labels, persons, folds=3, seed=0)
    assert set(accuracy) == {"all", *emotion.single_blocks(68)}
    # Pooled over the folds: each a whole number of the six faces.
    assert all(round(a * 6, 9) in range(7) for a in accuracy.values())


FRL_LONDON = REPO.parent / "shared" / "datasets" / "frl_london"
needs_london = pytest.mark.skipif(not FRL_LONDON.is_dir(), reason=f"frl_london not found at {FRL_LONDON}")


def _run_json(tmp_path, script: str, *args: str) -> dict:
    out = tmp_path / f"{script}.json"
    done = subprocess.run([sys.executable, str(BENCHMARKS / f"{script}.py"), *args, "--json", str(out)], cwd=REPO,
                          capture_output=True, text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert done.returncode == 0, done.stderr
    return json.loads(out.read_text())


@needs_london
def test_bench_points_measures_the_first_london_faces(tmp_path):
    res = _run_json(tmp_path, "bench_points", "--limit", "3", "--sets", "frl_london")["results"]
    landmarks = res["landmarks"]["frl_london"]
    assert landmarks["n_images"] == landmarks["n_measured"] == 3 and set(landmarks["per_point"]) == set(POINT_IDS)
    assert landmarks["mean"] < 0.05  # the target for the landmark backend, on these three too
    assert res["contour"]["frl_london"]["n_images"] == 3


@needs_london
def test_bench_rotation_finds_tilted_faces_with_alignment(tmp_path):
    res = _run_json(tmp_path, "bench_rotation", "--limit", "2", "--angles", "10", "--backends", "landmarks")["results"]
    assert [k for k in res["landmarks align=on"] if k != "seconds"] == ["0.0", "10.0"]  # the reference, unrotated, is run where not asked
    tilted = res["landmarks align=on"]["10.0"]
    assert tilted["n_images"] == 2 and tilted["found"] == 1.0 and tilted["mean_nme"] < 0.05
    assert tilted["n_emotion_images"] == 4 and 0.0 <= tilted["emotion_same"] <= 1.0


def test_bench_rotation_measures_labelled_images_without_points(monkeypatch):
    """run_emotions, the part of --taiwanese-every (a population without points): the fixtures'
    persons 001 and 003 turned by +90 and -90 degrees (the sign alternates by image) are answered
    as upright, 003's neutral face read as happy both ways (the model's error, not the turn's)."""
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    import bench_rotation

    samples = [(REPO / "tests" / "fixtures" / f"london_{p}_neutral.jpg", "neutral") for p in ("001", "003")]
    res = bench_rotation.run_emotions(Recognizer(), samples, [0.0, 90.0])
    for angle in (0.0, 90.0):
        assert res[angle]["n_images"] == res[angle]["n_recognised_unrotated"] == 2 and res[angle]["found"] == 1.0
        assert res[angle]["emotion_same"] == 1.0 and res[angle]["emotion_correct"] == 0.5


def test_occluders_cover_what_they_name(monkeypatch, fixture_images):
    """bench_occlusion's occluders, placed by the landmarks of a London fixture face: sunglasses
    hide the eyes and leave the mouth, the mask hides the mouth and leaves the eyes, clear glasses
    leave the eyes' centres but draw their rims beside them."""
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    import bench_occlusion as occ

    from emrec.imageio import read_image

    img = read_image(str(fixture_images[0]))
    marks = Recognizer(points="landmarks").analyse(img, canonical=False).landmarks
    right, left, iod, _ = occ._eyes(marks)
    at = lambda image, p: image[int(round(p[1])), int(round(p[0]))]  # noqa: E731
    mouth = marks[62]  # the inner upper lip's middle
    shades = occ.sunglasses(img, marks)
    assert all(tuple(at(shades, e)) == occ.DARK for e in (right, left))
    assert (at(shades, mouth) == at(img, mouth)).all()
    masked = occ.mask(img, marks)
    assert tuple(at(masked, mouth)) == occ.MASK and tuple(at(masked, marks[57])) == occ.MASK
    assert all((at(masked, e) == at(img, e)).all() for e in (right, left))
    clear = occ.glasses(img, marks)
    assert all((at(clear, e) == at(img, e)).all() for e in (right, left))
    unit = (left - right) / iod
    assert tuple(at(clear, left + unit * 0.4 * iod)) == occ.DARK  # the left lens's outer rim
    wire = occ.wire_glasses(img, marks)  # the same frame, thinner: fewer pixels drawn
    assert 0 < (wire != img).any(axis=2).sum() < (clear != img).any(axis=2).sum()
    assert (img == read_image(str(fixture_images[0]))).all()  # drawn on copies: the input is as it was


@needs_london
def test_bench_occlusion_scores_the_first_london_faces(tmp_path):
    res = _run_json(tmp_path, "bench_occlusion", "--seeds", "0", "--limit", "2")["london"]
    assert set(res) == {"model_contour.json", "model_landmarks.json"}
    for per_kind in res.values():
        assert list(per_kind) == ["none", "wire_glasses", "glasses", "sunglasses", "mask", "mask, cascade only"]
        assert per_kind["none"]["measured"] == 1.0
        # The fallback detector finds masked faces the cascade alone misses, never fewer.
        assert per_kind["mask"]["measured"] >= per_kind["mask, cascade only"]["measured"]
        assert all(0.0 <= v <= m["measured"] <= 1.0 for m in per_kind.values() for k, v in m.items() if k != "measured")


@needs_london
def test_bench_groups_finds_the_masked_face_with_both_detectors(tmp_path):
    res = _run_json(tmp_path, "bench_groups", "--limit", "6", "--repeats", "2", "--sizes", "3")
    assert res["groups"] == 2 and res["size"] == 3
    s = res["settings"]
    # The cascade finds some face in each group, so the default's fallback never looks: the same
    # faces as the cascade alone. Both detectors find every face, masked or not, and no face twice.
    for groups in ("masked_groups", "unmasked_groups"):
        found = {name: v[groups]["found_per_position"] for name, v in s.items()}
        assert found["cascade alone"] == found["default (fallback where none)"]
        assert found["both detectors"] == [1.0, 1.0, 1.0]
        assert all(v[groups]["extra_boxes"] == 0 for v in s.values())
    assert s["cascade alone"]["masked_groups"]["found_per_position"][1] < 1.0  # a masked face it missed
    assert s["both detectors"]["masked_groups"]["detectors"]["blazeface"] >= 1
    assert res["one_face_ms"]["both detectors"]["total"] > 0
    found = res["smallest_face"]  # every face at 0.3 of the square, none at 0.1 (SMALLEST_SHARE: 0.16)
    assert found["0.3"] == 1.0 and found["0.1"] == 0.0


@needs_london
def test_bench_crops_finds_the_faces_of_tight_crops_with_the_border(tmp_path):
    res = _run_json(tmp_path, "bench_crops", "--limit", "3", "--points", "landmarks", "--margins", "-0.1", "0.4")
    assert res["images"] == 6 and res["side"] == 256
    rows = res["points"]["landmarks"]
    assert rows["whole image"]["recognised"] == 1.0
    tight, loose = rows["margin -0.1"], rows["margin 0.4"]
    # Crops inside the cascade's box: without the border the cascade misses the faces (what else
    # finds something finds the wrong part of the face), with it they are read; a loose crop has
    # the head around the face and is read the same either way.
    assert tight["bordered search (default)"]["seven_class"] > tight["no border"]["seven_class"]
    assert loose["bordered search (default)"] == {**loose["no border"], "face_acquisition_ms": loose["bordered search (default)"]["face_acquisition_ms"]}


@needs_london
def test_bench_face_size_reads_faces_over_the_limit_and_refuses_the_ones_under_it(tmp_path):
    from emrec.constants import MIN_FACE_SIZE

    res = _run_json(tmp_path, "bench_face_size", "--limit", "3", "--points", "landmarks", "--sides", "30", "64")
    assert res["images"] == 6 and res["min_face_size"] == MIN_FACE_SIZE
    rows = res["points"]["landmarks"]
    assert rows["64"]["recognised"] == 1.0 and rows["64"]["failed_steps"] == {}
    assert rows["30"]["recognised"] < 0.5 and rows["30"]["failed_steps"].get("normalisation", 0) >= 3


@needs_london
def test_bench_no_face_times_both_settings_loses_no_face_and_lists_what_verify_and_upright_change(tmp_path):
    res = _run_json(tmp_path, "bench_no_face", "--repeats", "1", "--check", "--limit", "1")
    for points in ("landmarks", "contour"):
        speed = res["speed"][points]
        # bench_core's image has a face, found either way; the screened photos have none (a cat
        # and smaller photos, which are searched in full, may get a false face).
        assert speed["face_found"]["face (bench_core's 1024x681)"]
        assert not any(speed["face_found"][name] for name in ("brick", "grass", "gravel", "hubble", "rocket"))
        assert all(set(ms) == {"screen off", "screen on"} and min(ms.values()) > 0 for ms in speed["ms"].values())
        # The verification drops faces, it never adds one.
        assert all(speed["face_found_verify_off"][name] for name, found in speed["face_found"].items() if found)
    check = res["check"]
    assert list(check) == ["whole images", "rotated 25", "rotated 45", "rotated 60", "crop -0.1, 256 px",
                           "crop -0.05, 256 px", "crop 0, 256 px", "crop -0.1, 512 px", "crop -0.05, 512 px",
                           "crop 0, 512 px", "32 px face, 0.05", "40 px face, 0.05", "56 px face, 0.05",
                           "96 px face, 0.2", "128 px face, 0.2", "masked"]
    assert all(row["images"] >= 2 and row["landmarks"]["differ"] == row["contour"]["differ"] == 0 for row in check.values())
    # The first search's faces aren't verified: no whole photo's result moves.
    assert check["whole images"]["landmarks"]["verified"] == check["whole images"]["contour"]["verified"] == []
    assert all(set(v) == {"image", "verify off", "verify on"} for row in check.values() for p in ("landmarks", "contour")
               for v in row[p]["verified"])
    # Turning the fallback's turned faces upright moves no upright photo's result either.
    assert check["whole images"]["landmarks"]["upright"] == check["whole images"]["contour"]["upright"] == []
    assert all(set(v) == {"image", "upright off", "upright on"} for row in check.values() for p in ("landmarks", "contour")
               for v in row[p]["upright"])


@needs_london
def test_bench_way_up_compares_the_looks_alone_with_the_cascades_opinion(tmp_path):
    res = _run_json(tmp_path, "bench_way_up", "--limit", "3", "--angles", "0,135", "--sets", "london,masked")["results"]
    assert list(res) == ["london", "masked"]
    for name, rows in res.items():
        upright, turned = rows["0"], rows["135"]
        assert upright["faces"] == upright["looked_for"] == 3 and turned["looked_for"] == 6
        # Upright, every face is read the right way up, asked or not.
        assert upright["right_alone"] == upright["right_with_cascade"] == 1.0 and upright["changed"] == 0
        assert upright["median_error"] < 10  # BlazeFace's eyes: a roll within a few degrees
        assert 0 <= turned["right_alone"] <= 1 and 0 <= turned["right_with_cascade"] <= 1
    # London's first three neutral faces turned by 135 degrees both ways: the looks alone read one
    # or more of the six the wrong way up, with the cascade's opinion none.
    assert res["london"]["135"]["right_with_cascade"] == 1.0 > res["london"]["135"]["right_alone"]


def test_bench_no_face_refuses_a_comparison_it_does_not_know():
    done = subprocess.run([sys.executable, str(BENCHMARKS / "bench_no_face.py"), "--check", "--compare", "screen,colour"],
                          cwd=REPO, capture_output=True, text=True, timeout=120, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert done.returncode == 2 and "--compare of screen, verify, upright" in done.stderr


def test_bench_startup_times_the_commands_in_new_processes(tmp_path):
    res = _run_json(tmp_path, "bench_startup", "--repeats", "1")
    assert res["parser_imports"] == []
    assert "sklearn" not in res["recognition_imports"] and "skops" not in res["recognition_imports"]
    assert {"dlib", "emrec.recognizer"} <= set(res["recognition_imports"])
    assert set(res["median_s"]) >= {"emrec --help", "emrec recognize, version 1 model (the baseline)",
                                    "emrec recognize (the sample)"}
    assert all(s > 0 for s in res["median_s"].values())
    assert res["ratio"]["emrec recognize, version 1 model (the baseline)"] == 1
    # a process holding dlib's 68-point model (~100 MB on disk) and OpenCV: more than a parser's
    assert res["peak_mb"]["emrec recognize (the sample)"] > res["peak_mb"]["emrec --help"] + 50


@needs_london
def test_bench_large_compares_one_step_and_halving_on_a_phone_photo(tmp_path):
    res = _run_json(tmp_path, "bench_large", "--limit", "1", "--repeats", "1")
    for points in ("landmarks", "contour"):
        ms = res["speed"][points]
        assert set(ms) == {"one step", "halving"} and all(m["total"] > m["read"] > 0 for m in ms.values())
        rows = res["accuracy"][points]
        assert list(rows) == ["own size (1350 px)", "x2, one step", "x2, halving"]
        # the first neutral and the first smiling face, found at every size either way
        assert all(row["images"] == 2 and row["recognised"] == 1.0 and row["point_faces"] == 1 for row in rows.values())
        assert all(row["point_error"] < 0.2 for row in rows.values())


@needs_london
def test_bench_confidence_measures_the_shipped_models_probabilities_on_london(tmp_path):
    res = _run_json(tmp_path, "bench_confidence", "--seeds", "0", "--limit", "2")
    assert "taiwanese" not in res
    rows = res["frl_london"]
    assert set(rows) == {f"model_{points}.json, {stage}" for points in ("landmarks", "contour")
                         for stage in ("single", "regional roi1", "regional roi2")}
    for row in rows.values():
        assert 0 < row["n"] <= 4 and 0.0 <= row["ece"] <= 1.0 and 0.0 < row["mean_confidence"] <= 1.0
        # Answered at a higher threshold: never more faces.
        shares = [row["coverage"][t]["share"] for t in ("0.3", "0.5", "0.7", "0.9")]
        assert shares == sorted(shares, reverse=True) and shares[0] <= 1.0
