"""The ROS nodes' shared logic (emrec.ros.common), without ROS; and what the ROS 2 and ROS 1 tests share.

The first part tests emrec.ros.common on its own: parameters, data roots, sensor_msgs/Image
conversion, the result JSON, drop-not-queue, the rate log, the worker with the real Recognizer.
The second part ("shared by test_ros2 and test_ros1") holds what both middleware tests use:
processes started in their own session and stopped by PID, the test images, and the checks both
nodes must pass, so that the ROS 2 and the ROS 1 node are held to the same behaviour.
"""

from __future__ import annotations

import array
import functools
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

import emrec
from emrec import steps
from emrec.acquisition import DetectorOptions
from emrec.errors import STEP_FACE_DETECTION, STEP_READ, StepError
from emrec.imageio import read_image
from emrec.recognizer import Recognizer, sample_image_path
from emrec.ros import common
from emrec.ros.common import (
    CLOSED, DataRoots, ImageFrame, ImageRequest, Mailbox, NodeConfig, Outputs, ParameterError, PathRequest,
    RateMeter, RecognitionWorker, Throttle,
)

REPO = Path(__file__).resolve().parents[1]
ROS_FILES = REPO / "emrec" / "ros"


# ================================================================================================
# emrec.ros.common
# ================================================================================================

# --- parameters, and the files that set them ----------------------------------------------------

def test_parameter_defaults_and_conversions():
    c = NodeConfig.from_values({})
    assert (c.model, c.points, c.data_roots, c.image_topic, c.publish_image, c.rate_log_interval, c.min_face) == \
        ("default", "", (), "", False, 10.0, 0.2)
    assert not c.roots
    # None is "not set" (ROS 2's unset string array); ROS 1 gives one folder as a string, bools as text
    c = NodeConfig.from_values({"data_roots": None, "publish_image": "true", "rate_log_interval": 2})
    assert c.data_roots == () and c.publish_image is True and c.rate_log_interval == 2.0
    assert NodeConfig.from_values({"data_roots": str(REPO)}).data_roots == (str(REPO),)
    # gui: off, a port on this machine only, or a host and port (ROS 1 reads _gui:=8000 as a number)
    assert c.gui is None
    assert NodeConfig.from_values({"gui": "8000"}).gui == NodeConfig.from_values({"gui": 8000}).gui == ("127.0.0.1", 8000)
    assert NodeConfig.from_values({"gui": "[::1]:8080"}).gui == ("::1", 8080)


@pytest.mark.parametrize("values, words", [
    ({"modle": "x"}, "unknown parameter"),
    ({"model": ""}, "model: must not be empty"),
    ({"points": 3}, "points: expected a string"),
    ({"data_roots": "/no/such/folder"}, "is not a folder"),
    ({"data_roots": [1, 2]}, "expected a list of folders"),
    ({"publish_image": "maybe"}, "expected true or false"),
    ({"rate_log_interval": -1}, "must be >= 0"),
    ({"rate_log_interval": "often"}, "number of seconds"),
    ({"min_face": 0}, r"min_face: .*in \(0, 1\], not 0.0"),
    ({"min_face": 1.5}, r"min_face: .*in \(0, 1\]"),
    ({"min_face": "far"}, "min_face: expected a number"),
    ({"gui": "abc"}, r"gui: expected PORT or HOST:PORT"),
    ({"gui": "127.0.0.1:70000"}, r"gui: expected PORT or HOST:PORT"),
    ({"gui": ":8000"}, r"gui: expected PORT or HOST:PORT"),
    ({"gui": True}, r"gui: expected a string"),
])
def test_bad_parameters_are_refused_with_the_parameter_named(values, words):
    with pytest.raises(ParameterError, match=words):
        NodeConfig.from_values(values)


def test_points_backend_is_checked_against_the_recognizer():
    # not set: the backend the model was trained with; a backend no Recognizer offers: refused at start-up
    assert isinstance(common.make_recognizer(NodeConfig.from_values({})), Recognizer)
    with pytest.raises(ParameterError, match="points: .*nonsense"):
        common.make_recognizer(NodeConfig.from_values({"points": "nonsense"}))


def test_min_face_sets_the_detectors_smallest_face():
    """ROS 1 gives the launch file's value as a number or as text."""
    for value in (0.1, "0.1"):
        rec = common.make_recognizer(NodeConfig.from_values({"min_face": value}))
        assert rec.detector.min_face_fraction == 0.1
    assert common.make_recognizer(NodeConfig.from_values({})).detector.min_face_fraction == 0.2


def test_both_detectors_runs_the_fallback_beside_the_cascade():
    assert not common.make_recognizer(NodeConfig.from_values({})).detector.both_detectors
    for value in (True, "true"):  # ROS 1 may give a launch argument as text
        assert common.make_recognizer(NodeConfig.from_values({"both_detectors": value})).detector.both_detectors
    # The start-up line says how faces are searched.
    assert "faces from 0.2 of the shorter side; " in common.describe(NodeConfig.from_values({}))
    line = common.describe(NodeConfig.from_values({"min_face": 0.1, "both_detectors": True}))
    assert "faces from 0.1 of the shorter side, both detectors; " in line


def test_params_yaml_sets_the_parameters_of_the_table():
    doc = yaml.safe_load((ROS_FILES / "params.yaml").read_text())
    params = doc["emrec"]["ros__parameters"]
    table = {p.name: p for p in common.PARAMETERS}
    assert set(params) <= set(table)
    assert set(table) - set(params) == {"data_roots"}  # an empty list has no type in ROS 2 YAML: commented out
    for name, value in params.items():
        assert value == table[name].default, name
    assert "data_roots:" in (ROS_FILES / "params.yaml").read_text()  # the example is there
    assert NodeConfig.from_values(params).model == "default"


