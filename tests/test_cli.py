"""The `emrec` command: recognize, evaluate, train, run as a user runs them (a subprocess).

Errors a user can cause (bad data, a damaged model, a wrong command) end with exit code 2 and
one readable line, never a traceback. The taiwanese set is used in place through a manifest of
absolute paths; nothing of it is copied.
"""

from __future__ import annotations

import csv
import json
import re
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pytest

import emrec
from emrec import EMOTIONS, Recognizer, facs, load_dataset
from emrec.points import POINT_IDS
from emrec.recognizer import default_model_path, sample_image_path
from emrec.steps import STEP_NAMES

REPO = Path(__file__).resolve().parents[1]
FIXTURES = Path(__file__).parent / "fixtures"
TIMEOUT = 600
CONSOLE_SCRIPT = Path(sys.executable).parent / "emrec"


def run(*args: str, cwd: Path | None = None, script: bool = False) -> subprocess.CompletedProcess:
    cmd = [str(CONSOLE_SCRIPT)] if script else [sys.executable, "-m", "emrec.cli"]
    return subprocess.run([*cmd, *map(str, args)], capture_output=True, text=True, timeout=TIMEOUT, cwd=cwd or REPO)


def assert_clean_error(proc: subprocess.CompletedProcess, *words: str) -> str:
    """Exit code 2, no traceback, one `emrec: error:` message holding every word."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    errors = [line for line in proc.stderr.splitlines() if line.startswith("emrec: error:")]
    assert len(errors) == 1, proc.stderr
    for w in words:
        assert w in errors[0], (w, errors[0])
    return errors[0]


# --------------------------------------------------------------------------- recognize


def test_recognize_without_images_uses_the_shipped_sample():
    proc = run("recognize")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1, proc.stdout
    sample = str(sample_image_path())
    assert lines[0].startswith(f"{sample}: ")
    # The shipped model publishes the single-phase stage's emotion; the AU codes are the thesis's
    # SVMs', whose emotions the line names beside it.
    # Its probability (emrec.emotion: the temperature fitted on held-out persons) comes first.
    m = re.match(rf"{re.escape(sample)}: (\w+) \(probability (0\.\d\d|1\.00); single stage; thesis: (\w+), angles: (\w+)\) "
                 rf"AU codes ROI1 \d+ ROI2 \d+ \(angles: \d+, \d+; regional: (\d+) at (0\.\d\d|1\.00), (\d+) at (0\.\d\d|1\.00)\) "
                 rf".* ms$", lines[0])
    assert m, lines[0]
    assert all(m[i] in EMOTIONS for i in (1, 3, 4))
    # The regional stage's codes (emrec.regional) are the library's, Table 5.3 codes.
    lib = Recognizer().recognize(sample)
    assert (int(m[5]), int(m[7])) == (lib.au_codes["regional"]["roi1"], lib.au_codes["regional"]["roi2"])
    # Each with its probability (emrec.confidence), the library's.
    assert float(m[6]) == pytest.approx(lib.au_probabilities["roi1"][m[5]], abs=0.005)
    assert float(m[8]) == pytest.approx(lib.au_probabilities["roi2"][m[7]], abs=0.005)
    assert float(m[2]) == pytest.approx(lib.confidence, abs=0.005)
    thesis = run("recognize", "--stage", "thesis")
    m = re.match(rf"{re.escape(sample)}: (\w+) \(angles: (\w+)\) AU codes ROI1 \d+ ROI2 \d+ .* ms$", thesis.stdout.strip())
    assert m and all(g in EMOTIONS for g in m.groups()), thesis.stdout


def test_recognize_verbose_spells_out_the_aus():
    """-v: the AUs by distances (the thesis's terminal) and of the regions, with their names."""
    proc = run("-v", "recognize")
    assert proc.returncode == 0, proc.stderr
    lib = Recognizer().recognize(sample_image_path())
    for words, kind in (("AUs by distances", "distances"), ("AUs of the regions", "regional")):
        codes = lib.au_codes[kind]
        expected = f"{words}: ROI1 {facs.describe_code(codes['roi1'])}; ROI2 {facs.describe_code(codes['roi2'])}"
        assert expected in proc.stderr, proc.stderr
    assert "ROI2 12+25 (Lip corner puller, Lips part)" in proc.stderr  # the sample smiles


def test_recognize_console_script_is_installed():
    assert CONSOLE_SCRIPT.is_file(), CONSOLE_SCRIPT
    proc = run("--version", script=True)
    assert proc.returncode == 0 and proc.stdout.strip() == f"emrec {emrec.__version__}"


def test_python_m_emrec_is_the_command():
    proc = subprocess.run([sys.executable, "-m", "emrec", "--version"], capture_output=True, text=True, timeout=TIMEOUT, cwd=REPO)
    assert proc.returncode == 0 and proc.stdout.strip() == f"emrec {emrec.__version__}"
    proc = subprocess.run([sys.executable, "-m", "emrec", "bogus"], capture_output=True, text=True, timeout=TIMEOUT, cwd=REPO)
    assert proc.returncode == 2 and proc.stderr.startswith("usage: emrec")


def test_recognize_json_of_the_sample():
    proc = run("recognize", "--json")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1
    r = json.loads(lines[0])
    for key in ("emotion", "emotion_by_angles", "au_codes", "points", "wrinkles", "timings_ms"):
        assert key in r, key
    assert r["emotion"] in EMOTIONS and r["emotion_by_angles"] in EMOTIONS
    assert set(r["au_codes"]) == {"distances", "angles", "regional"}
    assert set(r["aus"]["regional"]) == {"roi1", "roi2"}
    for codes in r["au_codes"].values():
        assert set(codes) == {"roi1", "roi2"} and all(isinstance(c, int) for c in codes.values())
    assert list(r["points"]) == list(POINT_IDS) and len(r["points"]) == 19
    assert all(re.fullmatch(r"\d+\.\d+", pid) for pid in r["points"])
    assert "8.3" in r["points"] and "9.15" in r["points"]
    h, w = cv2.imread(str(sample_image_path())).shape[:2]
    for x, y in r["points"].values():
        assert 0 <= x < w and 0 <= y < h
    assert set(r["wrinkles"]) == {"roi1", "roi2"} and set(r["wrinkles"].values()) <= {0, 1}
    assert r["timings_ms"]["total"] > 0
    # The command prints what the library computes.
    lib = Recognizer().recognize(sample_image_path())
    assert r["emotion"] == lib.emotion and r["au_codes"] == lib.au_codes and r["face"] == lib.face


def test_recognize_several_faces_line_json_and_all_faces(two_faces_image):
    """The default line is the closest face's; --all-faces a line per face; --json every face."""
    two_faces = two_faces_image
    lib = Recognizer().recognize(two_faces)
    assert len(lib.faces) == 2
    line = run("recognize", two_faces)
    assert line.returncode == 0, line.stderr
    assert re.fullmatch(rf"{re.escape(str(two_faces))}: {lib.emotion} \(probability {lib.confidence:.2f}; single stage; "
                        rf"thesis: {lib.emotions['distances']}, "
                        rf"angles: {lib.emotion_by_angles}\) .* ms\n", line.stdout), line.stdout
    every = run("recognize", "--all-faces", two_faces)
    assert every.returncode == 0, every.stderr
    lines = every.stdout.splitlines()
    assert len(lines) == 2, every.stdout
    for i, (text, face) in enumerate(zip(lines, lib.faces)):
        assert text.startswith(f"{two_faces} face {i} {face.face['box']}: {face.emotion} (probability "
                               f"{face.confidence:.2f}; single stage; "
                               f"thesis: {face.emotions['distances']}, angles: {face.emotion_by_angles}) AU codes")
    proc = run("recognize", "--json", two_faces)
    r = json.loads(proc.stdout)
    assert r["emotion"] == lib.emotion and r["faces_found"] == 2
    assert [f["face"]["box"] for f in r["faces"]] == [f.face["box"] for f in lib.faces]
    assert r["faces"][1]["emotion"] == lib.faces[1].emotion and r["faces"][1]["error"] is None


def test_recognize_steps_writes_every_step_image(tmp_path):
    out = tmp_path / "steps"
    proc = run("recognize", "--steps", out, FIXTURES / "london_002_happy.jpg")
    assert proc.returncode == 0, proc.stderr
    folder = out / "london_002_happy"
    written = sorted(p.name for p in folder.iterdir())
    assert written == sorted(f"{name}.png" for name in STEP_NAMES)
    for name in STEP_NAMES:
        img = cv2.imread(str(folder / f"{name}.png"))
        assert img is not None and img.ndim == 3 and img.shape[2] == 3, name
    assert cv2.imread(str(folder / "01_input.png")).shape == (600, 600, 3)
    assert cv2.imread(str(folder / "08_feature_points.png")).shape == (300, 270, 3)
    assert not [p for p in folder.iterdir() if p.name.startswith(".")], "no temporary files left"


def test_recognize_steps_of_the_sample(tmp_path):
    proc = run("recognize", "--steps", tmp_path)
    assert proc.returncode == 0, proc.stderr
    stem = sample_image_path().stem
    assert {p.stem for p in (tmp_path / stem).glob("*.png")} == set(STEP_NAMES)


def test_recognize_steps_skips_a_failed_image_and_keeps_going(tmp_path):
    empty = tmp_path / "empty.jpg"
    empty.write_bytes(b"")
    out = tmp_path / "steps"
    proc = run("recognize", "--steps", out, empty, FIXTURES / "london_003_happy.jpg")
    assert proc.returncode == 0, proc.stderr
    assert not (out / "empty").exists()
    assert len(list((out / "london_003_happy").glob("*.png"))) == len(STEP_NAMES)


def test_recognize_exit_code_says_whether_any_image_was_recognised(tmp_path):
    """1 where every image failed, with --steps too (whose step images of the failed image once
    replaced the list the exit code was counted against), 0 where one was recognised."""
    blank, grey = tmp_path / "blank.png", tmp_path / "grey.png"
    cv2.imwrite(str(blank), np.full((120, 160), 128, np.uint8))
    cv2.imwrite(str(grey), np.full((240, 320), 90, np.uint8))
    out = tmp_path / "steps"
    failed = run("recognize", "--steps", out, blank, grey)
    assert failed.returncode == 1, (failed.stdout, failed.stderr)
    assert failed.stdout.splitlines() == [f"{f}: error: face detection failed: no face found" for f in (blank, grey)]
    assert (out / "blank").is_dir()  # the steps reached before the failure are written
    mixed = run("recognize", blank, FIXTURES / "london_003_happy.jpg")
    assert mixed.returncode == 0, mixed.stderr


def test_recognize_a_folder_recognises_every_image_below_it(tmp_path):
    """A folder stands for its image files (sub-folders too, sorted, hidden and non-image files
    left out); a folder without images is one error line and counts as a failed input."""
    photos, empty = tmp_path / "photos", tmp_path / "empty"
    (photos / "sub").mkdir(parents=True)
    (photos / ".hidden").mkdir()
    empty.mkdir()
    shutil.copy(FIXTURES / "london_003_happy.jpg", photos / "b.jpg")
    shutil.copy(FIXTURES / "london_003_neutral.jpg", photos / "sub" / "a.jpg")
    shutil.copy(FIXTURES / "london_002_happy.jpg", photos / "sub" / "b.jpg")
    shutil.copy(FIXTURES / "london_003_happy.jpg", photos / ".hidden" / "c.jpg")
    (photos / "notes.txt").write_text("not an image")
    drawn = tmp_path / "drawn"
    proc = run("recognize", photos, empty, "--annotate", drawn)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[0].startswith(f"{empty}: error: read image failed: a folder with no image files")
    assert [line.split(": ")[0] for line in lines[1:]] == [str(photos / f) for f in ("b.jpg", "sub/a.jpg", "sub/b.jpg")]
    assert all(" AU codes ROI1 " in line for line in lines[1:]), lines
    # The outputs are named by the path in the folder: the two b.jpg stay apart.
    assert sorted(p.relative_to(drawn).as_posix() for p in drawn.rglob("*.png")) == [
        "photos/b.png", "photos/sub/a.png", "photos/sub/b.png"]
    only_empty = run("recognize", "--json", empty)
    assert only_empty.returncode == 1
    assert json.loads(only_empty.stdout)["error"] == {
        "step": "read image", "file": str(empty),
        "reason": "a folder with no image files (.jpg, .jpeg, .png, .bmp, .tif, .tiff, .pgm, .ppm, .webp)"}


def test_recognize_keeps_the_outputs_of_same_named_files_apart(tmp_path):
    """Two files of one name given one by one (and a name differing only in case) each get their
    own --annotate and --steps output: face, face-2, face-3."""
    for folder, name, fixture in (("a", "face.jpg", "london_003_happy.jpg"), ("b", "face.png", "london_003_neutral.jpg"),
                                  ("c", "FACE.jpg", "london_002_happy.jpg")):
        (tmp_path / folder).mkdir()
        image = cv2.imread(str(FIXTURES / fixture))
        cv2.imwrite(str(tmp_path / folder / name), image)
    drawn, steps = tmp_path / "drawn", tmp_path / "steps"
    inputs = [tmp_path / "a" / "face.jpg", tmp_path / "b" / "face.png", tmp_path / "c" / "FACE.jpg"]
    proc = run("recognize", "--annotate", drawn, "--steps", steps, *inputs)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in drawn.iterdir()) == ["FACE-3.png", "face-2.png", "face.png"]
    assert sorted(p.name for p in steps.iterdir()) == ["FACE-3", "face", "face-2"]
    # Each drawing is of its own input: the same size, different pictures.
    drawings = [cv2.imread(str(drawn / n)) for n in ("face.png", "face-2.png", "FACE-3.png")]
    assert all(d.shape == drawings[0].shape for d in drawings)
    assert all(np.abs(a.astype(int) - b).mean() > 5 for a, b in ((drawings[0], drawings[1]), (drawings[1], drawings[2])))


