<?xml version="1.0"?>
<!-- Makes this folder the ROS 1 package "emrec", so that roslaunch finds start.launch and the node
     (`roslaunch emrec start.launch`, appendix E.2) once the folder is on ROS_PACKAGE_PATH, which the
     print-env option of `emrec ros1` prints. emrec itself is installed with pip, not built by catkin. -->
<package format="2">
  <name>emrec</name>
  <version>0.1.0</version>
  <description>Facial expression recognition (emotions and FACS Action Units) from images: the emrec node.</description>
  <maintainer email="emrec@localhost">emrec</maintainer>
  <license>MIT</license>
  <exec_depend>rospy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
</package>