def test_start_launch_passes_every_parameter_to_the_node():
    root = ET.parse(ROS_FILES / "start.launch").getroot()
    args = {a.get("name"): a.get("default") for a in root.iter("arg")}
    node = root.find("node")
    assert (node.get("pkg"), node.get("type"), node.get("name")) == ("emrec", "emrec_ros1_node", "emrec")
    assert node.get("launch-prefix") == "$(arg python)" and "EMREC_PYTHON" in args["python"]
    params = {p.get("name"): p for p in node.iter("param")}
    assert set(params) == set(common.PARAMETER_NAMES)
    for p in common.PARAMETERS:
        assert params[p.name].get("value") == f"$(arg {p.name})"
        expected = {"string_array": "[]", "bool": "false"}.get(p.kind, str(p.default))
        assert args[p.name] == expected, p.name
    assert params["data_roots"].get("type") == "yaml"


def test_ros1_package_files():
    manifest = ET.parse(ROS_FILES / "package.xml").getroot()
    assert manifest.findtext("name") == "emrec"
    assert manifest.findtext("version") == emrec.__version__
    script = ROS_FILES / "emrec_ros1_node"
    assert os.access(script, os.X_OK), "roslaunch runs only executable node files"
    assert script.read_text().startswith("#!")


# --- data roots ----------------------------------------------------------------------------------

@pytest.fixture()
def roots_tree(tmp_path):
    a, b, outside = tmp_path / "a", tmp_path / "b", tmp_path / "outside"
    for d in (a, b, outside):
        d.mkdir()
    (a / "one.jpg").write_bytes(b"x")
    (b / "two.jpg").write_bytes(b"x")
    (outside / "secret.jpg").write_bytes(b"x")
    (a / "link.jpg").symlink_to(outside / "secret.jpg")
    return tmp_path


def test_data_roots_accept_paths_inside(roots_tree):
    roots = DataRoots([roots_tree / "a", roots_tree / "b"])
    assert roots.resolve(str(roots_tree / "a" / "one.jpg")) == os.path.realpath(roots_tree / "a" / "one.jpg")
    assert roots.resolve("  two.jpg\n") == os.path.realpath(roots_tree / "b" / "two.jpg")  # relative: in each root
    # a missing file inside a root is the loader's to report ("file does not exist")
    assert roots.resolve("nothing.jpg") == os.path.realpath(roots_tree / "a" / "nothing.jpg")


@pytest.mark.parametrize("path", ["outside/secret.jpg", "a/../outside/secret.jpg", "a/link.jpg", "/etc/passwd", "../outside/secret.jpg"])
def test_data_roots_refuse_paths_outside(roots_tree, path):
    roots = DataRoots([roots_tree / "a"])
    raw = path if path.startswith("/") or path.startswith("..") else str(roots_tree / path)
    with pytest.raises(StepError, match="outside the node's data_roots") as info:
        roots.resolve(raw)
    assert info.value.step == STEP_READ and info.value.source == raw


def test_no_data_roots_is_any_path_and_empty_paths_are_refused(roots_tree):
    roots = DataRoots([])
    assert roots.resolve(str(roots_tree / "outside" / "secret.jpg")).endswith("secret.jpg")
    for bad in ("", "   ", "a\x00b"):
        with pytest.raises(StepError):
            roots.resolve(bad)


# --- sensor_msgs/Image <-> numpy -----------------------------------------------------------------

@pytest.fixture(scope="module")
def bgr():
    rng = np.random.default_rng(0)
    return rng.integers(0, 256, (5, 7, 3), dtype=np.uint8)


def frame(encoding, pixels: np.ndarray, pad: int = 0, bigendian: bool = False, data_type=bytes):
    h, w = pixels.shape[:2]
    rows = pixels.reshape(h, -1).view(np.uint8) if pixels.dtype != np.uint8 else pixels.reshape(h, -1)
    if pad:
        rows = np.hstack([rows, np.full((h, pad), 7, np.uint8)])
    return ImageFrame(encoding, h, w, rows.shape[1], data_type(rows.tobytes()) if data_type is not array.array
                      else array.array("B", rows.tobytes()), bigendian)


def test_image_encodings_to_bgr(bgr):
    assert np.array_equal(common.image_to_bgr(frame("bgr8", bgr)), bgr)
    assert np.array_equal(common.image_to_bgr(frame("rgb8", bgr[:, :, ::-1].copy())), bgr)
    grey = bgr[:, :, 0].copy()
    assert np.array_equal(common.image_to_bgr(frame("mono8", grey)), np.dstack([grey] * 3))
    bgra = np.dstack([bgr, np.full(bgr.shape[:2], 255, np.uint8)])
    assert np.array_equal(common.image_to_bgr(frame("bgra8", bgra)), bgr)
    rgba = np.dstack([bgr[:, :, ::-1], np.full(bgr.shape[:2], 255, np.uint8)])
    assert np.array_equal(common.image_to_bgr(frame("rgba8", rgba)), bgr)


def test_image_rows_padding_data_types_and_16_bit(bgr):
    # rows padded beyond width x 3 (step > row), and ROS 2's array.array('B') data
    assert np.array_equal(common.image_to_bgr(frame("bgr8", bgr, pad=3)), bgr)
    assert np.array_equal(common.image_to_bgr(frame("bgr8", bgr, data_type=array.array)), bgr)
    assert np.array_equal(common.image_to_bgr(frame("bgr8", bgr, data_type=bytearray)), bgr)
    assert np.array_equal(common.image_to_bgr(frame("bgr8", bgr, data_type=list)), bgr)
    grey16 = (bgr[:, :, 0].astype(np.uint16) * 257)
    little = frame("mono16", grey16.astype("<u2"))
    big = frame("mono16", grey16.astype(">u2"), bigendian=True)
    for f in (little, big):
        assert np.array_equal(common.image_to_bgr(f)[:, :, 0], bgr[:, :, 0])