def test_recognize_min_face_finds_the_smaller_faces_of_a_group(group_image):
    """Twelve faces of ~1/6 of the image's height: below the default smallest face (1/5 of the
    shorter side), found with --min-face 0.1, each inside its own tile."""
    group, tile = group_image

    def boxes(*options):  # of every face found; none where detection failed
        proc = run("recognize", "--json", *options, group)
        assert proc.returncode in (0, 1), proc.stderr
        return [f["face"]["box"] for f in json.loads(proc.stdout).get("faces", [])]

    assert not any(b[2] < tile for b in boxes())  # the tiles' faces are too small by default
    found = boxes("--min-face", "0.1")
    tiles_hit = {(y // tile, x // tile) for x, y, w, h in found if x % tile + w <= tile and y % tile + h <= tile}
    assert len(tiles_hit) == len(found) >= 10, found  # each in a tile of its own; the cascade may miss one
    bad = run("recognize", "--min-face", "0", group)
    assert bad.returncode == 2 and "(0, 1]" in bad.stderr


def test_recognize_annotate_draws_every_face_and_the_failures(tmp_path, two_faces_image):
    """--annotate DIR: the input with the closest face's box (green) and points, the other faces'
    boxes (blue), or the failed step written on it; nothing for a file that can't be read."""
    blank, broken = tmp_path / "blank.png", tmp_path / "broken.jpg"
    cv2.imwrite(str(blank), np.full((240, 320, 3), 128, np.uint8))
    broken.write_text("not an image")
    out = tmp_path / "annotated"
    proc = run("recognize", "--annotate", out, two_faces_image, blank, broken, "--json")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.splitlines()[0])
    assert sorted(p.name for p in out.iterdir()) == ["blank.png", "two_faces.png"]
    drawn, given = cv2.imread(str(out / "two_faces.png")), cv2.imread(str(two_faces_image))
    assert drawn.shape == given.shape
    (x, y, w, h), (x2, y2, w2, h2) = (f["face"]["box"] for f in result["faces"])
    assert tuple(drawn[y + h // 2, x]) == (0, 200, 0)  # the closest face's box
    assert tuple(drawn[y2 + h2 // 2, x2]) == (255, 140, 60)  # the other face's
    px, py = (int(round(v)) for v in result["points"]["9.15"])
    assert tuple(drawn[py, px]) == (0, 0, 255)  # a feature point
    failed = cv2.imread(str(out / "blank.png"))
    assert failed.shape == (240, 320, 3) and (failed[:40] != 128).any() and (failed[60:] == 128).all()
    # An output that can't be written is a usage error, found before any image is recognised.
    for option in ("--annotate", "--steps"):
        assert_clean_error(run("recognize", option, broken, two_faces_image), option, str(broken), "cannot write")


# --------------------------------------------------------------------------- evaluate


@pytest.fixture()
def london_folder(tmp_path) -> Path:
    """neutral/ and happy/ with the six London fixtures (CC BY, already in the repository)."""
    root = tmp_path / "london"
    for emotion in ("neutral", "happy"):
        (root / emotion).mkdir(parents=True)
        for f in FIXTURES.glob(f"london_*_{emotion}.jpg"):
            shutil.copy(f, root / emotion / f.name)
    assert len(list(root.rglob("*.jpg"))) == 6
    return root


def test_evaluate_prints_confusion_matrices_and_accuracies(london_folder):
    proc = run("evaluate", london_folder, "-q")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    for kind in ("distances", "angles"):
        assert f"Emotion by {kind} parameters" in out
        assert re.search(rf"AU accuracy by {kind}: ROI1 \d+\.\d\d%, ROI2 \d+\.\d\d%", out)
    for stage in ("fusion", "single"):  # the shipped model's stages beyond the thesis
        assert f"Emotion by the {stage} stage" in out
    assert out.count("confusion matrix (rows: true class, columns: recognised class)") == 4
    accuracies = re.findall(r"^accuracy (\d+\.\d\d)% \((\d+)/(\d+) images, (\d+) failed\)$", out, re.M)
    assert len(accuracies) == 4, out
    for pct, hits, n, failed in accuracies:
        assert int(n) == 6 and int(failed) == 0 and 0 <= int(hits) <= 6
        assert float(pct) == pytest.approx(100 * int(hits) / 6, abs=0.01)
    for e in EMOTIONS:
        assert re.search(rf"^{e}\s+\d+", out, re.M), f"confusion matrix row of {e}"
    assert "evaluated 6 images" in out
    # The answer the model gives (the shipped model's single stage) is marked, and summed up last.
    assert re.findall(r"^Emotion by .*\(the model's answer\)$", out, re.M) == ["Emotion by the single stage (the model's answer)"]
    single = accuracies[3][0]
    assert out.rstrip().endswith(f"the model's answer (single stage): accuracy {single}%"), out[-200:]
    assert re.search(r"^AU accuracy of the regional stage \(emrec.regional\): ROI1 [\d.]+%, ROI2 [\d.]+%$", out, re.M), out
    # The probabilities of both stages that give them, measured against the labels.
    assert re.search(r"^Probabilities of the single stage \(the model's answer\): expected calibration error "
                     r"0\.\d{3}, log loss \d+\.\d{3}, mean probability of the answer 0\.\d\d against its accuracy "
                     r"\d+\.\d\d% \(6 faces\)$", out, re.M), out
    assert "Probabilities of the fusion stage:" in out
    assert "Probabilities of the regional stage's ROI1 codes:" in out and "Probabilities of the regional stage's ROI2 codes:" in out
    thesis = run("evaluate", london_folder, "-q", "--stage", "thesis").stdout
    assert "Emotion by distances parameters (the thesis's stage) (the model's answer)" in thesis


def test_evaluate_json_and_plots(london_folder, tmp_path):
    plots = tmp_path / "plots"
    proc = run("evaluate", london_folder, "--json", "--plots", plots, "-q")
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["n_images"] == 6
    assert set(report["accuracy"]) == {"distances", "angles", "fusion", "single"}
    # The AUs of the thesis's ROI SVMs, per parameter type, and of the regional stage.
    assert set(report["roi_accuracy"]) == {"distances", "angles", "regional"}
    for kind, acc in report["accuracy"].items():
        assert 0.0 <= acc <= 1.0
        for roi_acc in report["roi_accuracy"].get(kind, {}).values():
            assert 0.0 <= roi_acc <= 1.0
        matrix = np.array(report["evaluations"][kind]["matrix"])
        assert matrix.sum() == 6
        assert matrix.trace() == pytest.approx(acc * 6)
    assert report["failures"] == [] and report["unlabelled"] == []
    pngs = sorted(p.name for p in plots.glob("*.png"))
    assert pngs == ["confusion_angles.png", "confusion_distances.png", "confusion_fusion.png", "confusion_single.png",
                    "reliability.png", "roc.png"]
    # The calibration of the stages with probabilities: its accuracy is the stage's.
    assert set(report["calibration"]) == {"fusion", "single", "roi1_regional", "roi2_regional"}
    for stage, c in report["calibration"].items():
        right = report["roi_accuracy"]["regional"][stage[:4]] if stage.endswith("_regional") else report["accuracy"][stage]
        assert c["n"] == 6 and c["accuracy"] == pytest.approx(right)
        assert sum(b["n"] for b in c["bins"]) == 6 and 0.0 <= c["ece"] <= 1.0
    for p in plots.glob("*.png"):
        img = cv2.imread(str(p))
        assert img is not None and min(img.shape[:2]) > 100


def test_evaluate_scores_a_broken_image_as_failed_and_names_it(london_folder):
    broken = london_folder / "happy" / "london_009_happy.jpg"
    broken.write_bytes(FIXTURES.joinpath("london_001_happy.jpg").read_bytes()[:5000])
    proc = run("evaluate", london_folder, "-q")
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert f"{broken}: read image failed:" in proc.stderr
    assert len(re.findall(r"^accuracy .*\(\d+/7 images, 1 failed\)$", proc.stdout, re.M)) == 4
    proc = run("evaluate", london_folder, "-q", "--json")
    report = json.loads(proc.stdout)
    assert report["n_images"] == 7
    assert [f["file"] for f in report["failures"]] == [str(broken)]
    assert report["failures"][0]["step"] == "read image"


# --------------------------------------------------------------------------- train


def test_train_with_two_classes_names_the_missing_emotions(london_folder, tmp_path):
    model = tmp_path / "model.json"
    proc = run("train", london_folder, "--out", model, "-q")
    line = assert_clean_error(proc, "seven emotions")
    for e in ("surprised", "sad", "fearful", "angry", "disgusted"):
        assert e in line
    for e in ("happy", "neutral"):
        assert e not in line.split("none of:")[1]
    assert not model.exists()


@pytest.fixture(scope="module")
def small_taiwanese(taiwanese, tmp_path_factory) -> Path:
    """A manifest (in tmp) of 2 images per emotion of 3 persons, by absolute path into the set."""
    ds = load_dataset(taiwanese)
    picked, per = [], Counter()
    for s in ds:
        if s.subject in ("P01", "P02", "P03") and per[(s.subject, s.emotion)] < 2:
            per[(s.subject, s.emotion)] += 1
            picked.append(s)
    assert Counter(s.emotion for s in picked) == {e: 6 for e in EMOTIONS}
    manifest = tmp_path_factory.mktemp("small_taiwanese") / "manifest.csv"
    with open(manifest, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["file", "subject", "emotion"])
        for s in picked:
            assert Path(s.path).is_absolute()
            w.writerow([s.path, s.subject, s.emotion])
    check = load_dataset(manifest)  # absolute paths in a manifest are used as they are
    assert len(check) == 42 and not check.unlabelled
    assert {s.path for s in check} == {s.path for s in picked}
    return manifest


@pytest.fixture(scope="module")
def trained(small_taiwanese, tmp_path_factory):
    out = tmp_path_factory.mktemp("model") / "model.json"
    proc = run("train", small_taiwanese, "--out", out, "-q")
    return proc, out


def test_train_writes_a_model(trained):
    proc, model = trained
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert model.is_file()
    assert f"model written to {model}" in proc.stdout
    trained_on = re.search(r"trained on (\d+) images", proc.stdout)
    failed = re.findall(r"^  \S+: .+ failed: ", proc.stderr, re.M)  # one line per image that failed a step
    assert trained_on and int(trained_on[1]) + len(failed) == 42, proc.stderr
    for name in ("roi1_distances", "roi2_distances", "roi1_angles", "roi2_angles", "emotion"):
        assert re.search(rf"^\s+{name}\s+C=", proc.stdout, re.M), name
    # The temperatures of the stages that give probabilities (folds of faces: no persons given to group by).
    for name in ("single", "roi1_regional", "roi2_regional"):
        assert re.search(rf"^\s+{name}\s+probabilities at temperature \d+\.\d{{3}}, fitted on 5 held-out folds "
                         rf"\(log loss \d+\.\d{{3}}\)$", proc.stdout, re.M), proc.stdout
    assert not [p for p in model.parent.iterdir() if p.name != model.name], "no temporary files left"
    loaded = emrec.EmrecModel.load(model)
    assert loaded.metadata["trained_on"]["n_images"] == int(trained_on[1])
    assert loaded.metadata["trained_on"]["n_failed"] == len(failed)
    assert loaded.metadata["trained_on"]["n_persons"] == 3


def test_recognize_uses_the_trained_model(trained):
    proc, model = trained
    assert proc.returncode == 0, proc.stderr
    image = FIXTURES / "london_001_happy.jpg"
    out = run("recognize", "--json", "--model", model, image)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    ours = Recognizer(model).recognize(image)
    default = Recognizer().recognize(image)
    assert got["scores"] == json.loads(ours.to_json())["scores"]
    assert got["emotion"] == ours.emotion and got["au_codes"] == ours.au_codes
    assert got["scores"] != json.loads(default.to_json())["scores"], "the shipped model was used instead"


def test_failed_training_leaves_the_model_file_untouched(trained, tmp_path, london_folder):
    proc, model = trained
    assert proc.returncode == 0, proc.stderr
    target = tmp_path / "model.json"
    shutil.copy(model, target)
    before = target.read_bytes()
    empty = tmp_path / "empty_folder"
    empty.mkdir()
    assert_clean_error(run("train", empty, "--out", target, "-q"), str(empty))
    assert target.read_bytes() == before
    assert_clean_error(run("train", london_folder, "--out", target, "-q"), "none of")
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty_folder", "london", "model.json"]


def _manifest_with_faceless_neutral(small_taiwanese: Path, folder: Path) -> tuple[Path, Path]:
    """The small taiwanese manifest with its neutral images replaced by one faceless image."""
    rows = list(csv.reader(open(small_taiwanese, newline="")))
    faceless = folder / "faceless.png"
    assert cv2.imwrite(str(faceless), np.full((200, 200, 3), 128, np.uint8))
    manifest = folder / "manifest.csv"
    with open(manifest, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(rows[0])
        w.writerows(r for r in rows[1:] if r[2] != "neutral")
        w.writerow([str(faceless), "P99", "neutral"])
    return manifest, faceless


def test_training_that_fails_after_feature_extraction_leaves_the_model_untouched(small_taiwanese, trained, tmp_path):
    """Every emotion labelled, but the only neutral image has no face: the run extracts features,
    then stops because nothing of one class is left; the old model stays as it was."""
    proc, model = trained
    assert proc.returncode == 0, proc.stderr
    target = tmp_path / "model.json"
    shutil.copy(model, target)
    before = target.read_bytes()
    manifest, _ = _manifest_with_faceless_neutral(small_taiwanese, tmp_path)
    line = assert_clean_error(run("train", manifest, "--out", target, "-q"), "neutral")
    assert "after feature extraction" in line
    assert target.read_bytes() == before


def test_training_that_fails_after_feature_extraction_says_which_images_failed(small_taiwanese, tmp_path):
    """The images that failed a step are why a class is empty: the user must be told which and
    at which step (as a successful run lists them), not only that no neutral image is left."""
    manifest, faceless = _manifest_with_faceless_neutral(small_taiwanese, tmp_path)
    proc = run("train", manifest, "--out", tmp_path / "model.json", "-q")
    assert proc.returncode == 2
    assert f"{faceless}: face detection failed" in proc.stderr, proc.stderr


# --------------------------------------------------------------------------- bad models, bad commands


def test_recognize_with_a_truncated_model_is_a_clean_error(tmp_path):
    data = default_model_path().read_bytes()
    broken = tmp_path / "truncated_model.json"
    broken.write_bytes(data[: len(data) // 3])
    line = assert_clean_error(run("recognize", "--model", broken), str(broken))
    assert "truncated" in line or "model file" in line


def test_recognize_with_an_altered_model_is_a_clean_error(tmp_path):
    body = json.loads(default_model_path().read_text())
    body["metadata"]["scaled"] = not body["metadata"].get("scaled", True)
    altered = tmp_path / "altered.json"
    altered.write_text(json.dumps(body))
    assert_clean_error(run("recognize", "--model", altered), str(altered), "checksum")


def test_recognize_with_a_missing_or_foreign_model_is_a_clean_error(tmp_path):
    missing = tmp_path / "nope.json"
    assert_clean_error(run("recognize", "--model", missing), str(missing), "does not exist")
    foreign = tmp_path / "foreign.json"
    foreign.write_text('{"hello": "world"}')
    assert_clean_error(run("recognize", "--model", foreign), str(foreign), "not an emrec model")
    assert_clean_error(run("evaluate", FIXTURES, "--model", foreign, "-q"), str(foreign))


def test_evaluate_a_missing_dataset_is_a_clean_error(tmp_path):
    assert_clean_error(run("evaluate", tmp_path / "nowhere", "-q"), "does not exist")


@pytest.mark.parametrize("args", [[], ["bogus"], ["recognize", "--bogus"], ["train"], ["train", "data"]],
                         ids=["no args", "unknown command", "unknown option", "train without data", "train without --out"])
def test_bad_command_lines_are_usage_errors(args):
    proc = run(*args)
    assert proc.returncode == 2
    assert proc.stderr.startswith("usage: emrec"), proc.stderr
    assert "error:" in proc.stderr and "Traceback" not in proc.stderr
    assert proc.stdout == ""


#: What the recogniser imports (3-4 s on a slow machine) and the command line's parser must not.
HEAVY_MODULES = ("sklearn", "skops", "scipy", "pandas", "dlib", "emrec.recognizer")


@pytest.mark.parametrize("code", [
    "import emrec.cli; emrec.cli.build_parser()",
    "import emrec.cli; emrec.cli.main(['--version'])",
    "import emrec.cli; emrec.cli.main(['recognize', '--min-face', '2', 'x.jpg'])",
    "import emrec, emrec.facs; emrec.__version__, emrec.EMOTIONS, emrec.StepError",
], ids=["parser", "version", "argument error", "import emrec"])
def test_the_command_line_starts_without_the_recogniser(code):
    """`emrec --help`, `--version` and a mistyped argument answer without scikit-learn and skops
    (benchmarks/bench_startup.py: ~0.4 s instead of ~3.5)."""
    probe = (f"import sys\ntry:\n    {code}\nexcept SystemExit:\n    pass\n"
             f"print(' '.join(m for m in {HEAVY_MODULES!r} if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=TIMEOUT, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    assert not set(proc.stdout.split()) & set(HEAVY_MODULES), proc.stdout


def test_emrec_names_its_classes_on_first_use():
    """import emrec is light (PEP 562): its names load their modules when first used, and an unknown
    name is an AttributeError as for any module."""
    assert set(emrec.__all__) <= set(dir(emrec))
    assert emrec.Recognizer is Recognizer and emrec.load_dataset is load_dataset
    assert emrec.DetectorOptions().min_face_fraction == 0.2
    with pytest.raises(AttributeError, match="no attribute 'Recogniser'"):
        emrec.Recogniser  # noqa: B018
