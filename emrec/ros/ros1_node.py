"""The emrec node on ROS 1 (rospy, from Debian's packages): `emrec ros1 [_param:=value ...]`.

A shell around `common.RecognitionWorker`, with the parameters of `common.PARAMETERS` read as
private parameters (``~model``, ``~data_roots``, ...: ``<param>`` inside the launch file's
``<node>``, or ``_model:=...`` on the command line). Topics as on ROS 2: ``emrec_path`` in,
``emrec`` out (the thesis), ``image_topic`` in (queue size 1), ``emrec/result`` and
``emrec/image`` out.

ROS 1 and this environment: Debian's rospy is pure Python, installed for Debian's python3 in
/usr/lib/python3/dist-packages, while emrec runs on this environment's Python (numpy 2, OpenCV 5).
`use_ros1_packages` makes both importable in one process without touching system files: ROS 1's
folder goes at the *end* of sys.path, so this environment's numpy, PyYAML, ... win; only ROS 1's
message packages (std_msgs, sensor_msgs, ...: ROS 2's wheels ship packages of the same names and
another API) are imported from ROS 1's folder first, by a finder in front of sys.meta_path.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import os
import sys

from ..errors import EmrecError
from . import common
from .gui import NodeGui

#: Where Debian bookworm's python3-rospy and python3-*-msgs install their packages.
DEBIAN_DIST_PACKAGES = "/usr/lib/python3/dist-packages"
#: Other folders holding rospy and the message packages (os.pathsep-separated), instead of Debian's.
PATH_VARIABLE = "EMREC_ROS1_PYTHONPATH"


class _Ros1MessagePackages(importlib.abc.MetaPathFinder):
    """Imports the named top-level packages from ROS 1's folders, ahead of sys.path."""

    def __init__(self, folders: list[str], names: set[str]):
        self.folders = folders
        self.names = names

    def find_spec(self, fullname, path=None, target=None):
        if path is None and fullname in self.names:
            return importlib.machinery.PathFinder.find_spec(fullname, self.folders)
        return None  # submodules follow their package's __path__, i.e. ROS 1's folder


def _is_message_package(folder: str, name: str) -> bool:
    return any(os.path.isfile(os.path.join(folder, name, sub, "__init__.py")) for sub in ("msg", "srv"))


def ros1_folders() -> list[str]:
    """The folders ROS 1's Python packages come from: $EMREC_ROS1_PYTHONPATH, else rospy's own
    folder where rospy is importable already (a sourced ROS 1), else Debian's dist-packages."""
    given = [f for f in os.environ.get(PATH_VARIABLE, "").split(os.pathsep) if f]
    if given:
        return given
    spec = importlib.util.find_spec("rospy")
    if spec is not None and spec.origin:
        return [os.path.dirname(os.path.dirname(spec.origin))]
    return [DEBIAN_DIST_PACKAGES]


def use_ros1_packages(folders: list[str] | None = None) -> list[str]:
    """Make ROS 1's rospy and message packages importable in this Python (see the module text)."""
    folders = folders if folders is not None else ros1_folders()
    if not any(os.path.isfile(os.path.join(f, "rospy", "__init__.py")) for f in folders):
        raise EmrecError(
            f"ROS 1's rospy was not found in {os.pathsep.join(folders)}: install Debian's python3-rospy "
            f"python3-roslaunch python3-rostopic python3-std-msgs python3-sensor-msgs, or set {PATH_VARIABLE} "
            f"to the folder holding rospy")
    names = {n for f in folders if os.path.isdir(f) for n in os.listdir(f) if _is_message_package(f, n)}
    clashing = sorted(n for n in names if n in sys.modules
                      and not any(str(getattr(sys.modules[n], "__file__", "")).startswith(f) for f in folders))
    if clashing:
        raise EmrecError(f"ROS 2's {', '.join(clashing)} is imported already; run the ROS 1 node in its own process")
    if not any(isinstance(f, _Ros1MessagePackages) for f in sys.meta_path):
        sys.meta_path.insert(0, _Ros1MessagePackages(folders, names))
    sys.path.extend(f for f in folders if f not in sys.path)
    return folders