@pytest.mark.parametrize("change, words", [
    ({"encoding": "yuv422"}, "unsupported image encoding 'yuv422'"),
    ({"height": 0}, "empty image"),
    ({"step": 20}, "step 20 is less than"),
    ({"data": b"\x00" * 10}, "image data has 10 bytes"),
    ({"width": 100_000, "height": 100_000}, "more than"),
])
def test_bad_image_messages_are_read_errors(bgr, change, words):
    f = frame("bgr8", bgr)
    bad = ImageFrame(**{**f.__dict__, **change})
    with pytest.raises(StepError, match=words) as info:
        common.image_to_bgr(bad, "/camera")
    assert info.value.step == STEP_READ


def test_bgr_to_image_fields_round_trip(bgr):
    fields = common.bgr_to_image_fields(bgr)
    assert (fields["encoding"], fields["height"], fields["width"], fields["step"]) == ("bgr8", 5, 7, 21)
    back = common.image_to_bgr(ImageFrame(fields["encoding"], fields["height"], fields["width"], fields["step"], fields["data"]))
    assert np.array_equal(back, bgr)
    assert common.bgr_to_image_fields(bgr[:, :, 0])["step"] == 21  # grey goes out as bgr8


# --- drop, don't queue; the rate log -------------------------------------------------------------

def image_request(n: int) -> ImageRequest:
    return ImageRequest(ImageFrame("bgr8", 1, 1, 3, b"\x00\x00\x00", header=common.header_dict(n, 0, "cam")), "/cam", 0.0)


def test_mailbox_keeps_the_newest_image_only():
    box = Mailbox()
    assert box.put_image(image_request(1)) is False
    assert box.put_image(image_request(2)) is True  # replaced: one dropped
    assert box.put_image(image_request(3)) is True
    assert len(box) == 1
    assert box.get(0).frame.header["stamp"]["sec"] == 3
    assert box.get(0.01) is None  # nothing waits any more


def test_mailbox_paths_in_order_bounded_and_first():
    box = Mailbox(path_depth=3)
    box.put_image(image_request(1))
    dropped = [box.put_path(PathRequest(f"p{i}", 0.0)) for i in range(5)]
    assert [d.text if d else None for d in dropped] == [None, None, None, "p0", "p1"]
    assert [box.get(0).text for _ in range(3)] == ["p2", "p3", "p4"]  # paths before the waiting image
    assert isinstance(box.get(0), ImageRequest)
    box.close()
    assert box.get(1) is CLOSED


def test_mailbox_get_waits_for_a_put_from_another_thread():
    box = Mailbox()
    threading.Timer(0.05, box.put_path, [PathRequest("late", 0.0)]).start()
    assert box.get(5).text == "late"


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def test_rate_meter_reports_once_per_interval():
    clock = FakeClock()
    meter = RateMeter(10.0, clock)
    meter.count(200.0)
    meter.count(400.0, ok=False)
    meter.drop(5)
    clock.t += 5
    assert meter.report() is None
    clock.t += 5
    line = meter.report()
    assert "processed 2 inputs (1 failed) in 10.0 s: 0.20/s, 300 ms each; 5 camera images dropped" in line
    clock.t += 10
    assert meter.report() is None  # nothing happened: no line
    assert RateMeter(0, clock).report() is None


def test_throttle_holds_back_repeats():
    clock = FakeClock()
    t = Throttle(5.0, clock)
    assert t.allow("no face") == (True, 0)
    assert t.allow("no face") == (False, 0)
    assert t.allow("other") == (True, 0)
    clock.t += 6
    assert t.allow("no face") == (True, 1)


# --- the worker, with the real Recognizer ---------------------------------------------------------

class Collect:
    """Outputs that keep what would be published, and a log that keeps its lines."""

    def __init__(self):
        self.emotions, self.results, self.images, self.lines = [], [], [], []

    def outputs(self, images: bool = False) -> Outputs:
        return Outputs(self.emotions.append, lambda text: self.results.append(json.loads(text)),
                       (lambda img, header: self.images.append((img, header))) if images else None)

    def info(self, m):
        self.lines.append(("info", m))

    def warning(self, m):
        self.lines.append(("warning", m))

    def error(self, m):
        self.lines.append(("error", m))


@pytest.fixture(scope="module")
def recognizer():
    return Recognizer()


def worker_for(recognizer, collect, images=False, **params) -> RecognitionWorker:
    return RecognitionWorker(NodeConfig.from_values(params), recognizer, collect.outputs(images), collect)


def test_worker_answers_a_path_like_the_thesis(recognizer):
    c = Collect()
    w = worker_for(recognizer, c, data_roots=[str(sample_image_path().parent)])
    msg = w.process(PathRequest(f" {sample_image_path()}\n", time.monotonic()))
    expected = recognizer.recognize(sample_image_path())
    assert c.emotions == [expected.emotion]  # emrec: the emotion by distances
    assert c.results == [msg] and msg["ok"] and msg["error"] is None
    assert msg["source"] == str(sample_image_path()) and msg["file"] == os.path.realpath(sample_image_path())
    assert msg["emotion"] == expected.emotion and msg["emotion_by_angles"] == expected.emotion_by_angles
    assert msg["au_codes"] == expected.au_codes and msg["scores"] == json.loads(json.dumps(expected.scores))
    assert set(msg["points"]) == set(expected.points) and msg["header"] is None and msg["input"] == "path"
    assert msg["timings_ms"]["total"] > 0 and msg["timings_ms"]["queued"] >= 0
    # The annotated image's label names the published stage (the shipped model's: single).
    assert msg["confidence"] == expected.confidence and msg["probabilities"] == expected.probabilities
    assert steps.emotion_label(msg) == f"{expected.emotion} {expected.confidence:.0%} (single stage)"
    assert steps.emotion_label({**msg, "emotion_stage": "thesis", "confidence": None}) == f"{expected.emotion} (angles: {expected.emotion_by_angles})"


