"""The emrec node on ROS 2 (rclpy): `emrec ros2 [--params-file FILE] [--ros-args ...]`.

A shell around `common.RecognitionWorker`: declares the parameters of `common.PARAMETERS` (with
their descriptions, read-only: they are read once at start-up), turns messages into plain values
and publishes what the worker hands back. Topics and QoS:

- ``emrec_path`` (std_msgs/String, reliable, depth 10) in; ``emrec`` (std_msgs/String) out;
- ``image_topic`` (sensor_msgs/Image) in with the sensor-data QoS of ROS perception nodes (best
  effort, which also takes reliable publishers) at depth 1;
- ``emrec/result`` (std_msgs/String, JSON) and ``emrec/image`` (sensor_msgs/Image, bgr8) out.
"""

from __future__ import annotations

import array
import sys

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidTopicNameException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from std_msgs.msg import String

from . import common
from .gui import NodeGui

_TYPES = {
    "string": Parameter.Type.STRING, "string_array": Parameter.Type.STRING_ARRAY,
    "bool": Parameter.Type.BOOL, "double": Parameter.Type.DOUBLE,
}
#: Camera images: best effort, newest only (drop, don't queue).
IMAGE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=common.IMAGE_QUEUE_DEPTH,
                       reliability=ReliabilityPolicy.BEST_EFFORT)
#: Requests and answers: reliable, a few may wait.
TEXT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=common.PATH_QUEUE_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE)
ANNOTATED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)


class EmrecNode(Node):
    def __init__(self):
        super().__init__(common.NODE_NAME)
        self.config = common.NodeConfig.from_values(self._declare_parameters())
        recognizer = common.make_recognizer(self.config)
        self._emotion_pub = self.create_publisher(String, common.EMOTION_TOPIC, TEXT_QOS)
        self._result_pub = self.create_publisher(String, common.RESULT_TOPIC, TEXT_QOS)
        self._image_pub = (self.create_publisher(Image, common.ANNOTATED_TOPIC, ANNOTATED_QOS)
                           if self.config.publish_image else None)
        log = self.get_logger()
        self.gui = NodeGui(self.config, recognizer).start() if self.config.gui else None
        self.worker = common.RecognitionWorker(
            self.config, recognizer,
            common.Outputs(emotion=self._publish_text(self._emotion_pub), result=self._publish_text(self._result_pub),
                           image=self._publish_image if self._image_pub else None,
                           feed=self.gui.post if self.gui else None),
            log,
        ).start()
        self.create_subscription(String, common.PATH_TOPIC, lambda msg: self.worker.submit_path(msg.data), TEXT_QOS)
        if self.config.image_topic:
            try:
                self.create_subscription(Image, self.config.image_topic, self._on_image, IMAGE_QOS)
            except InvalidTopicNameException as exc:
                self.stop()
                raise common.ParameterError(f"image_topic: {exc}") from None
        if not self.config.roots:
            log.warning("data_roots is not set: the node reads any file a path on emrec_path names")
        log.info(common.describe(self.config, recognizer))
        if self.gui:
            (log.warning if self.gui.public else log.info)(self.gui.describe())

    def stop(self) -> None:
        """Stop the recognition thread and the GUI's server, if any."""
        self.worker.stop()
        if self.gui:
            self.gui.stop()

    def _declare_parameters(self) -> dict:
        values = {}
        for p in common.PARAMETERS:
            descriptor = ParameterDescriptor(description=p.description, read_only=True,
                                             dynamic_typing=p.name in common.EITHER_TEXT_OR_NUMBER)
            # An empty list can't tell its element type: declare string arrays by type (unset = []).
            default = _TYPES[p.kind] if p.kind == "string_array" else p.default
            try:
                values[p.name] = self.declare_parameter(p.name, default, descriptor).value
            except InvalidParameterTypeException as exc:
                raise common.ParameterError(f"{p.name}: {exc}; expected a {p.kind.replace('_', ' ')}") from None
        return values

    @staticmethod
    def _publish_text(publisher):
        def publish(text: str) -> None:
            publisher.publish(String(data=text))
        return publish

    def _on_image(self, msg: Image) -> None:
        stamp = msg.header.stamp
        self.worker.submit_image(common.ImageFrame(
            encoding=msg.encoding, height=msg.height, width=msg.width, step=msg.step, data=msg.data,
            is_bigendian=bool(msg.is_bigendian), header=common.header_dict(stamp.sec, stamp.nanosec, msg.header.frame_id)))

    def _publish_image(self, image, header: dict | None) -> None:
        fields = common.bgr_to_image_fields(image)
        msg = Image(height=fields["height"], width=fields["width"], encoding=fields["encoding"],
                    is_bigendian=fields["is_bigendian"], step=fields["step"])
        msg.data = array.array("B", fields["data"])
        if header is not None:
            msg.header.stamp.sec = header["stamp"]["sec"]
            msg.header.stamp.nanosec = header["stamp"]["nanosec"]
            msg.header.frame_id = header["frame_id"]
        else:
            msg.header.stamp = self.get_clock().now().to_msg()
        self._image_pub.publish(msg)


def run(ros_args: list[str]) -> int:
    """Start the node with these ROS arguments (``--ros-args ...``) and spin until shut down."""
    rclpy.init(args=[common.NODE_NAME, *ros_args])
    node = None
    try:
        node = EmrecNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.stop()
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(run(sys.argv[1:]))
