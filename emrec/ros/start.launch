<!-- The emrec node on ROS 1, as in the thesis (appendix E.2): roslaunch emrec start.launch
     (or roslaunch /path/to/emrec/ros/start.launch), once this folder is on ROS_PACKAGE_PATH and
     EMREC_PYTHON is set: the shell lines the print-env option of `emrec ros1` prints (docs/ros.md).
     Each argument sets the node's private parameter of the same name:
     roslaunch emrec start.launch image_topic:=/camera/image_raw data_roots:="[/srv/faces]"

     The node runs on the Python that has emrec installed (numpy 2, OpenCV 5), not on Debian's
     python3 that runs roslaunch: launch-prefix puts that Python, the "python" argument, in front
     of the emrec_ros1_node script. -->
<launch>
  <arg name="python" default="$(optenv EMREC_PYTHON python3)" doc="the Python that has emrec installed, e.g. /path/to/.venv/bin/python"/>
  <arg name="model" default="default" doc="model file written by `emrec train`, or default (the shipped model)"/>
  <arg name="points" default="" doc="feature-point backend, e.g. contour; empty: the one the model was trained with"/>
  <arg name="data_roots" default="[]" doc="YAML list of the only folders paths on emrec_path may name, e.g. [/srv/faces]; []: any path"/>
  <arg name="image_topic" default="" doc="sensor_msgs/Image topic to recognise; empty: off"/>
  <arg name="publish_image" default="false" doc="publish the annotated image on emrec/image"/>
  <arg name="rate_log_interval" default="10.0" doc="seconds between processing-rate log lines (0: off)"/>
  <arg name="min_face" default="0.2" doc="smallest face searched, as a share of the image's shorter side; 0.1: faces half as large, ~1.8x the time"/>
  <arg name="both_detectors" default="false" doc="also run the fallback face detector on every image and add the faces the cascade missed (a masked person in a group); ~1.3x the time of a 1024x681 image"/>
  <arg name="gui" default="" doc="PORT or HOST:PORT: serve the web GUI beside the node, as the thesis's launch opened its GUI (e.g. gui:=8000); empty: off"/>

  <node pkg="emrec" type="emrec_ros1_node" name="emrec" output="screen" launch-prefix="$(arg python)">
    <param name="model" type="str" value="$(arg model)"/>
    <param name="points" type="str" value="$(arg points)"/>
    <param name="data_roots" type="yaml" value="$(arg data_roots)"/>
    <param name="image_topic" type="str" value="$(arg image_topic)"/>
    <param name="publish_image" type="bool" value="$(arg publish_image)"/>
    <param name="rate_log_interval" type="double" value="$(arg rate_log_interval)"/>
    <param name="min_face" type="double" value="$(arg min_face)"/>
    <param name="both_detectors" type="bool" value="$(arg both_detectors)"/>
    <param name="gui" type="str" value="$(arg gui)"/>
  </node>
</launch>
