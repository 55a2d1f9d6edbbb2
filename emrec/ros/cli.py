"""`emrec ros2` and `emrec ros1`: the emrec node on ROS 2 or ROS 1 (rclpy / rospy imported only here).

    emrec ros2 [--params-file FILE] [--ros-args -p model:=m.json -p image_topic:=/camera/image_raw ...]
    emrec ros1 [_model:=m.json _image_topic:=/camera/image_raw ...]
    emrec ros2 --print-params > my_params.yaml        # the parameter file to start from
    eval "$(emrec ros1 --print-env)"; roslaunch emrec start.launch    # appendix E.2's command
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path

from ..errors import EmrecError
from .common import PARAMETER_NAMES

#: The folder of start.launch, params.yaml, package.xml and emrec_ros1_node.
ROS_FILES = Path(__file__).resolve().parent


def register(subparsers) -> None:
    r2 = subparsers.add_parser(
        "ros2", help="run the emrec ROS 2 node (emrec_path -> emrec, camera -> emrec/result)",
        description="The emrec node on ROS 2: subscribes emrec_path (std_msgs/String) and image_topic "
                    "(sensor_msgs/Image), publishes emrec (the emotion), emrec/result (JSON) and emrec/image. "
                    f"Parameters: {', '.join(PARAMETER_NAMES)}.")
    r2.add_argument("--params-file", metavar="FILE", help="a ROS 2 parameter file (see --print-params)")
    r2.add_argument("--print-params", action="store_true", help="print the shipped parameter file and exit")
    r2.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=None, metavar="ARG",
                    help="ROS 2 arguments, to the end of the line: -p name:=value, --params-file FILE, -r from:=to")
    r2.set_defaults(func=cmd_ros2)

    r1 = subparsers.add_parser(
        "ros1", help="run the emrec ROS 1 node (Debian's rospy; a roscore must be running)",
        description="The emrec node on ROS 1: the same topics and parameters as `emrec ros2`, as private "
                    "parameters (_model:=..., or <param> in start.launch).")
    r1.add_argument("--print-env", action="store_true",
                    help="print the shell lines that let `roslaunch emrec start.launch` find the node, and exit")
    r1.add_argument("ros_args", nargs=argparse.REMAINDER, metavar="ARG",
                    help="ROS 1 arguments: _param:=value, topic:=remapped, __ns:=..., __name:=...")
    r1.set_defaults(func=cmd_ros1)


def ros2_arguments(args) -> list[str]:
    """The ROS arguments of `emrec ros2`: its --params-file first, so that -p values override it."""
    ros_args: list[str] = []
    if args.params_file:
        if not Path(args.params_file).is_file():
            raise EmrecError(f"parameter file {args.params_file} does not exist")
        ros_args += ["--ros-args", "--params-file", str(args.params_file)]
    if args.ros_args is not None:
        ros_args += ["--ros-args", *args.ros_args]
    return ros_args


def cmd_ros2(args) -> int:
    if args.print_params:
        sys.stdout.write((ROS_FILES / "params.yaml").read_text())
        return 0
    ros_args = ros2_arguments(args)
    try:
        from . import ros2_node
    except ImportError as exc:
        raise EmrecError(f"ROS 2 is not installed for {sys.executable} ({exc}); install it with "
                         f"pip install 'emrec[ros2]'") from None
    return ros2_node.run(ros_args)


def print_env() -> str:
    """Shell lines for roslaunch: the emrec package's folder and the Python that has emrec."""
    return (f"export ROS_PACKAGE_PATH={shlex.quote(str(ROS_FILES))}${{ROS_PACKAGE_PATH:+:$ROS_PACKAGE_PATH}}\n"
            f"export EMREC_PYTHON={shlex.quote(sys.executable)}\n")


def cmd_ros1(args) -> int:
    if args.print_env:
        node = ROS_FILES / "emrec_ros1_node"
        if not os.access(node, os.X_OK):  # roslaunch starts only executable node files
            print(f"emrec: warning: {node} is not executable; roslaunch will not find the node: chmod +x {node}",
                  file=sys.stderr)
        sys.stdout.write(print_env())
        return 0
    from . import ros1_node

    return ros1_node.run(args.ros_args)
