"""The web GUI in a real browser: Debian's chromium, headless, driven by Playwright (Python),
against `emrec serve` started as a user starts it, on 127.0.0.1 and a free port.

The tests go through the four views in order, as a user would (they share one page): upload the
sample and see the emotion, the detailed view with its step images, training on a small labelled
folder (and recognising meanwhile), evaluation with its confusion matrices and ROC graph. Each
view's screenshot is saved under $EMREC_TEST_OUTPUT (default out/test-web/). With
EMREC_UPDATE_SCREENSHOTS=1 they are also written as docs/screenshots/web_*.png for the README, and
the run trains and evaluates on the thesis's person-independent 55/45 partition of the whole set
(appendix E.2's "55 Training - 45 Testing") instead of a few images, which takes minutes.

Chromium comes from Debian (`tools/setup.sh test` installs it with apt, and Playwright with pip);
no `playwright install`. The taiwanese images are used in place (a manifest in tmp lists them).
"""

from __future__ import annotations

import csv
import os
import re
import shutil
import tempfile
import time
from pathlib import Path

import httpx
import pytest

from emrec import EMOTIONS, Recognizer, load_dataset
from emrec.datasets import person_split
from emrec.facs import AU_NAMES
from emrec.steps import STEP_NAMES

sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright is not installed: tools/setup.sh test")
from serving import emrec_serve  # noqa: E402  (the tests folder)
from test_web_api import taiwanese_roots  # noqa: E402  (the same small labelled folders as the API tests)

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--headless", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--disable-quic", "--no-first-run"]
REPO = Path(__file__).resolve().parents[1]
OUTPUT = Path(os.environ.get("EMREC_TEST_OUTPUT", REPO / "out" / "test-web"))
DOC_SCREENSHOTS = REPO / "docs" / "screenshots"
UPDATE_SCREENSHOTS = os.environ.get("EMREC_UPDATE_SCREENSHOTS") == "1"
# ms, a training or evaluation on ~20 images (on the 55/45 partition: ~700 images and a grid search)
JOB_TIMEOUT = 1_800_000 if UPDATE_SCREENSHOTS else 150_000
UI_TIMEOUT = 30_000  # ms, anything else the page does

pytestmark = pytest.mark.skipif(not Path(CHROMIUM).exists(),
                                reason=f"{CHROMIUM} is missing: run tools/setup.sh test (installs Debian's chromium)")


def screenshot(page, view: str) -> Path:
    OUTPUT.mkdir(parents=True, exist_ok=True)
    path = OUTPUT / f"web_{view}.png"
    page.screenshot(path=str(path), full_page=True)
    if UPDATE_SCREENSHOTS:
        DOC_SCREENSHOTS.mkdir(parents=True, exist_ok=True)
        shutil.copy(path, DOC_SCREENSHOTS / path.name)
    return path


def poll(page, script: str, timeout: float = UI_TIMEOUT / 1000):
    """Evaluate `script` until it is truthy (page.wait_for_function evaluates strings, which the
    page's Content-Security-Policy forbids, rightly)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = page.evaluate(script)
        if value:
            return value
        time.sleep(0.1)
    pytest.fail(f"still false after {timeout} s: {script}")


# --------------------------------------------------------------------------- the server and the browser


def thesis_partition_roots(taiwanese: Path, folder: Path) -> None:
    """folder/training and folder/evaluation manifests of the person-independent 55/45 split."""
    ds = load_dataset(taiwanese)
    for part, indices in zip(("training", "evaluation"), person_split(ds, 0.55)):
        (folder / part).mkdir()
        with open(folder / part / "manifest.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["file", "subject", "emotion"])
            w.writerows([ds[i].path, ds[i].subject, ds[i].emotion] for i in indices)


@pytest.fixture(scope="module")
def data_root(taiwanese, tmp_path_factory, fixture_images) -> Path:
    """training/ and evaluation/ manifests into the taiwanese set, and one London face in images/."""
    folder = tmp_path_factory.mktemp("web_root")
    (thesis_partition_roots if UPDATE_SCREENSHOTS else taiwanese_roots)(taiwanese, folder)
    (folder / "images").mkdir()
    shutil.copy(fixture_images[3], folder / "images" / fixture_images[3].name)
    return folder


@pytest.fixture(scope="module")
def sizes(data_root) -> dict[str, int]:
    """Images listed in each part's manifest."""
    return {part: len(list(csv.reader(open(data_root / part / "manifest.csv")))) - 1 for part in ("training", "evaluation")}


