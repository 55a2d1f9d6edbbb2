"""The emrec ROS 1 node on real middleware: Debian's roscore, roslaunch, rostopic and rospy. No mocks.

A roscore of this test only (127.0.0.1, a free port, ROS_HOME in a temporary folder) runs the node
the way the thesis did, `roslaunch emrec start.launch` (appendix E.2), after the shell lines of
`emrec ros1 --print-env`; the client is a rospy program on Debian's python3, as a node written for
the thesis's emrec would be. A second node started as `emrec ros1 __ns:=/direct` is driven with
`rostopic pub` and `rostopic echo`. Every process (roscore, roslaunch, the nodes, the clients) is
stopped by its PID, also when a test fails.
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
import time
import xmlrpc.client

import pytest
import yaml

from test_ros_common import (
    CLIENT_LOOP, REQUEST_TIMEOUT, STARTUP_TIMEOUT, ManagedProcess, bad_then_good_requests, burst_request,
    check_bad_then_good, check_burst, check_gui_shows, check_image_answer, check_path_answer, free_port,
    image_request_for, make_test_data, path_request, run_client,
)

if shutil.which("roscore") is None or shutil.which("roslaunch") is None or shutil.which("rostopic") is None:
    pytest.skip("roscore/roslaunch/rostopic not found: the ROS 1 tests need Debian's python3-rospy python3-roslaunch "
                "python3-rostopic python3-std-msgs python3-sensor-msgs (`tools/setup.sh test` installs them)",
                allow_module_level=True)

#: Debian's python3, which has rospy: the client runs on it, as any ROS 1 program would.
ROS1_PYTHON = "/usr/bin/python3"
CAMERA = "/emrec_test/camera"

CLIENT = r'''
import time; STARTED = time.monotonic()
import json, sys
import rospy
from sensor_msgs.msg import Image
from std_msgs.msg import String

REQUEST_TIMEOUT, CAMERA = float(sys.argv[1]), sys.argv[2]
REPUBLISH_S = 0  # TCPROS delivers every message
requests = json.load(open(sys.argv[3]))
rospy.init_node("emrec_test_client", anonymous=True, disable_signals=True)
emotions, results, annotated = [], [], []
path_pub = rospy.Publisher("emrec_path", String, queue_size=10)
image_pub = rospy.Publisher(CAMERA, Image, queue_size=50)
subs = [rospy.Subscriber("emrec", String, lambda m: emotions.append(m.data)),
        rospy.Subscriber("emrec/result", String, lambda m: results.append(json.loads(m.data)))]
image_sub = rospy.Subscriber("emrec/image", Image, lambda m: annotated.append([m.header.stamp.secs, m.header.stamp.nsecs]),
                             buff_size=2**24)
pixels = lambda path, cache={}: cache.setdefault(path, open(path, "rb").read())

def wait_until(done, timeout):
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline:
        time.sleep(0.05)
    return done()

def publish_path(text):
    path_pub.publish(String(data=text))

def publish_image(r):
    msg = Image(height=r["height"], width=r["width"], encoding=r["encoding"], step=r["width"] * 3, data=pixels(r["raw"]))
    msg.header.stamp = rospy.Time(*r["stamp"])
    msg.header.frame_id = r["frame_id"]
    image_pub.publish(msg)

images = any(r["op"] in ("image", "burst") for r in requests)
connected = lambda: (path_pub.get_num_connections() >= 1 and all(s.get_num_connections() >= 1 for s in subs)
                     and (not images or (image_pub.get_num_connections() >= 1 and image_sub.get_num_connections() >= 1)))
if not wait_until(connected, REQUEST_TIMEOUT):
    sys.exit("the emrec node's topics were not connected")
time.sleep(0.5)
''' + CLIENT_LOOP + '''
rospy.signal_shutdown("done")
'''


@pytest.fixture(scope="module")
def ros1_env(tmp_path_factory):
    home = tmp_path_factory.mktemp("ros1_home")
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_HOSTNAME", "ROS_NAMESPACE", "PYTHONPATH", "PYTHONHOME")}
    port = free_port()
    env.update({"ROS_MASTER_URI": f"http://127.0.0.1:{port}", "ROS_IP": "127.0.0.1", "ROS_HOME": str(home),
                "ROS_LOG_DIR": str(home / "log"), "PYTHONUNBUFFERED": "1", "ROSCONSOLE_STDOUT_LINE_BUFFERED": "1"})
    return env


@pytest.fixture(scope="module")
def roscore(ros1_env, tmp_path_factory):
    port = ros1_env["ROS_MASTER_URI"].rsplit(":", 1)[1]
    core = ManagedProcess(["roscore", "-p", port], ros1_env, tmp_path_factory.mktemp("roscore") / "roscore.log")
    try:
        master = xmlrpc.client.ServerProxy(ros1_env["ROS_MASTER_URI"])
        deadline = time.monotonic() + STARTUP_TIMEOUT
        while True:
            try:
                master.getPid("/emrec_test")
                break
            except OSError:
                if time.monotonic() > deadline or not core.alive():
                    pytest.fail(f"roscore did not come up on port {port}:\n{core.output()[-3000:]}")
                time.sleep(0.2)
        core.wait_for(r"started core service \[/rosout\]")
        yield master
    finally:
        core.stop()


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return make_test_data(tmp_path_factory.mktemp("ros1_data"))


@pytest.fixture(scope="module")
def launched(roscore, ros1_env, data, tmp_path_factory):
    """`roslaunch emrec start.launch` with data_roots, a camera topic, annotated images and the GUI
    beside the node (appendix E.2's launch, after which "the GUI opens")."""
    print_env = f"{shlex.quote(sys.executable)} -m emrec.cli ros1 --print-env"
    port = free_port()
    launch = (f'eval "$({print_env})" && exec roslaunch emrec start.launch '
              f"data_roots:={shlex.quote('[' + str(data['root']) + ']')} image_topic:={CAMERA} publish_image:=true "
              f"rate_log_interval:=1.0 gui:={port}")
    proc = ManagedProcess(["bash", "-c", launch], ros1_env, tmp_path_factory.mktemp("roslaunch") / "roslaunch.log")
    proc.gui_port = port
    try:
        proc.wait_for(r"emrec node ready")
        yield proc
    finally:
        proc.stop()
        for pid in proc.child_pids():  # the node, in a session of its own, is gone too
            assert not _running(pid), f"node process {pid} outlived roslaunch"


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ", 1)[1][0] != "Z"
    except (FileNotFoundError, IndexError):
        return False


def client(requests, env, tmp_path, name="client"):
    return run_client([ROS1_PYTHON, "-c", CLIENT, str(REQUEST_TIMEOUT), CAMERA], requests, env, tmp_path, name)


def test_ros1_python_packages_beside_this_environment():
    """The node's process: Debian's rospy and ROS 1 messages, this environment's numpy, yaml, OpenCV."""
    code = ("import sys; from emrec.ros.ros1_node import use_ros1_packages; use_ros1_packages(); "
            "import rospy, std_msgs.msg, sensor_msgs.msg, numpy, yaml, cv2; "
            "print(rospy.__file__, std_msgs.msg.__file__, sensor_msgs.msg.Image._type, numpy.__file__, yaml.__file__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    rospy_file, std_msgs_file, image_type, numpy_file, yaml_file = out.stdout.split()
    assert rospy_file.startswith("/usr/lib/python3/dist-packages/") and std_msgs_file.startswith("/usr/lib/python3/dist-packages/")
    assert image_type == "sensor_msgs/Image"  # ROS 1's message, not ROS 2's namesake from the wheels
    assert numpy_file.startswith(sys.prefix) and yaml_file.startswith(sys.prefix)


def test_path_on_emrec_path_gets_the_emotion_on_emrec(launched, ros1_env, data, tmp_path):
    reply, = client([path_request(data["good"])], ros1_env, tmp_path)
    check_path_answer(reply, data, data["good"])
    assert launched.alive()


def test_the_gui_beside_the_node_shows_what_it_received(launched, ros1_env, data, tmp_path):
    """Appendix E.2: the GUI shows the image of a path received via ROS, with what the node published."""
    launched.wait_for(rf"GUI at http://127.0.0.1:{launched.gui_port}/")
    reply, = client([path_request(data["good"])], ros1_env, tmp_path)
    check_gui_shows(launched.gui_port, data["good"], reply)


def test_image_message_gets_a_result_with_its_stamp(launched, ros1_env, data, tmp_path):
    stamp = (1_700_000_321, 654_321_000)
    reply, = client([image_request_for(data, stamp)], ros1_env, tmp_path)
    check_image_answer(reply, data, stamp)
    launched.wait_for(r"processed \d+ inputs?.*camera images dropped while busy", 30)


def test_images_faster_than_recognition_are_dropped(launched, ros1_env, data, tmp_path):
    reply, = client([burst_request(data, 1_700_000_600)], ros1_env, tmp_path)
    check_burst(reply, launched, counted_by_node=True)
    assert launched.alive()


def test_bad_paths_get_errors_and_the_node_answers_the_next_good_one(launched, ros1_env, data, tmp_path):
    replies = client(bad_then_good_requests(data), ros1_env, tmp_path)
    check_bad_then_good(replies, data)
    assert launched.alive()
    assert "outside the node's data_roots" in launched.output()


def _wait_subscribed(master, topic: str, prefix: str) -> None:
    deadline = time.monotonic() + REQUEST_TIMEOUT
    while time.monotonic() < deadline:
        _, _, (_, subscribers, _) = master.getSystemState("/emrec_test")
        if any(t == topic and any(n.startswith(prefix) for n in nodes) for t, nodes in subscribers):
            return
        time.sleep(0.2)
    pytest.fail(f"nothing subscribed {topic}")


def _echoed(echo: ManagedProcess) -> str:
    try:
        echo.proc.wait(REQUEST_TIMEOUT)
    except subprocess.TimeoutExpired:
        pytest.fail(f"rostopic echo got nothing:\n{echo.output()}")
    return yaml.safe_load(echo.output().split("---")[0])["data"]


def test_rostopic_pub_and_echo_with_emrec_ros1(roscore, ros1_env, data, tmp_path):
    node = ManagedProcess([sys.executable, "-m", "emrec.cli", "ros1", "__ns:=/direct", f"_data_roots:=[{data['root']}]"],
                          ros1_env, tmp_path / "node.log")
    with node:
        node.wait_for(r"emrec node ready")
        with ManagedProcess(["rostopic", "echo", "-n", "1", "/direct/emrec"], ros1_env, tmp_path / "echo.log") as echo, \
                ManagedProcess(["rostopic", "echo", "-n", "1", "/direct/emrec/result"], ros1_env, tmp_path / "echo_result.log") as echo_result:
            _wait_subscribed(roscore, "/direct/emrec", "/rostopic_")
            _wait_subscribed(roscore, "/direct/emrec/result", "/rostopic_")
            with ManagedProcess(["rostopic", "pub", "-1", "/direct/emrec_path", "std_msgs/String", f"data: '{data['good']}'"],
                                ros1_env, tmp_path / "pub.log") as pub:
                assert pub.proc.wait(REQUEST_TIMEOUT) == 0, pub.output()
            assert _echoed(echo) == data["expected"]
            result = json.loads(_echoed(echo_result))
            assert result["ok"] and result["emotion"] == data["expected"] and result["source"] == str(data["good"])
        assert node.alive()
    assert node.proc.returncode == 0, node.output()  # SIGINT (Ctrl-C) ends the node cleanly
