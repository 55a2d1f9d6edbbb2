"""The REST API of `emrec serve` (emrec/web), through FastAPI's TestClient: every endpoint, and
the errors a user or another program can cause (bad uploads, paths outside the data roots,
symbolic links out of them, no face, unusable datasets, a second job, no model).

Training and evaluation use a few images of the research-only taiwanese set in place, through a
manifest in tmp listing their absolute paths (the set's folder is a second data root); nothing of
it is copied. Those tests skip where the set is absent.
"""

from __future__ import annotations

import csv
import json
import os
import struct
import time
import warnings
import zlib
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pytest

pytest.importorskip("fastapi", reason="the web extra is not installed: pip install 'emrec[web]'")
with warnings.catch_warnings():  # Starlette's notice about its httpx-based TestClient
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient  # noqa: E402

from emrec import EMOTIONS, EmrecModel, load_dataset  # noqa: E402
from emrec.facs import AU_NAMES  # noqa: E402
from emrec.points import POINT_IDS  # noqa: E402
from emrec.steps import STEP_NAMES  # noqa: E402
from emrec.web.app import LOOPBACK_HOSTS, create_app  # noqa: E402
from emrec.web.roots import OUTSIDE_REASON  # noqa: E402
from emrec.web.service import KEEP_RECOGNITIONS  # noqa: E402

JOB_TIMEOUT = 120  # seconds; a job on ~20 images takes a few


# --------------------------------------------------------------------------- helpers


def taiwanese_roots(taiwanese: Path, folder: Path) -> dict[str, Path]:
    """folder/training/manifest.csv (persons P01-P03) and folder/evaluation/manifest.csv (P05, P06):
    one image per person and emotion, listed by absolute path into the set (never copied)."""
    ds = load_dataset(taiwanese)
    parts = {"training": ("P01", "P02", "P03"), "evaluation": ("P05", "P06")}
    out = {}
    for part, persons in parts.items():
        seen, rows = set(), []
        for s in ds:
            if s.subject in persons and (s.subject, s.emotion) not in seen:
                seen.add((s.subject, s.emotion))
                rows.append(s)
        assert Counter(s.emotion for s in rows) == {e: len(persons) for e in EMOTIONS}, part
        (folder / part).mkdir(parents=True, exist_ok=True)
        with open(folder / part / "manifest.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["file", "subject", "emotion"])
            w.writerows([s.path, s.subject, s.emotion] for s in rows)
        out[part] = folder / part
    return out


def wait_for(client: TestClient, job_id: str, timeout: float = JOB_TIMEOUT) -> dict:
    """Poll a job until it is done or failed (bounded)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        job = client.get(f"/api/jobs/{job_id}").json()
        if job["state"] in ("done", "failed"):
            return job
        time.sleep(0.1)
    pytest.fail(f"job {job_id} did not finish within {timeout} s: {job}")


def upload(client: TestClient, data: bytes, name: str = "face.jpg", steps: bool = False, mime="image/jpeg"):
    return client.post("/api/recognitions" + ("?steps=true" if steps else ""), files={"image": (name, data, mime)})


def png_declaring(width: int, height: int) -> bytes:
    """A tiny PNG whose header declares width x height pixels (a decompression bomb's header)."""
    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(b"\x00" * 64)) + chunk(b"IEND", b""))


def assert_words(response, status: int, *words: str) -> dict:
    """The status, and a JSON body whose 'detail' is a sentence holding every word."""
    assert response.status_code == status, (response.status_code, response.text)
    body = response.json()
    assert isinstance(body["detail"], str) and body["detail"], body
    for w in words:
        assert w in body["detail"], (w, body["detail"])
    return body


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def root(tmp_path_factory, fixture_images) -> Path:
    """A data root: two London faces by file name, a non-image, a faceless image, an empty folder,
    and symbolic links inside it that lead outside every root."""
    root = tmp_path_factory.mktemp("root")
    outside = tmp_path_factory.mktemp("outside")
    for src in fixture_images[:2]:
        (root / src.name).write_bytes(src.read_bytes())
    (root / "notes.txt").write_text("not an image\n")
    cv2.imwrite(str(root / "wall.png"), np.full((240, 320, 3), 128, np.uint8))
    (root / "empty").mkdir()
    secret = outside / "secret_happy.jpg"
    secret.write_bytes(fixture_images[3].read_bytes())
    os.symlink(secret, root / "link_happy.jpg")  # a file link out of the root
    os.symlink(outside, root / "outside_dir")  # a folder link out of the root
    folder = root / "mixed"  # a dataset folder: one image inside, one link out
    folder.mkdir()
    (folder / "a_neutral.jpg").write_bytes(fixture_images[0].read_bytes())
    os.symlink(secret, folder / "b_happy.jpg")
    return root