@pytest.fixture(scope="module")
def server(data_root, taiwanese, tmp_path_factory):
    """`emrec serve` on 127.0.0.1 and a free port (tests/serving.py); stopped at the end."""
    work = tmp_path_factory.mktemp("server")
    log_path = work / "server.log"
    args = ["--data-root", str(data_root), str(taiwanese), "--model-out", str(work / "model.json")]
    with emrec_serve(args, cwd=work, log_path=log_path) as base:
        yield {"url": base, "model": work / "model.json", "log": log_path}


@pytest.fixture(scope="module")
def browser_page(server):
    """One page in a headless chromium with a fresh profile; closed at the end."""
    with sync_api.sync_playwright() as p, tempfile.TemporaryDirectory(prefix="emrec-chromium-") as profile:
        context = p.chromium.launch_persistent_context(
            profile, executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS,
            viewport={"width": 1280, "height": 900})
        try:
            context.set_default_timeout(UI_TIMEOUT)
            page = context.new_page()
            problems: list[str] = []
            page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
            page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
            page.goto(server["url"])
            sync_api.expect(page.locator("#status")).to_contain_text("Ready")
            yield page, problems
        finally:
            context.close()


@pytest.fixture(scope="module")
def page(browser_page):
    return browser_page[0]


def expected_errors(problems: list[str], *allowed: str) -> list[str]:
    """Console errors other than the failed requests a test causes on purpose."""
    return [p for p in problems if not any(a in p for a in allowed)]


# --------------------------------------------------------------------------- 1. overview


def test_overview_load_by_path_and_errors_in_words(page, data_root, fixture_images):
    expect = sync_api.expect
    name = fixture_images[3].name
    page.fill("#image-path", "/etc/hostname")
    page.click("#image-load")
    expect(page.locator("#overview-error")).to_contain_text("outside the data roots")
    page.fill("#image-path", f"images/{name}")
    page.click("#image-load")
    expect(page.locator("#overview-error")).to_be_hidden()
    assert poll(page, "() => { const i = document.getElementById('input-image'); return i.complete && i.naturalWidth; }") == 600
    page.click("#start-afers")
    expect(page.locator("#overview-result")).to_be_visible()
    assert page.text_content("#emotion-distances") in EMOTIONS


def test_overview_no_face_is_shown_in_words(page, tmp_path):
    import cv2
    import numpy as np

    wall = tmp_path / "wall.png"
    cv2.imwrite(str(wall), np.full((240, 320, 3), 128, np.uint8))
    page.set_input_files("#file-input", str(wall))
    page.click("#start-afers")
    error = page.locator("#overview-error")
    sync_api.expect(error).to_contain_text("face detection failed: no face found")
    sync_api.expect(page.locator("#overview-result")).to_be_hidden()


def test_overview_says_a_face_was_found_by_the_fallback_detector(page, tmp_path):
    import cv2

    from emrec.imageio import read_image
    from test_blazeface import MASKED, masked  # noqa: E402  (the tests folder: a mask the cascade misses)

    path = tmp_path / "masked.jpg"
    cv2.imwrite(str(path), masked(read_image(MASKED)))
    page.set_input_files("#file-input", str(path))
    page.click("#start-afers")
    sync_api.expect(page.locator("#overview-result")).to_be_visible()
    sync_api.expect(page.locator("#status")).to_contain_text("found by the fallback detector (BlazeFace)")


def test_overview_both_detectors_adds_the_masked_face_the_cascade_missed(page, tmp_path):
    import cv2

    from test_blazeface import masked_group  # noqa: E402  (the tests folder)

    path = tmp_path / "group.png"
    cv2.imwrite(str(path), masked_group())
    page.click("#tab-overview")
    page.set_input_files("#file-input", str(path))
    sync_api.expect(page.locator("#both-detectors")).not_to_be_checked()  # the server's: off
    page.click("#start-afers")
    sync_api.expect(page.locator("#status")).to_contain_text("1 more face outlined in blue.")
    page.check("#both-detectors")
    page.click("#start-afers")
    sync_api.expect(page.locator("#status")).to_contain_text("2 more faces outlined in blue (1 found by the fallback detector).")
    sync_api.expect(page.locator("#overlay rect.other-face")).to_have_count(2)
    titles = page.locator("#overlay rect.other-face title").all_text_contents()
    assert sum(t.endswith("; found by the fallback detector") for t in titles) == 1, titles
    page.uncheck("#both-detectors")