class _RospyLog:
    def __init__(self, rospy):
        self.info, self.warning, self.error = rospy.loginfo, rospy.logwarn, rospy.logerr


def run(argv: list[str]) -> int:
    """Start the node (argv: ROS 1 remappings, ``_param:=value``) and spin until shut down."""
    use_ros1_packages()
    import rospy
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    rospy.init_node(common.NODE_NAME, argv=[common.NODE_NAME, *argv])
    worker = gui = None
    try:
        private = rospy.get_name().rstrip("/") + "/"
        unknown = sorted(n[len(private):] for n in rospy.get_param_names()
                         if n.startswith(private) and n[len(private):].split("/")[0] not in common.PARAMETER_NAMES)
        if unknown:
            rospy.logwarn(f"ignoring unknown private parameters {', '.join(unknown)}; "
                          f"known: {', '.join(common.PARAMETER_NAMES)}")
        config = common.NodeConfig.from_values({p.name: rospy.get_param("~" + p.name, None) for p in common.PARAMETERS})
        recognizer = common.make_recognizer(config)
        emotion_pub = rospy.Publisher(common.EMOTION_TOPIC, String, queue_size=common.PATH_QUEUE_DEPTH)
        result_pub = rospy.Publisher(common.RESULT_TOPIC, String, queue_size=common.PATH_QUEUE_DEPTH)
        image_pub = rospy.Publisher(common.ANNOTATED_TOPIC, Image, queue_size=1) if config.publish_image else None

        def publish_image(image, header: dict | None) -> None:
            fields = common.bgr_to_image_fields(image)
            msg = Image(height=fields["height"], width=fields["width"], encoding=fields["encoding"],
                        is_bigendian=fields["is_bigendian"], step=fields["step"], data=fields["data"])
            if header is not None:
                msg.header.stamp = rospy.Time(header["stamp"]["sec"], header["stamp"]["nanosec"])
                msg.header.frame_id = header["frame_id"]
            else:
                msg.header.stamp = rospy.Time.now()
            image_pub.publish(msg)

        def on_image(msg) -> None:
            stamp = msg.header.stamp
            worker.submit_image(common.ImageFrame(
                encoding=msg.encoding, height=msg.height, width=msg.width, step=msg.step, data=msg.data,
                is_bigendian=bool(msg.is_bigendian), header=common.header_dict(stamp.secs, stamp.nsecs, msg.header.frame_id)))

        gui = NodeGui(config, recognizer).start() if config.gui else None
        worker = common.RecognitionWorker(
            config, recognizer,
            common.Outputs(emotion=lambda text: emotion_pub.publish(String(data=text)),
                           result=lambda text: result_pub.publish(String(data=text)),
                           image=publish_image if image_pub else None,
                           feed=gui.post if gui else None),
            _RospyLog(rospy),
        ).start()
        rospy.Subscriber(common.PATH_TOPIC, String, lambda msg: worker.submit_path(msg.data),
                         queue_size=common.PATH_QUEUE_DEPTH)
        if config.image_topic:
            # A large buff_size: with rospy's 64 KiB default, a camera image waits behind stale ones.
            rospy.Subscriber(config.image_topic, Image, on_image, queue_size=common.IMAGE_QUEUE_DEPTH, buff_size=2**26)
        if not config.roots:
            rospy.logwarn("data_roots is not set: the node reads any file a path on emrec_path names")
        rospy.loginfo(common.describe(config, recognizer))
        if gui:
            (rospy.logwarn if gui.public else rospy.loginfo)(gui.describe())
        rospy.spin()
    finally:
        if worker is not None:
            worker.stop()
        if gui is not None:
            gui.stop()
        if not rospy.is_shutdown():
            rospy.signal_shutdown("emrec node stopped")
    return 0