@pytest.fixture(scope="module")
def client(root, tmp_path_factory):
    app = create_app("default", data_roots=[root], model_out=tmp_path_factory.mktemp("m") / "model.json")
    with TestClient(app) as c:
        yield c


@pytest.fixture(scope="module")
def sample_bytes(sample_image) -> bytes:
    return sample_image.read_bytes()


# --------------------------------------------------------------------------- service and page


def test_health_config_and_model(client, root):
    h = client.get("/api/health").json()
    assert h["status"] == "ok" and h["model"] is True and h["job"] is None
    c = client.get("/api/config").json()
    assert c["data_roots"] == [str(root)]
    assert c["emotions"] == list(EMOTIONS)
    assert c["au_names"] == {str(k): v for k, v in AU_NAMES.items()}
    assert [s["name"] for s in c["steps"]] == list(STEP_NAMES)
    assert c["max_upload_bytes"] == 10 * 1024 * 1024
    assert c["min_face"] == 0.2
    assert c["defaults"] == {"training": str(root), "evaluation": str(root)}  # no training/ or evaluation/ in it
    m = client.get("/api/model").json()
    assert m["trained"] and m["shipped_default"] and m["trained_on"]["n_images"] > 1000
    assert m["training_writes"].endswith("model.json")
    # A training the page starts makes, unless told otherwise, a model like the one served.
    assert (m["points"], m["align"], m["emotion_stage"]) == ("landmarks", True, "single")
    assert c["training_defaults"] == {"points": "landmarks", "align": True, "emotion_stage": "single"}


def test_training_never_writes_over_a_shipped_model(tmp_path, monkeypatch):
    """`emrec serve --model` naming the shipped contour model serves it and trains to
    ./emrec_model.json, as for the shipped default; a model given as an object with the file it
    came from is served as that file, shared, not loaded again."""
    from emrec.recognizer import Recognizer, default_model_path
    from emrec.web.service import Service

    monkeypatch.chdir(tmp_path)
    contour = default_model_path("contour")
    by_file = Service(contour)
    assert by_file.model_path == contour and by_file.model_out == tmp_path / "emrec_model.json"
    node = Recognizer(points="contour")
    assert node.model_path == contour
    shared = Service(node.model, model_file=node.model_path)
    assert shared.recognizer.model is node.model and shared.model_path == contour
    assert shared.model_out == tmp_path / "emrec_model.json" and shared.model_info()["shipped_default"]