def test_worker_posts_each_input_and_its_result_to_the_gui_feed(recognizer, bad_inputs):
    """With the GUI beside the node, every input goes to its feed, with the image the node read."""
    from emrec.web.rosfeed import RosFeed

    feed, c = RosFeed(), Collect()
    w = RecognitionWorker(NodeConfig.from_values({}), recognizer,
                          Outputs(c.emotions.append, c.results.append, None, feed.post), c)
    good = w.process(PathRequest(str(sample_image_path()), time.monotonic()))
    bad = w.process(PathRequest(str(bad_inputs / "blank.png"), time.monotonic()))
    first, second = feed.since(0)
    assert (first.message, second.message) == (good, bad) and feed.since(first.id) == [second]
    assert first.image.shape == read_image(str(sample_image_path())).shape  # the image it recognised
    assert second.image is None and not second.message["ok"]  # nothing to show: the error is the message
    rgb = read_image(sample_image_path())[:, :, ::-1].copy()  # a camera image, as the GUI shows it: BGR
    frame = ImageFrame("rgb8", *rgb.shape[:2], rgb.shape[1] * 3, rgb.tobytes(), header=common.header_dict(1, 2, "cam"))
    camera = w.process(ImageRequest(frame, "/cam", time.monotonic()))
    third, = feed.since(second.id)
    assert third.message == camera and camera["input"] == "image" and (third.image == rgb[:, :, ::-1]).all()
    png = cv2.imdecode(np.frombuffer(feed.image_png(first.id), np.uint8), cv2.IMREAD_COLOR)
    assert (png == first.image).all() and feed.image_png(second.id) is None and feed.image_png(99) is None


def test_worker_decodes_a_path_once_for_recognition_and_its_image_outputs(recognizer, monkeypatch):
    """With the annotated image and the GUI's feed on, the file is decoded once: the image
    outputs get the pixels the recognizer read (Result.image), not a second read of the file."""
    from emrec import imageio
    from emrec.web.rosfeed import RosFeed

    decoded, real = [], imageio.decode_image
    monkeypatch.setattr(imageio, "decode_image", lambda data, source=None: decoded.append(source) or real(data, source))
    feed, c, annotated = RosFeed(), Collect(), []
    w = RecognitionWorker(NodeConfig.from_values({}), recognizer,
                          Outputs(c.emotions.append, c.results.append, lambda img, header: annotated.append(img), feed.post), c)
    message = w.process(PathRequest(str(sample_image_path()), time.monotonic()))
    assert message["ok"] and decoded == [str(sample_image_path())]
    raw = read_image(sample_image_path())
    shown, = feed.since(0)
    assert (shown.image == raw).all() and annotated[0].shape == raw.shape and (annotated[0] != raw).any()


def test_gui_feed_keeps_the_newest_events():
    from emrec.web.rosfeed import RosFeed

    feed = RosFeed(kept=3)
    ids = [feed.post({"n": n}) for n in range(5)]
    assert ids == [1, 2, 3, 4, 5] and [e.message["n"] for e in feed.since(0)] == [2, 3, 4]
    assert feed.since(5) == []


def test_worker_recognises_an_image_message_with_its_header(recognizer):
    c = Collect()
    w = worker_for(recognizer, c, images=True, image_topic="/cam", publish_image=True)
    bgr = read_image(sample_image_path())
    rgb = bgr[:, :, ::-1].copy()
    header = common.header_dict(1700000000, 123456789, "camera_optical")
    msg = w.process(ImageRequest(ImageFrame("rgb8", *rgb.shape[:2], rgb.shape[1] * 3, rgb.tobytes(), header=header),
                                 "/cam", time.monotonic()))
    assert msg["ok"] and msg["header"] == header and msg["source"] == "/cam" and msg["input"] == "image"
    assert msg["emotion"] == recognizer.recognize(bgr).emotion == c.emotions[0]
    (annotated, out_header), = c.images
    assert annotated.shape == bgr.shape and out_header == header and not np.array_equal(annotated, bgr)


def test_worker_on_several_faces_publishes_the_closest_emotion_and_every_face(recognizer, two_faces_image):
    """emrec: the closest face's emotion (the thesis's one face); emrec/result: every face."""
    path = two_faces_image
    c = Collect()
    w = worker_for(recognizer, c, images=True, data_roots=[str(path.parent)], publish_image=True)
    msg = w.process(PathRequest(str(path), time.monotonic()))
    expected = recognizer.recognize(path)
    assert len(expected.faces) == 2 and c.emotions == [expected.emotion] and c.results == [msg]
    assert [f["face"]["box"] for f in msg["faces"]] == [f.face["box"] for f in expected.faces]
    assert msg["faces"][0]["emotion"] == msg["emotion"] and msg["faces"][1]["emotion"] == expected.faces[1].emotion
    assert msg["faces_found"] == 2 and msg["error"] is None


def test_the_annotated_image_outlines_the_other_faces(recognizer, paste_faces):
    canvas, _ = paste_faces(2)
    message = common.result_message(recognizer.recognize(canvas), kind="image", source="/cam")
    closest_only = dict(message, faces=message["faces"][:1])
    x, y, w, h = message["faces"][1]["face"]["box"]
    both, one = steps.annotate(canvas, message), steps.annotate(canvas, closest_only)
    assert not np.array_equal(both[y - 20 : y + h + 1, x : x + w + 1], one[y - 20 : y + h + 1, x : x + w + 1])
    assert np.array_equal(both[:, :560], one[:, :560])  # the closest face's drawing is the same


