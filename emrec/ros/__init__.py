"""The ROS interface of the thesis (sections 5.1, 5.3, appendix E.2), for ROS 2 and ROS 1.

Other nodes publish an image path on ``emrec_path`` (std_msgs/String) and receive the emotion by
distance parameters on ``emrec`` (std_msgs/String, e.g. "neutral"). Beyond the thesis the node also
recognises a camera topic (sensor_msgs/Image) and publishes the full result as JSON on
``emrec/result`` and, optionally, an annotated image on ``emrec/image``.

Like every interface, a thin shell around `emrec.Recognizer`:

- `emrec.ros.common`     what both nodes share, with no ROS import: parameters, path checks,
  image-message conversion, result JSON, the drop-not-queue mailbox, rate logging, the worker;
- `emrec.ros.ros2_node`  the ROS 2 node (rclpy): `emrec ros2 [--ros-args ...]`;
- `emrec.ros.ros1_node`  the ROS 1 node (rospy, Debian's packages): `emrec ros1 [_param:=value ...]`;
- `emrec.ros.cli`        the `ros2` and `ros1` subcommands (rclpy / rospy imported only when run);
- ``start.launch``, ``package.xml``, ``emrec_ros1_node``: `roslaunch emrec start.launch` (ROS 1);
- ``params.yaml``: a parameter file for `emrec ros2 --params-file` (ROS 2).

This package imports nothing of ROS itself, so `emrec recognize` never loads rclpy or rospy.
"""