def test_the_page_and_its_files_are_served_with_a_strict_policy(client):
    page = client.get("/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    for tab in ("Overview", "Detailed View", "Training", "Evaluation", "Start AFERS", "Start Training", "Start Evaluation"):
        assert tab in page.text
    csp = page.headers["content-security-policy"]
    assert "script-src 'self'" in csp and "unsafe-inline" not in csp
    assert page.headers["x-content-type-options"] == "nosniff"
    for f in ("app.js", "app.css", "favicon.svg"):
        assert client.get(f"/static/{f}").status_code == 200, f
    assert client.head("/").status_code == 200


def test_openapi_schema_lists_every_endpoint(client):
    schema = client.get("/openapi.json").json()
    paths = set(schema["paths"])
    assert {"/api/recognitions", "/api/recognitions/by-path", "/api/recognitions/{recognition_id}/steps/{name}.png",
            "/api/images", "/api/sample", "/api/datasets/inspect", "/api/jobs/training", "/api/jobs/evaluation",
            "/api/jobs", "/api/jobs/{job_id}", "/api/health", "/api/config", "/api/model"} <= paths
    assert client.get("/docs").status_code == 200


def test_sample_endpoint_serves_the_shipped_image(client, sample_bytes):
    r = client.get("/api/sample")
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg" and r.content == sample_bytes


def test_host_header_is_checked_when_configured(root):
    app = create_app("default", data_roots=[root], allowed_hosts=LOOPBACK_HOSTS)
    with TestClient(app, base_url="http://127.0.0.1:8000") as c:
        assert c.get("/api/health").status_code == 200
        assert c.get("/api/health", headers={"host": "localhost:8000"}).status_code == 200
        # A page elsewhere reaching 127.0.0.1 by DNS rebinding sends its own host name.
        assert c.get("/api/health", headers={"host": "attacker.example"}).status_code == 400


# --------------------------------------------------------------------------- recognition


def test_recognize_an_upload_returns_the_result_of_the_core(client, sample_bytes):
    r = upload(client, sample_bytes, "sample_london_happy.jpg")
    assert r.status_code == 200, r.text
    d = r.json()
    assert d["source"] == "sample_london_happy.jpg"
    assert d["emotion"] in EMOTIONS and d["emotion_by_angles"] in EMOTIONS
    assert set(d["au_codes"]) == {"distances", "angles", "regional"}  # the shipped model has the regional stage
    assert all(set(codes) == {"roi1", "roi2"} for codes in d["au_codes"].values())
    assert set(d["points"]) == set(POINT_IDS)
    assert d["image_size"] == [800, 800]
    assert d["face"]["detector"] == "haar"  # the thesis's cascade found it (emrec.blazeface is the fallback)
    x, y, w, h = d["face"]["extended_box"]
    for px, py in d["points"].values():  # input-image pixels, inside the chin-extended face
        assert x - 1 <= px <= x + w + 1 and y - 1 <= py <= y + h + 1
    assert d["wrinkles"].keys() == {"roi1", "roi2"}
    assert set(d["scores"]["distances"]["emotion"]) == set(EMOTIONS)
    assert d["timings_ms"]["total"] >= d["timings_ms"]["face_acquisition"] > 0
    assert "AU" not in d["au_descriptions"]["distances"]["roi1"] and d["au_descriptions"]["angles"]["roi2"]
    assert set(d["au_descriptions"]["regional"]) == {"roi1", "roi2"}
    assert "step_images" not in d


def test_the_upload_gives_the_same_answer_as_the_facade(client, sample_image, sample_bytes):
    from emrec import Recognizer

    expected = Recognizer().recognize(sample_image)
    d = upload(client, sample_bytes).json()
    assert (d["emotion"], d["emotion_by_angles"], d["au_codes"]) == (
        expected.emotion, expected.emotion_by_angles, expected.au_codes)
    assert d["points"] == expected.points


def test_an_upload_of_several_faces_has_every_face(client, two_faces_image):
    """The top level is the closest face (the GUI's emotion); "faces" every face, largest first."""
    from emrec import Recognizer

    d = upload(client, two_faces_image.read_bytes(), "two_faces.png", mime="image/png").json()
    expected = Recognizer().recognize(two_faces_image)
    assert d["faces_found"] == len(d["faces"]) == 2
    assert [f["face"]["box"] for f in d["faces"]] == [f.face["box"] for f in expected.faces]
    assert d["faces"][0]["face"] == d["face"] and d["faces"][0]["emotion"] == d["emotion"] == expected.emotion
    assert d["faces"][1]["emotion"] == expected.faces[1].emotion and d["faces"][1]["error"] is None
    assert d["faces"][1]["face"]["box"][0] > 600 > d["face"]["box"][0] + d["face"]["box"][2] / 2


def test_min_face_lets_the_service_find_smaller_faces(group_image):
    """emrec serve --min-face: every recognizer the service makes searches down to that share."""
    group = group_image[0].read_bytes()
    with TestClient(create_app("default", min_face=0.1)) as c:
        assert c.get("/api/config").json()["min_face"] == 0.1
        d = upload(c, group, "group.jpg").json()
        assert d["faces_found"] == len(d["faces"]) >= 10
        assert all(f["face"]["box"][2] < group_image[1] for f in d["faces"])


def test_min_face_of_one_recognition(group_image):
    """?min_face= sets the smallest face of that recognition only, by upload and by path; a value
    that is no share of the image is a 422."""
    path, tile = group_image
    group = path.read_bytes()
    with TestClient(create_app("default", data_roots=[path.parent])) as c:
        small = upload_with(c, group, "min_face=0.1").json()
        assert small["faces_found"] >= 10
        default = upload_with(c, group, "steps=false").json()
        assert not any(f["face"]["box"][2] < tile for f in default.get("faces", []))
        by_path = c.post("/api/recognitions/by-path?min_face=0.1", json={"path": path.name}).json()
        assert by_path["faces_found"] == small["faces_found"]
        for bad in ("0", "1.5", "far"):
            assert upload_with(c, group, f"min_face={bad}").status_code == 422


def test_both_detectors_of_one_recognition(client, tmp_path):
    """?both_detectors=true adds the faces only the fallback detector finds (a masked face between
    two others), for that recognition only; /api/config gives the server's own setting."""
    import cv2

    from test_blazeface import masked_group  # noqa: E402  (the tests folder)

    ok, png = cv2.imencode(".png", masked_group())
    assert client.get("/api/config").json()["both_detectors"] is False
    plain = upload_with(client, png.tobytes(), "both_detectors=false").json()
    both = upload_with(client, png.tobytes(), "both_detectors=true").json()
    assert [f["face"]["detector"] for f in plain["faces"]] == ["haar", "haar"]
    assert sorted(f["face"]["detector"] for f in both["faces"]) == ["blazeface", "haar", "haar"]
    assert upload_with(client, png.tobytes(), "steps=false").json()["faces_found"] == 2  # the server's: off
    assert upload_with(client, png.tobytes(), "both_detectors=maybe").status_code == 422


def upload_with(client: TestClient, data: bytes, query: str):
    return client.post(f"/api/recognitions?{query}", files={"image": ("group.jpg", data, "image/jpeg")})


def test_step_images_are_addressable_by_url(client, sample_bytes):
    d = upload(client, sample_bytes, steps=True).json()
    steps = d["step_images"]
    assert [s["name"] for s in steps] == list(STEP_NAMES)
    for s in steps:
        r = client.get("/" + s["url"])
        assert r.status_code == 200 and r.headers["content-type"] == "image/png", s
        img = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)
        assert img.shape[:2] == (s["height"], s["width"]), s
        assert s["title"]
    assert steps[0]["width"] == 800 and steps[-1]["height"] == 300  # input, then the 270x300 face
    again = client.get("/" + steps[1]["url"])  # encoded once, served again
    assert again.status_code == 200 and again.content == client.get("/" + steps[1]["url"]).content