def test_the_annotated_image_says_which_faces_the_fallback_detector_found():
    """A masked face between two others, found with both detectors: its label on the drawing says
    the fallback found it (an occluded face's answer), the cascade's faces' don't."""
    from test_blazeface import masked_group  # noqa: E402  (the tests folder)

    group = masked_group()
    rec = Recognizer(detector=DetectorOptions(both_detectors=True))
    message = common.result_message(rec.recognize(group), kind="image", source="/cam")
    labels = {f["face"]["detector"]: steps.other_face_label(f) for f in message["faces"][1:]}
    assert labels["blazeface"].endswith(", fallback detector") and "fallback" not in labels["haar"]
    assert "fallback" not in steps.emotion_label(message)  # the closest face: the cascade's
    found = dict(message, face={**message["face"], "detector": "blazeface"})
    assert steps.emotion_label(found).endswith("stage), fallback detector")
    drawn = steps.annotate(group, message)
    assert drawn.shape == group.shape and (drawn != group).any()


def test_the_annotated_image_names_the_regional_aus_under_the_box(recognizer, sample_image):
    """The reason of the answer on the image: the regional stage's AUs under the closest face's box;
    a model without that stage draws no such line."""
    image = read_image(sample_image)
    message = common.result_message(recognizer.recognize(image), kind="image", source="/cam")
    aus = sorted({a for roi in ("roi1", "roi2") for a in message["aus"]["regional"][roi]})
    assert steps.au_label(message) == ("AU" + "+".join(map(str, aus)) if aus else "no AU")
    without = dict(message, aus={k: v for k, v in message["aus"].items() if k != "regional"})
    assert steps.au_label(without) is None
    drawn, plain = steps.annotate(image, message), steps.annotate(image, without)
    x, y, w, h = message["face"]["box"]
    differs = np.argwhere((drawn != plain).any(axis=2))
    assert len(differs) and (differs[:, 0] > y + h).all(), "only the line under the box differs"


@pytest.fixture()
def bad_inputs(tmp_path):
    (tmp_path / "notes.jpg").write_text("not an image")
    cv2.imwrite(str(tmp_path / "blank.png"), np.full((240, 320, 3), 128, np.uint8))
    return tmp_path


@pytest.mark.parametrize("name, step, words", [
    ("missing.jpg", STEP_READ, "does not exist"),
    ("notes.jpg", STEP_READ, "not an image"),
    ("blank.png", STEP_FACE_DETECTION, ""),
    (str(sample_image_path()), STEP_READ, "outside the node's data_roots"),
])
def test_worker_bad_paths_publish_an_error_and_no_emotion(recognizer, bad_inputs, name, step, words):
    c = Collect()
    w = worker_for(recognizer, c, data_roots=[str(bad_inputs)])
    msg = w.process(PathRequest(name, time.monotonic()))
    assert not msg["ok"] and msg["emotion"] is None and c.emotions == [] and c.results == [msg]
    assert msg["error"]["step"] == step and words in msg["error"]["reason"]
    assert [level for level, _ in c.lines] == ["warning"] and name in c.lines[0][1]


def test_worker_survives_a_bug_and_a_failing_publisher(bad_inputs):
    class Broken:
        def recognize(self, image):
            raise RuntimeError("boom")

    c = Collect()
    w = RecognitionWorker(NodeConfig.from_values({}), Broken(), c.outputs(), c)
    msg = w.process(PathRequest(str(sample_image_path()), time.monotonic()))
    assert msg["error"]["step"] == common.STEP_INTERNAL and "RuntimeError: boom" in msg["error"]["reason"]
    assert c.lines[0][0] == "error" and "Traceback" in c.lines[0][1]

    def refuse(text):
        raise RuntimeError("publisher is shut down")

    c2 = Collect()
    w2 = RecognitionWorker(NodeConfig.from_values({}), Broken(), Outputs(refuse, refuse), c2)
    w2.process(PathRequest("x.jpg", time.monotonic()))  # no exception out of the worker
    assert any("could not publish" in m for _, m in c2.lines)


def test_worker_camera_errors_are_throttled(recognizer):
    c = Collect()
    w = worker_for(recognizer, c, image_topic="/cam")
    grey = np.full((120, 160), 128, np.uint8)
    for i in range(3):
        msg = w.process(ImageRequest(ImageFrame("mono8", 120, 160, 160, grey.tobytes(), header=common.header_dict(i, 0, "c")),
                                     "/cam", time.monotonic()))
        assert msg["error"]["step"] == STEP_FACE_DETECTION and msg["header"]["stamp"]["sec"] == i
    assert len(c.results) == 3 and len([1 for level, _ in c.lines if level == "warning"]) == 1


def test_worker_thread_drops_images_that_arrive_while_busy_and_answers_every_path():
    class Slow:
        def __init__(self):
            self.seen = []

        def recognize(self, image):
            self.seen.append(image if isinstance(image, str) else "image")
            time.sleep(0.05)
            raise StepError(STEP_FACE_DETECTION, "no face found")

    c, slow = Collect(), Slow()
    w = RecognitionWorker(NodeConfig.from_values({"image_topic": "/cam", "rate_log_interval": 0.2}), slow, c.outputs(), c)
    w.start()
    try:
        grey = b"\x80" * 4
        for i in range(40):
            w.submit_image(ImageFrame("mono8", 2, 2, 2, grey, header=common.header_dict(i, 0, "c")))
            time.sleep(0.005)
        for i in range(3):
            w.submit_path(f"/p{i}.jpg")
        deadline = time.monotonic() + 20
        while len(w.mailbox) and time.monotonic() < deadline:
            time.sleep(0.02)
        time.sleep(0.5)
    finally:
        w.stop()
    images = slow.seen.count("image")
    assert 1 <= images < 20, images  # not one recognition per image: most were dropped
    assert [s for s in slow.seen if s != "image"] == [os.path.realpath(f"/p{i}.jpg") for i in range(3)]
    rate = [m for level, m in c.lines if level == "info" and m.startswith("processed")]
    assert rate and "camera images dropped while busy" in rate[0]
    assert sum(int(re.search(r"; (\d+) camera images dropped", m).group(1)) for m in rate) + images == 40