def test_overview_drag_and_drop(page, fixture_images):
    data = list(fixture_images[1].read_bytes())
    transfer = page.evaluate_handle(
        "(bytes) => { const t = new DataTransfer();"
        " t.items.add(new File([new Uint8Array(bytes)], 'dropped_happy.jpg', {type: 'image/jpeg'})); return t; }", data)
    page.dispatch_event("#drop-zone", "drop", {"dataTransfer": transfer})
    sync_api.expect(page.locator("#image-name")).to_contain_text("dropped_happy.jpg")
    assert poll(page, "() => { const i = document.getElementById('input-image'); return i.complete && i.naturalWidth; }") == 600


def test_overview_upload_the_sample_and_see_the_emotion(page, sample_image, browser_page):
    expect = sync_api.expect
    page.set_input_files("#file-input", str(sample_image))
    expect(page.locator("#start-afers")).to_be_enabled()
    page.click("#start-afers")
    expect(page.locator("#overview-result")).to_be_visible()
    truth = Recognizer().recognize(sample_image)  # the served model is the shipped one
    expect(page.locator("#emotion")).to_have_text(truth.emotion)
    expect(page.locator("#emotion-distances")).to_have_text(truth.emotions["distances"])
    expect(page.locator("#emotion-angles")).to_have_text(truth.emotion_by_angles)
    # How sure: the stage's seven probabilities as bars, the answer's first, as wide as its share.
    bars = page.locator("#probabilities .bar")
    expect(bars).to_have_count(7)
    assert bars.first.locator(".bar-name").text_content() == truth.emotion
    assert bars.first.locator(".bar-value").text_content() == f"{truth.confidence:.2f}"
    fill = page.eval_on_selector("#probabilities .bar-fill", "e => e.getBoundingClientRect().width / e.parentElement.getBoundingClientRect().width")
    assert fill == pytest.approx(truth.confidence, abs=0.01)
    # Why: the regional stage's AUs of both regions, named (the sample smiles: AU12 in ROI2).
    aus = truth.aus["regional"]
    shown = page.text_content("#aus-regional")
    assert 12 in aus["roi2"] and "AU12 Lip corner puller" in shown
    assert all(f"AU{a} {AU_NAMES[a]}" in shown for roi in ("roi1", "roi2") for a in aus[roi]), shown
    # Each region's reading with its probability.
    sure = [truth.au_probabilities[roi][str(truth.au_codes["regional"][roi])] for roi in ("roi1", "roi2")]
    assert re.fullmatch(rf".+ \({sure[0]:.2f}\); .+ \({sure[1]:.2f}\)", shown), shown
    assert re.fullmatch(r"\d+\.\d ms \(round trip \d+ ms\)", page.text_content("#computation-time"))
    # The face box and the 19 points drawn over the image, in its pixel coordinates.
    assert page.get_attribute("#overlay", "viewBox") == "0 0 800 800"
    assert page.locator("#overlay circle.point").count() == 19
    box = [float(page.get_attribute("#overlay rect.box", a)) for a in ("x", "y", "width", "height")]
    assert box == [float(v) for v in truth.face["box"]]
    img, svg = page.locator("#input-image").bounding_box(), page.locator("#overlay").bounding_box()
    assert abs(img["width"] - svg["width"]) < 1 and abs(img["height"] - svg["height"]) < 1
    screenshot(page, "overview")
    problems = expected_errors(browser_page[1], "status of 403", "status of 422")
    assert not problems, problems


# --------------------------------------------------------------------------- 2. detailed view


