"""The emrec ROS 2 node on real middleware (rclpy, Fast DDS): no mocks.

The node runs as `emrec ros2` in its own process; the client is a separate rclpy process, as a
robot's node would be. Discovery is confined to this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=
LOCALHOST) and to a domain id of this test run only, so that other ROS 2 processes on the machine
(other engineers' tests) neither see nor disturb ours. Every process is stopped by its PID.
"""

from __future__ import annotations

import importlib.util
import os
import random
import socket
import sys
from pathlib import Path

import pytest
import yaml

from emrec.imageio import read_image

from test_ros_common import (
    CLIENT_LOOP, STARTUP_TIMEOUT, ManagedProcess, bad_then_good_requests, burst_request, check_bad_then_good,
    check_burst, check_gui_shows, check_image_answer, check_path_answer, free_port, image_request_for,
    make_test_data, path_request, run_client,
)

pytestmark = pytest.mark.skipif(importlib.util.find_spec("rclpy") is None,
                                reason="ROS 2 (rclpy) is not installed: pip install 'emrec[ros2]'")

CAMERA = "/emrec_test/camera"

#: A client written for the thesis's node: publish a path on emrec_path, listen on emrec. It also
#: listens on emrec/result and emrec/image and publishes images, for the checks beyond the thesis.
CLIENT = r'''
import time; STARTED = time.monotonic()
import array, json, sys
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from sensor_msgs.msg import Image
from std_msgs.msg import String

REQUEST_TIMEOUT, CAMERA = float(sys.argv[1]), sys.argv[2]
REPUBLISH_S = 3.0  # the node takes camera images best effort
requests = json.load(open(sys.argv[3]))
rclpy.init()
node = Node("emrec_test_client")
emotions, results, annotated = [], [], []
path_pub = node.create_publisher(String, "emrec_path", 10)
image_pub = node.create_publisher(Image, CAMERA, QoSProfile(depth=50))
node.create_subscription(String, "emrec", lambda m: emotions.append(m.data), 10)
node.create_subscription(String, "emrec/result", lambda m: results.append(json.loads(m.data)), 10)
node.create_subscription(Image, "emrec/image", lambda m: annotated.append([m.header.stamp.sec, m.header.stamp.nanosec]), 1)
pixels = lambda path, cache={}: cache.setdefault(path, open(path, "rb").read())

def wait_until(done, timeout):
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    return done()

def publish_path(text):
    path_pub.publish(String(data=text))

def publish_image(r):
    msg = Image(height=r["height"], width=r["width"], encoding=r["encoding"], step=r["width"] * 3)
    msg.data = array.array("B", pixels(r["raw"]))
    msg.header.stamp.sec, msg.header.stamp.nanosec = r["stamp"]
    msg.header.frame_id = r["frame_id"]
    image_pub.publish(msg)

images = any(r["op"] in ("image", "burst") for r in requests)
connected = lambda: (path_pub.get_subscription_count() >= 1 and node.count_publishers("/emrec") >= 1
                     and node.count_publishers("/emrec/result") >= 1
                     and (not images or image_pub.get_subscription_count() >= 1))
if not wait_until(connected, REQUEST_TIMEOUT):
    sys.exit("the emrec node was not discovered")
wait_until(lambda: False, 1.0)  # let the node's writers match our readers too
''' + CLIENT_LOOP + '''
node.destroy_node()
rclpy.shutdown()
'''