def test_result_json_has_what_perception_nodes_expect(recognizer):
    result = recognizer.recognize(sample_image_path())
    header = common.header_dict(12, 34, "cam")
    d = json.loads(common.to_json(common.result_message(result, kind="image", source="/cam", header=header)))
    for key in ("emotion", "emotion_by_angles", "au_codes", "aus", "scores", "points", "timings_ms", "face", "header"):
        assert key in d, key
    assert d["header"] == {"stamp": {"sec": 12, "nanosec": 34}, "frame_id": "cam"}
    err = common.error_message(StepError(STEP_READ, "file does not exist", "/x.jpg"), kind="path", source="/x.jpg")
    assert err["ok"] is False and err["error"] == {"step": STEP_READ, "reason": "file does not exist", "file": "/x.jpg"}


# --- the commands --------------------------------------------------------------------------------

def run_emrec(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "emrec.cli", *args], capture_output=True, text=True, timeout=timeout, cwd=REPO)


def test_ros_commands_are_registered_without_loading_ros():
    code = ("import sys, emrec.cli; p = emrec.cli.build_parser(); "
            "a = p.parse_args(['ros2', '--ros-args', '-p', 'model:=m.json']); b = p.parse_args(['ros1', '_model:=m.json']); "
            "print(a.ros_args, b.ros_args, [m for m in ('rclpy', 'rospy') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True).stdout
    assert out.strip() == "['-p', 'model:=m.json'] ['_model:=m.json'] []"


def test_ros2_arguments_put_the_params_file_first(tmp_path):
    from argparse import Namespace

    from emrec.ros.cli import ros2_arguments

    f = tmp_path / "p.yaml"
    f.write_text("emrec: {ros__parameters: {}}\n")
    args = Namespace(params_file=str(f), ros_args=["-p", "model:=x"])
    assert ros2_arguments(args) == ["--ros-args", "--params-file", str(f), "--ros-args", "-p", "model:=x"]
    with pytest.raises(emrec.EmrecError, match="does not exist"):
        ros2_arguments(Namespace(params_file=str(tmp_path / "nope.yaml"), ros_args=None))


def test_print_params_and_print_env():
    p = run_emrec("ros2", "--print-params")
    assert p.returncode == 0 and p.stdout == (ROS_FILES / "params.yaml").read_text()
    e = run_emrec("ros1", "--print-env")
    assert e.returncode == 0
    assert f"export ROS_PACKAGE_PATH={ROS_FILES}" in e.stdout and f"export EMREC_PYTHON={sys.executable}" in e.stdout


# ================================================================================================
# shared by test_ros2 and test_ros1
# ================================================================================================

#: Every wait of the middleware tests is bounded by one of these (seconds; the machine is shared).
STARTUP_TIMEOUT = 90
REQUEST_TIMEOUT = 60
CLIENT_TIMEOUT = 240


class ManagedProcess:
    """A process a test started: its own session, output to a log file, stopped by PID.

    stop() interrupts the process group (SIGINT, as Ctrl-C: roscore and roslaunch stop their
    children), then kills it if it is still there; children that the process reported starting in
    sessions of their own (roslaunch's "process[x]: started with pid [N]") are killed by their PID
    too if they outlive it.
    """

    def __init__(self, cmd: list[str], env: dict, log_path: Path, cwd: Path | None = None):
        self.cmd = [str(c) for c in cmd]
        self.log_path = Path(log_path)
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(self.cmd, env=env, cwd=cwd, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        self.pid = self.proc.pid

    def output(self) -> str:
        return re.sub(r"\x1b\[[0-9;]*m|\x1b\][^\x07]*\x07", "", self.log_path.read_text(errors="replace"))

    def child_pids(self) -> list[int]:
        return [int(p) for p in re.findall(r"started with pid \[(\d+)\]", self.output())]

    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait_for(self, pattern: str, timeout: float = STARTUP_TIMEOUT) -> re.Match:
        """The first match of `pattern` in the output; fails (with the output) on exit or timeout."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = re.search(pattern, self.output())
            if m:
                return m
            if not self.alive():
                pytest.fail(f"{self.cmd[0]} exited ({self.proc.returncode}) before {pattern!r}:\n{self.output()[-4000:]}")
            time.sleep(0.1)
        pytest.fail(f"no {pattern!r} from {' '.join(self.cmd)} in {timeout} s:\n{self.output()[-4000:]}")

    def stop(self, timeout: float = 20) -> None:
        children = self.child_pids()
        if self.alive():
            _signal_group(self.pid, signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                pass
        _signal_group(self.pid, signal.SIGKILL)  # whatever is left of its group
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            pass
        for pid in children:
            if _exists(pid):
                _signal_group(pid, signal.SIGKILL)
        self._log.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


def _signal_group(pgid: int, sig: int) -> None:
    try:
        os.killpg(pgid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _exists(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


#: The request loop both test clients run, as the text after each client's own part (test_ros2,
#: test_ros1). That part defines: STARTED, REQUEST_TIMEOUT, REPUBLISH_S (seconds after which an
#: unanswered image is published again; 0: never), requests, the lists emotions, results and
#: annotated that its subscriptions fill, wait_until(done, timeout), publish_path(text) and
#: publish_image(request); and it has waited until the node's topics are connected.
CLIENT_LOOP = r"""
print("connected after %.1f s" % (time.monotonic() - STARTED), flush=True)
replies = []
for r in requests:
    del emotions[:], results[:], annotated[:]
    t_request = time.monotonic()
    if r["op"] == "burst":  # images back to back, faster than the node recognises them
        sent = []
        for i in range(r["count"]):
            r["stamp"] = [r["stamp"][0], i]
            publish_image(r)
            sent.append(list(r["stamp"]))
        stamps = lambda: [[m["header"]["stamp"]["sec"], m["header"]["stamp"]["nanosec"]] for m in list(results)
                          if m["input"] == "image"]
        deadline, quiet, seen = time.monotonic() + REQUEST_TIMEOUT, time.monotonic(), 0
        while time.monotonic() - quiet < 3.0 and time.monotonic() < deadline:  # until 3 s without a result
            wait_until(lambda: len(stamps()) > seen, 0.2)
            if len(stamps()) > seen:
                quiet, seen = time.monotonic(), len(stamps())
        replies.append({"sent": sent, "answered": stamps(), "seconds": round(time.monotonic() - t_request, 2)})
        continue
    if r["op"] == "path":
        mine = lambda m: m["input"] == "path" and m["source"] == r["data"].strip()
        publish_path(r["data"])
    else:
        mine = lambda m: m["input"] == "image" and m["header"]["stamp"] == {"sec": r["stamp"][0], "nanosec": r["stamp"][1]}
        publish_image(r)
    found = lambda: next((m for m in list(results) if mine(m)), None)
    deadline = last = time.monotonic()
    deadline += REQUEST_TIMEOUT
    while found() is None and time.monotonic() < deadline:
        wait_until(lambda: found() is not None, 0.5)
        if r["op"] == "image" and REPUBLISH_S and found() is None and time.monotonic() - last > REPUBLISH_S:
            publish_image(r)
            last = time.monotonic()
    result = found()
    if result is not None and result["ok"] and r["op"] == "path":
        wait_until(lambda: emotions, 10.0)  # emrec and emrec/result are separate topics
    if r["op"] == "image":
        wait_until(lambda: r["stamp"] in annotated, 10.0)
    wait_until(lambda: False, 0.5)  # anything else that comes on emrec for this request
    replies.append({"result": result, "emotions": list(emotions), "annotated": list(annotated),
                    "seconds": round(time.monotonic() - t_request, 2)})
print("REPLIES " + json.dumps(replies), flush=True)
"""


def run_client(cmd: list[str], requests: list[dict], env: dict, tmp_path: Path, name: str) -> list[dict]:
    """Run a test client (a ROS 2 or ROS 1 process) on `requests`; its replies, one per request.

    Requests: {"op": "path", "data": TEXT} or {"op": "image", "raw": FILE, "height", "width",
    "encoding", "stamp": [sec, nanosec], "frame_id"}. A reply: {"result": the emrec/result message
    of the request (None if none came), "emotions": what came on emrec meanwhile, "annotated": the
    stamps of the images on emrec/image}.
    """
    req = tmp_path / f"{name}_requests.json"
    req.write_text(json.dumps(requests))
    with ManagedProcess([*cmd, req], env, tmp_path / f"{name}.log") as client:
        try:
            client.proc.wait(CLIENT_TIMEOUT)
        except subprocess.TimeoutExpired:
            pytest.fail(f"client {name} did not finish in {CLIENT_TIMEOUT} s:\n{client.output()[-4000:]}")
        out = client.output()
    lines = [line for line in out.splitlines() if line.startswith("REPLIES ")]
    assert client.proc.returncode == 0 and lines, f"client {name} failed ({client.proc.returncode}):\n{out[-4000:]}"
    return json.loads(lines[-1][len("REPLIES "):])


@functools.lru_cache(maxsize=None)
def expected_emotion(path: str) -> str:
    """What the node must answer: the in-process answer of the shipped model."""
    return Recognizer().recognize(path).emotion


def make_test_data(folder: Path) -> dict:
    """A data root with the sample, a text file named .jpg and a faceless image; the sample outside
    the root too; the sample's BGR pixels as raw bytes (for image messages)."""
    root, outside = folder / "faces", folder / "outside"
    root.mkdir(parents=True)
    outside.mkdir()
    shutil.copy(sample_image_path(), root / "sample.jpg")
    shutil.copy(sample_image_path(), outside / "sample.jpg")
    (root / "notes.jpg").write_text("not an image")
    cv2.imwrite(str(root / "blank.png"), np.full((240, 320, 3), 128, np.uint8))
    # A frame that fits Fast DDS's shared-memory segment (512 KB by default): larger frames go as
    # many UDP fragments, which best-effort delivery (the sensor-data QoS) loses on a loaded machine
    # (800x800 and 480x480 frames were lost here).
    bgr = cv2.resize(read_image(sample_image_path()), (320, 320), interpolation=cv2.INTER_AREA)
    (folder / "sample.bgr").write_bytes(bgr.tobytes())
    return {"root": root, "good": root / "sample.jpg", "outside": outside / "sample.jpg",
            "not_image": root / "notes.jpg", "no_face": root / "blank.png", "missing": root / "missing.jpg",
            "raw": folder / "sample.bgr", "height": bgr.shape[0], "width": bgr.shape[1],
            "expected": expected_emotion(str(sample_image_path()))}


def path_request(path) -> dict:
    return {"op": "path", "data": str(path)}


def image_request_for(data: dict, stamp: tuple[int, int], frame_id: str = "camera_optical", encoding: str = "bgr8") -> dict:
    return {"op": "image", "raw": str(data["raw"]), "height": data["height"], "width": data["width"],
            "encoding": encoding, "stamp": list(stamp), "frame_id": frame_id}


def burst_request(data: dict, sec: int, count: int = 30) -> dict:
    """`count` images (stamps sec.0, sec.1, ...) published back to back, faster than recognition."""
    return dict(image_request_for(data, (sec, 0)), op="burst", count=count)


def check_burst(reply: dict, node: "ManagedProcess", counted_by_node: bool) -> None:
    """Images that come while one is recognised are dropped, not queued: fewer answers than images,
    newer ones only, and the rate log says so. counted_by_node: the node's mailbox must have dropped
    some (ROS 1: TCPROS hands every image to the node); on ROS 2 the depth-1, best-effort reader may
    drop them before they reach the node."""
    sent, answered = reply["sent"], reply["answered"]
    assert answered and all(a in sent for a in answered), reply
    assert len(answered) < len(sent), f"every one of {len(sent)} images recognised: they were queued"
    assert answered == sorted(answered), "an older image was recognised after a newer one"
    node.wait_for(r"; [1-9]\d* camera images dropped while busy" if counted_by_node else r"camera images dropped while busy", 30)


def check_path_answer(reply: dict, data: dict, path) -> None:
    """The thesis's round trip: the right emotion on emrec, the full result on emrec/result."""
    assert reply["result"] is not None, f"no result for {path}"
    result = reply["result"]
    assert result["ok"], result
    assert reply["emotions"] == [data["expected"]] == [result["emotion"]]
    assert result["source"] == str(path) and result["input"] == "path" and result["header"] is None
    assert set(result["points"]) and result["au_codes"]["distances"] and result["timings_ms"]["total"] > 0


def check_image_answer(reply: dict, data: dict, stamp, frame_id: str = "camera_optical", annotated: bool = True) -> None:
    """A sensor_msgs/Image gets its result on emrec/result with the input's stamp and frame_id."""
    result = reply["result"]
    assert result is not None, "no result for the image message"
    assert result["ok"] and result["input"] == "image", result
    assert result["header"] == {"stamp": {"sec": stamp[0], "nanosec": stamp[1]}, "frame_id": frame_id}
    assert result["emotion"] == data["expected"]  # the same pixels as the sample file
    for key in ("emotion_by_angles", "au_codes", "aus", "scores", "points", "timings_ms"):
        assert result[key], key
    if annotated:
        assert list(stamp) in reply["annotated"], reply["annotated"]


def bad_then_good_requests(data: dict) -> list[dict]:
    return [path_request(p) for p in (data["missing"], data["not_image"], data["no_face"], data["outside"],
                                      "../outside/sample.jpg", data["good"])]


def check_bad_then_good(replies: list[dict], data: dict) -> None:
    """Each bad path: an error on emrec/result and nothing on emrec; then the good one is answered."""
    *bad, good = replies
    expected = [(STEP_READ, "does not exist"), (STEP_READ, "not an image"), (STEP_FACE_DETECTION, ""),
                (STEP_READ, "outside the node's data_roots"), (STEP_READ, "outside the node's data_roots")]
    for reply, (step, words) in zip(bad, expected):
        result = reply["result"]
        assert result is not None and result["ok"] is False, reply
        assert result["error"]["step"] == step and words in result["error"]["reason"], result["error"]
        assert reply["emotions"] == [], reply
    check_path_answer(good, data, data["good"])


def free_port() -> int:
    """A TCP port of 127.0.0.1 free a moment ago."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def check_gui_shows(port: int, path, reply: dict, timeout: float = 30.0) -> None:
    """The GUI the node serves beside it (its gui parameter), over real HTTP: its feed has the
    path's event with the result the node published on emrec/result, and the image it read."""
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + timeout
    while True:  # the node posts to the feed just after publishing
        with urllib.request.urlopen(f"{base}/api/ros", timeout=10) as r:
            feed = json.load(r)
        event = next((e for e in reversed(feed["events"]) if e["message"]["source"] == str(path)), None)
        if event is not None or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    assert feed["enabled"] and event is not None, feed
    assert event["message"] == reply["result"]
    with urllib.request.urlopen(f"{base}/{event['image']}", timeout=10) as r:
        assert r.headers["Content-Type"] == "image/png"
        shown = cv2.imdecode(np.frombuffer(r.read(), np.uint8), cv2.IMREAD_COLOR)
    assert (shown == read_image(str(path))).all()
    with urllib.request.urlopen(f"{base}/api/config", timeout=10) as r:
        assert json.load(r)["ros"] is True


def test_the_gui_serves_the_nodes_model_and_trains_beside_a_shipped_one(tmp_path, monkeypatch):
    """The GUI beside the node answers with the model and the face detection the node uses (points
    contour: the shipped contour model), and training in it never writes over a shipped model file."""
    pytest.importorskip("uvicorn", reason="the web extra is not installed")
    from emrec.recognizer import default_model_path
    from emrec.ros.gui import NodeGui

    monkeypatch.chdir(tmp_path)
    config = NodeConfig.from_values({"gui": "8123", "points": "contour", "min_face": 0.1, "both_detectors": True})
    node = common.make_recognizer(config)
    service = NodeGui(config, node)._server.config.app.state.service
    assert service.model_path == default_model_path("contour")
    assert service.recognizer.model is node.model  # the node's model, not a second copy
    assert service.recognizer.detector == node.detector  # and its face detection
    assert service.model_out == tmp_path / "emrec_model.json"
    own = tmp_path / "mine.json"
    node.model.save(own)
    config = NodeConfig.from_values({"gui": "8123", "model": str(own)})
    service = NodeGui(config, common.make_recognizer(config))._server.config.app.state.service
    assert service.model_path == service.model_out == own  # as `emrec serve --model mine.json`