def test_detailed_view_shows_every_step_and_the_au_codes(page, sample_image):
    page.click("#tab-detailed")
    sync_api.expect(page.locator("#view-detailed")).to_be_visible()
    figures = page.locator("#step-grid figure")
    sync_api.expect(figures).to_have_count(len(STEP_NAMES))
    assert [figures.nth(i).get_attribute("data-step") for i in range(len(STEP_NAMES))] == list(STEP_NAMES)
    loaded = poll(page, "() => { const imgs = [...document.querySelectorAll('#step-grid img')];"
                        " return imgs.every(i => i.complete && i.naturalWidth > 0) && imgs.length; }")
    assert loaded == 13
    truth = Recognizer().recognize(sample_image)
    table = page.text_content("#au-table")
    assert set(truth.au_codes) == {"distances", "angles", "regional"}  # the shipped model has the regional stage
    assert "by the region's appearance" in table
    for kind in truth.au_codes:
        for roi in ("roi1", "roi2"):
            assert f"AU-code {truth.au_codes[kind][roi]}" in table
    for au in {a for kind in truth.aus.values() for aus in kind.values() for a in aus}:
        assert f"AU{au} {AU_NAMES[au]}" in table
    screenshot(page, "detailed")


def test_overview_several_faces_outlines_every_face(page, two_faces_image):
    """The emotion and the points are the closest face's; the other face is a blue box."""
    page.click("#tab-overview")
    page.set_input_files("#file-input", str(two_faces_image))
    page.click("#start-afers")
    truth = Recognizer().recognize(two_faces_image)
    sync_api.expect(page.locator("#status")).to_contain_text("1 more face outlined")
    sync_api.expect(page.locator("#emotion")).to_have_text(truth.emotion)
    assert page.locator("#overlay circle.point").count() == 19
    box = [float(page.get_attribute("#overlay rect.box", a)) for a in ("x", "y", "width", "height")]
    other = [float(page.get_attribute("#overlay rect.other-face", a)) for a in ("x", "y", "width", "height")]
    assert (box, other) == ([float(v) for v in truth.faces[0].face["box"]], [float(v) for v in truth.faces[1].face["box"]])


def test_overview_smallest_face_finds_a_groups_faces(page, group_image):
    """The twelve faces of a group photo are under the server's smallest face; choosing 1/10 in
    the Overview finds them, for that recognition only."""
    page.click("#tab-overview")
    page.set_input_files("#file-input", str(group_image[0]))
    page.select_option("#min-face", "0.1")
    page.click("#start-afers")
    sync_api.expect(page.locator("#status")).to_contain_text("more faces outlined")
    assert page.locator("#overlay rect.other-face").count() >= 9
    page.select_option("#min-face", "")  # the server's again: none of the small faces
    page.click("#start-afers")
    sync_api.expect(page.locator("#overlay rect.other-face")).to_have_count(0)


# --------------------------------------------------------------------------- 3. training


def test_training_load_start_and_see_the_result_while_the_page_stays_usable(page, data_root, server, sizes):
    expect = sync_api.expect
    page.click("#tab-training")
    path = page.locator("#training-path")
    expect(path).to_have_value(str(data_root / "training"))  # the default, as the thesis's ../training/
    path.fill("/etc")
    page.click("#training-load")
    expect(page.locator("#training-error")).to_contain_text("outside the data roots")
    expect(page.locator("#training-start")).to_be_disabled()
    path.fill(str(data_root / "training"))
    page.click("#training-load")
    # The options start as the served model is made (the shipped one: landmarks, eyes levelled,
    # answering by the single stage), so that retraining keeps the system in use.
    expect(page.locator("#training-points")).to_have_value("landmarks")
    expect(page.locator("#training-align")).to_be_checked()
    expect(page.locator("#training-stage")).to_have_value("single")
    n = sizes["training"]
    expect(page.locator("#training-dataset")).to_contain_text(f"{n} labelled images")
    expect(page.locator("#training-dataset")).to_contain_text("Every image could be labelled")
    page.click("#training-start")
    expect(page.locator("#training-job")).to_be_visible()
    # While the job runs, the other views work: recognise the sample again.
    assert httpx.get(server["url"] + "api/health").json()["job"] is not None
    page.click("#tab-overview")
    page.click("#start-afers")
    expect(page.locator("#status")).to_contain_text("Recognised")
    page.click("#tab-training")
    result = page.locator("#training-result")
    expect(result).to_be_visible(timeout=JOB_TIMEOUT)
    expect(result).to_contain_text("Number of images trained")
    trained = int(result.locator("dd").first.text_content())
    assert n * 2 // 3 <= trained <= n  # images whose feature points fail are left out, and listed
    expect(result).to_contain_text(str(server["model"]))
    expect(page.locator("#trained-points")).to_have_text("landmarks, eyes levelled")
    expect(page.locator("#trained-stage")).to_have_text("single-phase classifier")
    expect(page.locator("#training-status")).to_contain_text(f"{n} / {n}")
    assert server["model"].is_file()
    expect(page.locator("#model-info")).to_contain_text(f"trained on {trained} images")
    screenshot(page, "training")