def test_unknown_step_images_are_404(client, sample_bytes):
    d = upload(client, sample_bytes, steps=True).json()
    assert_words(client.get(f"/api/recognitions/{d['recognition_id']}/steps/99_nothing.png"), 404, "99_nothing")
    assert_words(client.get("/api/recognitions/0000/steps/01_input.png"), 404, "0000")


def test_only_the_last_recognitions_keep_their_step_images(client, sample_bytes):
    first = upload(client, sample_bytes, steps=True).json()
    for _ in range(KEEP_RECOGNITIONS):
        upload(client, sample_bytes, steps=True)
    assert client.get("/" + first["step_images"][0]["url"]).status_code == 404


def test_no_face_is_a_422_naming_the_step_with_the_steps_reached(client, root):
    data = (root / "wall.png").read_bytes()
    body = assert_words(upload(client, data, "wall.png", steps=True, mime="image/png"), 422,
                        "wall.png", "face detection failed", "no face")
    assert body["error"] == {"step": "face detection", "reason": "no face found", "file": "wall.png"}
    assert [s["name"] for s in body["step_images"]] == ["01_input"]
    assert client.get("/" + body["step_images"][0]["url"]).status_code == 200


@pytest.mark.parametrize("name, data, status, words", [
    ("notes.txt", b"hello, not an image\n", 415, ("notes.txt", "read image failed", "not an image")),
    ("empty.jpg", b"", 400, ("empty",)),
    ("half.jpg", None, 415, ("truncated",)),
    ("bomb.png", png_declaring(40000, 40000), 415, ("40000x40000", "megapixels")),
])
def test_bad_uploads_are_refused_in_words(client, sample_bytes, name, data, status, words):
    if data is None:
        data = sample_bytes[: len(sample_bytes) // 2]
    assert_words(upload(client, data, name), status, *words)


def test_an_upload_without_the_image_field_is_a_422_in_words(client):
    body = assert_words(client.post("/api/recognitions", files={"photo": ("a.jpg", b"x", "image/jpeg")}), 422, "image")
    assert body["errors"][0]["loc"][-1] == "image"
    assert_words(client.post("/api/recognitions", data={"path": "x"}), 422, "image")


def test_uploads_over_the_limit_are_refused_before_reading(root, sample_bytes):
    app = create_app("default", data_roots=[root], max_upload_bytes=len(sample_bytes) - 1)
    with TestClient(app) as c:
        assert_words(upload(c, sample_bytes), 413, "limit")  # caught after parsing, within the slack
        big = b"\xff\xd8\xff" + b"\0" * (len(sample_bytes) + 200_000)
        assert_words(upload(c, big), 413, "limit")  # refused by Content-Length

        def chunks():  # no Content-Length: counted as it arrives
            yield b"--b\r\nContent-Disposition: form-data; name=\"image\"; filename=\"a.jpg\"\r\n\r\n"
            for _ in range(40):
                yield b"\0" * 16384
            yield b"\r\n--b--\r\n"

        r = c.post("/api/recognitions", content=chunks(), headers={"content-type": "multipart/form-data; boundary=b"})
        assert_words(r, 413, "limit")
        assert c.get("/api/health").status_code == 200


def test_recognize_by_path_inside_the_roots(client, root, fixture_images):
    name = fixture_images[1].name
    for path in (name, str(root / name)):
        r = client.post("/api/recognitions/by-path", json={"path": path})
        assert r.status_code == 200, r.text
        assert r.json()["source"] == str(root / name) and r.json()["emotion"] in EMOTIONS


@pytest.mark.parametrize("path, status, words", [
    ("/etc/hostname", 403, ("outside the data roots",)),
    ("/no/such/file.jpg", 403, ("outside the data roots",)),  # outside: not told whether it exists
    ("../outside.jpg", 400, ("'..'",)),
    ("mixed/../london_001_neutral.jpg", 400, ("'..'",)),
    ("link_happy.jpg", 403, ("symbolic link",)),
    ("outside_dir/secret_happy.jpg", 403, ("symbolic link",)),
    ("missing.jpg", 404, ("does not exist",)),
    ("", 400, ("no image path",)),
    ("a\x00b.jpg", 400, ("NUL",)),
    ("notes.txt", 415, ("not an image",)),
])
def test_paths_are_confined_to_the_data_roots(client, path, status, words):
    assert_words(client.post("/api/recognitions/by-path", json={"path": path}), status, *words)
    if status != 415:
        assert_words(client.get("/api/images", params={"path": path}), status, *words)


def test_an_absolute_symlink_path_inside_the_root_is_refused_too(client, root):
    assert_words(client.post("/api/recognitions/by-path", json={"path": str(root / "link_happy.jpg")}), 403, "symbolic link")


def test_a_link_to_another_root_is_allowed(root, fixture_images, tmp_path):
    other = tmp_path / "other"
    other.mkdir()
    target = other / fixture_images[2].name
    target.write_bytes(fixture_images[2].read_bytes())
    os.symlink(target, tmp_path / "linked_happy.jpg")
    with TestClient(create_app("default", data_roots=[tmp_path, other])) as c:
        r = c.post("/api/recognitions/by-path", json={"path": "linked_happy.jpg"})
        assert r.status_code == 200 and r.json()["source"] == str(target)


def test_without_data_roots_server_paths_are_refused(sample_bytes):
    with TestClient(create_app("default")) as c:
        assert_words(c.post("/api/recognitions/by-path", json={"path": "/etc/hostname"}), 403, "--data-root")
        assert_words(c.post("/api/datasets/inspect", json={"path": "x"}), 403, "--data-root")
        assert upload(c, sample_bytes).status_code == 200  # uploads need no root


def test_server_images_are_served_as_png(client, fixture_images):
    r = client.get("/api/images", params={"path": fixture_images[0].name})
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    img = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == cv2.imread(str(fixture_images[0])).shape


# --------------------------------------------------------------------------- datasets


def test_inspect_a_folder_labelled_by_file_names(client, root):
    d = client.post("/api/datasets/inspect", json={"path": str(root)}).json()
    assert d["root"] == str(root) and d["source"] == "file names"
    # london_001_neutral, london_001_happy, mixed/a_neutral; the links out of the root are not used.
    assert d["n_images"] == 3 and d["per_emotion"]["neutral"] == 2 and d["per_emotion"]["happy"] == 1
    assert "surprised" in d["missing_emotions"]
    reasons = {Path(u["file"]).name: u["reason"] for u in d["unlabelled"]}
    assert reasons["link_happy.jpg"] == OUTSIDE_REASON and reasons["b_happy.jpg"] == OUTSIDE_REASON
    assert "no emotion word" in reasons["wall.png"]
    assert d["n_unlabelled"] == len(d["unlabelled"])


def test_a_manifest_listing_files_outside_the_roots_uses_none_of_them(client, root, fixture_images, tmp_path_factory):
    outside = tmp_path_factory.mktemp("elsewhere")
    there = outside / "x.jpg"
    there.write_bytes(fixture_images[0].read_bytes())
    folder = root / "manifest_set"
    folder.mkdir()
    with open(folder / "manifest.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["file", "subject", "emotion"])
        w.writerow([str(there), "p1", "happy"])  # exists, outside
        w.writerow([str(outside / "missing.jpg"), "p1", "sad"])  # missing, outside
        w.writerow(["../" + fixture_images[0].name, "p1", "neutral"])  # relative, inside the root
        w.writerow(["/etc/passwd", "p1", "neutral"])  # not an image, outside
    d = client.post("/api/datasets/inspect", json={"path": "manifest_set"}).json()
    assert d["n_images"] == 1 and d["per_emotion"]["neutral"] == 1
    reasons = {u["file"]: u["reason"] for u in d["unlabelled"]}
    # Outside the roots: the same reason, whether the file exists or not.
    assert reasons == {str(there): OUTSIDE_REASON, str(outside / "missing.jpg"): OUTSIDE_REASON,
                       "/etc/passwd": OUTSIDE_REASON}


@pytest.mark.parametrize("path, status, words", [
    ("empty", 422, ("holds no image files",)),
    ("nothing_here", 404, ("does not exist",)),
    ("/tmp", 403, ("outside",)),
    ("outside_dir", 403, ("symbolic link",)),
    ("notes.txt", 422, ("not a CSV manifest",)),
])
def test_unusable_datasets_are_refused_in_words(client, path, status, words):
    assert_words(client.post("/api/datasets/inspect", json={"path": path}), status, *words)
    assert_words(client.post("/api/jobs/training", json={"path": path}), status, *words)
    assert_words(client.post("/api/jobs/evaluation", json={"path": path}), status, *words)


def test_training_on_an_empty_directory_is_refused_and_changes_nothing(client):
    before = client.get("/api/model").json()
    assert_words(client.post("/api/jobs/training", json={"path": "empty"}), 422, "empty", "no image files")
    assert client.get("/api/model").json() == before
    assert not Path(before["training_writes"]).exists()


def test_bad_job_parameters_are_422(client):
    assert_words(client.post("/api/jobs/training", json={"path": "mixed", "folds": 1}), 422, "folds")
    assert_words(client.post("/api/jobs/training", json={}), 422, "path")
    assert_words(client.get("/api/jobs/nope"), 404, "nope")


def test_training_without_all_seven_emotions_fails_as_a_job_and_keeps_the_model(client, root, sample_bytes):
    before = client.get("/api/model").json()
    answer = upload(client, sample_bytes).json()
    r = client.post("/api/jobs/training", json={"path": str(root)})
    assert r.status_code == 202, r.text
    job = wait_for(client, r.json()["id"])
    assert job["state"] == "failed" and "seven emotions" in job["error"] and job["result"] is None
    assert client.get("/api/model").json() == before
    assert not Path(before["training_writes"]).exists()
    assert upload(client, sample_bytes).json()["emotion"] == answer["emotion"]
    assert any(j["id"] == job["id"] for j in client.get("/api/jobs").json())


def test_no_model_means_409_for_recognition_and_evaluation(root, sample_bytes, tmp_path):
    with TestClient(create_app(tmp_path / "not_yet.json", data_roots=[root])) as c:
        m = c.get("/api/model").json()
        assert m["trained"] is False and m["training_writes"] == str(tmp_path / "not_yet.json")
        # Nothing served: a training makes the thesis's own system.
        assert c.get("/api/config").json()["training_defaults"] == {"points": "contour", "align": False,
                                                                     "emotion_stage": "thesis"}
        assert_words(upload(c, sample_bytes), 409, "no model")
        assert_words(c.post("/api/jobs/evaluation", json={"path": str(root)}), 409, "no model", "train")


# --------------------------------------------------------------------------- jobs on the taiwanese set


@pytest.fixture(scope="module")
def taiwanese_app(taiwanese, tmp_path_factory):
    folder = tmp_path_factory.mktemp("taiwanese_root")
    parts = taiwanese_roots(taiwanese, folder)
    model_dir = tmp_path_factory.mktemp("served")
    served = model_dir / "model.json"
    served.write_bytes((Path(__file__).resolve().parents[1] / "emrec" / "data" / "model_landmarks.json").read_bytes())
    app = create_app(served, data_roots=[folder, taiwanese])
    with TestClient(app) as c:
        yield c, parts, served


def test_training_runs_in_the_background_and_swaps_the_model_on_success(taiwanese_app, sample_bytes):
    c, parts, served = taiwanese_app
    # The thesis's default directories ../training/ and ../evaluation/, in the first data root.
    assert c.get("/api/config").json()["defaults"] == {k: str(v) for k, v in parts.items()}
    old_bytes = served.read_bytes()
    inspect = c.post("/api/datasets/inspect", json={"path": "training"}).json()
    assert inspect["n_images"] == 21 and inspect["n_unlabelled"] == 0 and inspect["n_persons"] == 3
    r = c.post("/api/jobs/training", json={"path": "training"})
    assert r.status_code == 202, r.text
    job = r.json()
    assert job["kind"] == "training" and job["dataset"] == str(parts["training"] / "manifest.csv")
    # One job at a time; the service keeps answering meanwhile.
    busy = assert_words(c.post("/api/jobs/evaluation", json={"path": "evaluation"}), 409, "still running")
    assert busy["job"]["id"] == job["id"]
    assert upload(c, sample_bytes).status_code == 200
    seen = []  # (phase order, what is counted, done) of each poll
    phases = ("waiting", "reading images", "training the SVMs", "writing the model", "finished")
    end = time.monotonic() + JOB_TIMEOUT
    while time.monotonic() < end:
        status = c.get(f"/api/jobs/{job['id']}").json()
        seen.append((phases.index(status["phase"]), status["progress"]["total"], status["progress"]["done"]))
        if status["state"] in ("done", "failed"):
            break
        time.sleep(0.05)
    assert status["state"] == "done", status
    # The phases in order; the images are counted as they are read, then the model's nine parts
    # as they are fitted (the single stage's confidence last; each count only grows); the
    # finished job reports the images.
    assert [p for p, _, _ in seen] == sorted(p for p, _, _ in seen), seen
    assert all(d1 <= d2 for (p1, t1, d1), (p2, t2, d2) in zip(seen, seen[1:]) if (p1, t1) == (p2, t2)), seen
    assert {t for _, t, _ in seen} <= {0, 21, 9}, seen
    assert status["progress"] == {"done": 21, "total": 21, "current": None}
    result = status["result"]
    # Some faces of the set lose a feature point; they are left out and listed, never dropped silently.
    assert result["n_images"] + result["n_failed"] == 21 and result["n_images"] >= 14 and result["seconds"] > 0
    assert len(result["failures"]) == result["n_failed"]
    assert set(result["svms"]) == {"roi1_distances", "roi2_distances", "roi1_angles", "roi2_angles", "emotion", "fusion", "single",
                                   "roi1_regional", "roi2_regional"}
    # Unasked, the training makes a model like the one served (the shipped landmark model), not
    # the thesis's contour one: retraining doesn't swap the system in use.
    assert (result["points"], result["align"], result["emotion_stage"]) == ("landmarks", True, "single")
    assert result["model_file"] == str(served)
    # The new model is written and served; the old file is kept beside it.
    assert Path(result["previous_model_file"]).read_bytes() == old_bytes
    meta = EmrecModel.load(served).metadata
    assert meta["trained_on"]["n_images"] == result["n_images"]
    assert (meta["points"], meta["align"], meta["emotion_stage"]) == ("landmarks", True, "single")
    model = c.get("/api/model").json()
    assert model["trained_on"]["n_images"] == result["n_images"] and model["file"] == str(served)
    assert not [p for p in served.parent.iterdir() if p.name.startswith(".")], "no temporary files left"
    assert upload(c, sample_bytes).status_code == 200


def test_evaluation_reports_accuracy_confusion_matrices_and_roc_points(taiwanese_app):
    c, parts, _ = taiwanese_app
    r = c.post("/api/jobs/evaluation", json={"path": str(parts["evaluation"])})
    assert r.status_code == 202, r.text
    job = wait_for(c, r.json()["id"])
    assert job["state"] == "done", job
    res = job["result"]
    assert res["n_images"] == 14 and res["seconds"] > 0
    # The thesis's two answers and the stages beyond it that the training made; the model trained
    # here (like the shipped one) answers by its single stage, which the page marks as its answer.
    assert set(res["evaluations"]) == {"distances", "angles", "fusion", "single"}
    assert (res["model"]["emotion_stage"], res["model"]["published"]) == ("single", "single")
    for kind in ("distances", "angles", "fusion", "single"):
        ev = res["evaluations"][kind]
        assert ev["classes"] == list(EMOTIONS) and ev["columns"] == [*EMOTIONS, "failed"]
        matrix = np.array(ev["matrix"])
        assert matrix.shape == (7, 8) and matrix.sum() == 14 and (matrix.sum(axis=1) == 2).all()
        assert res["accuracy"][kind] == pytest.approx(np.trace(matrix[:, :7]) / 14)
        assert set(res["roc_points"][kind]) == set(EMOTIONS)
        for emotion, (fpr, tpr) in res["roc_points"][kind].items():
            m = ev["per_class"][emotion]
            assert (fpr, tpr) == (m["false_positive_rate"], m["recall"])
    assert res["model"]["trained_on"]["root"] == str(parts["training"])  # the model the training just wrote
    json.dumps(res)


def test_training_makes_the_backend_and_stage_it_is_asked_for(taiwanese_app):
    """points, align and emotion_stage of the request are the new model's (here the thesis's own
    system, with its fixed C and gamma to be quick); unknown values are refused before a job."""
    c, parts, served = taiwanese_app
    for bad in ({"points": "mesh"}, {"emotion_stage": "vote"}, {"align": "sideways"}):
        assert c.post("/api/jobs/training", json={"path": "training", **bad}).status_code == 422, bad
    r = c.post("/api/jobs/training", json={"path": "training", "fixed": True, "points": "contour", "align": False,
                                          "emotion_stage": "thesis"})
    assert r.status_code == 202, r.text
    job = wait_for(c, r.json()["id"])
    assert job["state"] == "done", job
    assert (job["result"]["points"], job["result"]["align"], job["result"]["emotion_stage"]) == ("contour", False, "thesis")
    meta = EmrecModel.load(served).metadata
    assert (meta["points"], meta["align"], meta["emotion_stage"]) == ("contour", False, "thesis")
    model = c.get("/api/model").json()
    assert (model["points"], model["align"], model["emotion_stage"]) == ("contour", False, "thesis")


def test_a_training_that_fails_after_extraction_leaves_the_served_model(taiwanese_app, tmp_path, root):
    c, parts, served = taiwanese_app
    before_bytes, before = served.read_bytes(), c.get("/api/model").json()
    rows = list(csv.reader(open(parts["training"] / "manifest.csv", newline="")))
    # The neutral images replaced by one faceless image: no neutral face is left after extraction.
    faceless = parts["training"].parent / "faceless_neutral.png"
    cv2.imwrite(str(faceless), np.full((240, 320, 3), 128, np.uint8))
    kept = [r for r in rows[1:] if r[2] != "neutral"] + [[str(faceless), "P01", "neutral"]]
    bad = parts["training"].parent / "bad"
    bad.mkdir()
    with open(bad / "manifest.csv", "w", newline="") as fh:
        csv.writer(fh).writerows([rows[0], *kept])
    job = wait_for(c, c.post("/api/jobs/training", json={"path": "bad", "fixed": True}).json()["id"])
    assert job["state"] == "failed" and "neutral" in job["error"], job
    assert served.read_bytes() == before_bytes
    assert c.get("/api/model").json() == before


# --------------------------------------------------------------------------- the serve command


def serve_parser():
    import argparse

    from emrec.web.cli import register

    parser = argparse.ArgumentParser(prog="emrec")
    register(parser.add_subparsers(dest="command", required=True))
    return parser


def test_serve_binds_to_loopback_by_default():
    from emrec.web.cli import allowed_hosts

    args = serve_parser().parse_args(["serve"])
    assert (args.host, args.port, args.model, args.data_root, args.max_upload_mb) == ("127.0.0.1", 8000, None, [], 10.0)
    args = serve_parser().parse_args(["serve", "--data-root", "a", "b", "--data-root", "c"])
    assert args.data_root == ["a", "b", "c"]
    assert set(allowed_hosts("127.0.0.1")) == set(LOOPBACK_HOSTS)
    assert "192.168.1.5" in allowed_hosts("192.168.1.5")
    assert allowed_hosts("0.0.0.0") is None


def test_serve_refuses_a_data_root_that_is_not_a_folder(tmp_path):
    from emrec.errors import EmrecError

    args = serve_parser().parse_args(["serve", "--data-root", str(tmp_path / "nope")])
    with pytest.raises(EmrecError, match="is not a folder"):
        args.func(args)


def test_serve_both_detectors_sets_the_servers_detection(tmp_path):
    """`emrec serve --both-detectors` over real HTTP: /api/config says so, and the Overview's box
    starts from it."""
    import httpx

    from serving import emrec_serve  # noqa: E402  (the tests folder)

    with emrec_serve(["--both-detectors", "--min-face", "0.1"], cwd=tmp_path, log_path=tmp_path / "serve.log") as base:
        config = httpx.get(base + "api/config", timeout=10).json()
    assert config["both_detectors"] is True and config["min_face"] == 0.1


def test_the_serve_command_loads_no_web_framework_until_it_runs():
    import subprocess
    import sys

    code = ("import sys, argparse, emrec.web.cli as c; p = argparse.ArgumentParser(); c.register(p.add_subparsers());"
            " bad = [m for m in ('fastapi', 'uvicorn', 'starlette') if m in sys.modules]; sys.exit(str(bad) if bad else 0)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