@pytest.fixture(scope="module")
def ros2_env(tmp_path_factory):
    home = tmp_path_factory.mktemp("ros2_home")
    env = dict(os.environ)
    for var in ("ROS_LOCALHOST_ONLY", "ROS_STATIC_PEERS", "FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
        env.pop(var, None)
    env.update({
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_DOMAIN_ID": str(random.SystemRandom().randint(100, 200)),
        "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
        "ROS_HOME": str(home), "ROS_LOG_DIR": str(home / "log"),
        "PYTHONUNBUFFERED": "1", "RCUTILS_COLORIZED_OUTPUT": "0",
    })
    return env


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return make_test_data(tmp_path_factory.mktemp("ros2_data"))


def start_node(env: dict, log: Path, *args: str) -> ManagedProcess:
    node = ManagedProcess([sys.executable, "-m", "emrec.cli", "ros2", *args], env, log)
    node.wait_for(r"emrec node ready", STARTUP_TIMEOUT)
    return node


@pytest.fixture(scope="module")
def node(ros2_env, data, tmp_path_factory):
    """The node, its parameters from a parameter file: data_roots, a camera topic, annotated images,
    the GUI beside it (on 127.0.0.1)."""
    tmp = tmp_path_factory.mktemp("ros2_node")
    params = tmp / "params.yaml"
    port = free_port()
    params.write_text(yaml.safe_dump({"emrec": {"ros__parameters": {
        "data_roots": [str(data["root"])], "image_topic": CAMERA, "publish_image": True, "rate_log_interval": 1.0,
        "gui": str(port)}}}))
    proc = start_node(ros2_env, tmp / "node.log", "--params-file", str(params))
    proc.gui_port = port
    try:
        yield proc
    finally:
        proc.stop()


def client(requests, env, tmp_path, name="client"):
    return run_client([sys.executable, "-c", CLIENT, "60", CAMERA], requests, env, tmp_path, name)


def test_path_on_emrec_path_gets_the_emotion_on_emrec(node, ros2_env, data, tmp_path):
    reply, = client([path_request(data["good"])], ros2_env, tmp_path)
    check_path_answer(reply, data, data["good"])
    assert node.alive()


def test_the_gui_beside_the_node_shows_what_it_received(node, ros2_env, data, tmp_path):
    """Appendix E.2: the GUI shows the image of a path received via ROS, with what the node published."""
    assert f"GUI at http://127.0.0.1:{node.gui_port}/" in node.output()
    reply, = client([path_request(data["good"])], ros2_env, tmp_path)
    check_gui_shows(node.gui_port, data["good"], reply)


def test_image_message_gets_a_result_with_its_stamp(node, ros2_env, data, tmp_path):
    stamp = (1_700_000_123, 456_789)
    reply, = client([image_request_for(data, stamp)], ros2_env, tmp_path)
    check_image_answer(reply, data, stamp)
    node.wait_for(r"processed \d+ inputs?.*camera images dropped while busy", 30)  # the rate log


def test_images_faster_than_recognition_are_dropped(node, ros2_env, data, tmp_path):
    reply, = client([burst_request(data, 1_700_000_500)], ros2_env, tmp_path)
    check_burst(reply, node, counted_by_node=False)
    assert node.alive()


def test_bad_paths_get_errors_and_the_node_answers_the_next_good_one(node, ros2_env, data, tmp_path):
    replies = client(bad_then_good_requests(data), ros2_env, tmp_path)
    check_bad_then_good(replies, data)
    assert node.alive()
    log = node.output()
    assert "outside the node's data_roots" in log and "does not exist" in log  # warnings in the node's log


def test_ros_args_set_parameters_and_errors_end_the_command_cleanly(ros2_env, data, tmp_path):
    # A second node, on a domain of its own: the module's node (same name, same topics) is still running.
    ros2_env = dict(ros2_env, ROS_DOMAIN_ID=str(int(ros2_env["ROS_DOMAIN_ID"]) + 1))
    # -p on the command line: data_roots of the outside folder only, so the shipped data root is refused
    outside_root = str(Path(data["outside"]).parent)
    with start_node(ros2_env, tmp_path / "node.log", "--ros-args", "-p", f"data_roots:=[{outside_root}]") as node:
        refused, good = client([path_request(data["good"]), path_request(data["outside"])], ros2_env, tmp_path)
        assert refused["result"]["error"]["reason"].startswith("outside the node's data_roots") and refused["emotions"] == []
        check_path_answer(good, data, data["outside"])
    assert node.proc.returncode == 0, node.output()  # SIGINT (Ctrl-C) ends the node cleanly
    bad = ManagedProcess([sys.executable, "-m", "emrec.cli", "ros2", "--ros-args", "-p", "points:=nonsense"],
                         ros2_env, tmp_path / "bad.log")
    with bad:
        assert bad.proc.wait(STARTUP_TIMEOUT) == 2
    assert "emrec: error: points:" in bad.output() and "Traceback" not in bad.output()
    with socket.socket() as taken:  # the GUI's port held by another program
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        busy = ManagedProcess([sys.executable, "-m", "emrec.cli", "ros2", "--ros-args", "-p", f"gui:={port}"],
                              ros2_env, tmp_path / "busy.log")
        with busy:
            assert busy.proc.wait(STARTUP_TIMEOUT) == 2
    assert f"emrec: error: gui: could not serve the GUI at 127.0.0.1:{port}" in busy.output()


def test_the_gui_page_shows_a_path_received_via_ros(node, ros2_env, data, tmp_path):
    """Appendix E.2 in a real browser: the node's GUI page, a path published on emrec_path by
    another node, then the image in the Overview, the thesis's status line and, after Start
    AFERS, the same emotion as the node published."""
    sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright is not installed: tools/setup.sh test")
    from test_web_browser import CHROMIUM, CHROMIUM_ARGS, UI_TIMEOUT, screenshot

    if not Path(CHROMIUM).exists():
        pytest.skip(f"{CHROMIUM} is missing: run tools/setup.sh test (installs Debian's chromium)")
    expect = sync_api.expect
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.set_default_timeout(UI_TIMEOUT)
            page.goto(f"http://127.0.0.1:{node.gui_port}/")
            expect(page.locator("#ros-follow-label")).to_be_visible()
            reply, = client([path_request(data["good"])], ros2_env, tmp_path)
            status = page.locator("#status")
            expect(status).to_contain_text(f"Image path received via ROS message: {data['good']}")
            expect(status).to_contain_text(f"the node published {reply['result']['emotion']} on emrec")
            width = page.wait_for_function(
                "() => { const i = document.getElementById('input-image'); return i.complete && i.naturalWidth; }")
            assert width.json_value() == read_image(str(data["good"])).shape[1]
            screenshot(page, "ros")  # with EMREC_UPDATE_SCREENSHOTS=1 also docs/screenshots/web_ros.png
            page.click("#start-afers")
            expect(page.locator("#overview-result")).to_be_visible()
            assert page.text_content("#emotion") == reply["result"]["emotion"]
        finally:
            browser.close()