# --------------------------------------------------------------------------- 4. evaluation


def test_evaluation_shows_accuracy_confusion_matrices_and_roc(page, data_root, browser_page, sizes):
    expect = sync_api.expect
    page.click("#tab-evaluation")
    expect(page.locator("#evaluation-path")).to_have_value(str(data_root / "evaluation"))
    page.click("#evaluation-load")
    n = sizes["evaluation"]
    expect(page.locator("#evaluation-dataset")).to_contain_text(f"{n} labelled images")
    page.click("#evaluation-start")
    result = page.locator("#evaluation-result")
    expect(result).to_be_visible(timeout=JOB_TIMEOUT)
    # The thesis's two answers, then the stages beyond it that the model has (fusion, single); the
    # one whose answer the model gives is marked: the single stage, for the model the training
    # test wrote as for the shipped one it was made like (where this test runs alone).
    labels = ("distance parameters", "angle parameters", "fusion of the ROI SVMs", "single-phase classifier")
    for label in ("Number of images", "Computation time", *(f"Accuracy, {lab}" for lab in labels)):
        expect(result).to_contain_text(label)
    figures = page.locator("#evaluation-figures dt").all_text_contents()
    assert [f for f in figures if f.endswith("(the model's answer)")] == [
        "Accuracy, single-phase classifier (the model's answer)"], figures
    for kind in ("distances", "angles", "fusion", "single"):
        assert re.fullmatch(r"\d+\.\d\d %", page.text_content(f"#accuracy-{kind}"))
    # The AU accuracy per ROI: the thesis's ROI SVMs by each parameter type, the regional stage.
    for kind in ("distances", "angles", "regional"):
        assert re.fullmatch(r"\d+\.\d\d % / \d+\.\d\d %", page.text_content(f"#au-accuracy-{kind}"))
    expect(result).to_contain_text("AU accuracy ROI1 / ROI2, by the region's appearance (regional stage)")
    # The probabilities of the stages that give them, against how often those answers are right.
    for kind in ("fusion", "single"):
        assert re.fullmatch(r"calibration error [01]\.\d{3}; mean probability [01]\.\d\d for \d+\.\d\d % right",
                            page.text_content(f"#calibration-{kind}"))
    assert page.locator("#calibration-distances").count() == 0  # the thesis's stage votes
    tables = page.locator("table.confusion")
    expect(tables).to_have_count(4)
    for i, label in enumerate(labels):
        expect(tables.nth(i).locator("caption")).to_contain_text(label)
        rows = tables.nth(i).locator("tbody tr")
        expect(rows).to_have_count(7)
        expect(rows.first.locator("td")).to_have_count(8)  # seven emotions and "failed"
        counts = [int(t) for t in tables.nth(i).locator("tbody td").all_text_contents()]
        assert sum(counts) == n
    expect(page.locator("#roc .roc-point")).to_have_count(28)  # 7 emotions x 4 answers
    for shape, count in (("circle", 7), ("rect", 7), ("polygon", 14)):  # diamonds and triangles
        expect(page.locator(f"#roc {shape}.roc-point")).to_have_count(count)
    expect(page.locator("#roc-key")).to_have_text("\u25cf distance parameters, \u25a1 angle parameters, "
                                                  "\u25c7 fusion of the ROI SVMs, \u25b2 single-phase classifier")
    screenshot(page, "evaluation")
    problems = expected_errors(browser_page[1], "status of 403", "status of 422")
    assert not problems, problems
