# Parameters of the emrec ROS 2 node:  emrec ros2 --params-file params.yaml
# (or: emrec ros2 --ros-args --params-file params.yaml -p name:=value). The same parameters are
# ROS 1's private parameters (start.launch). All are read once, at start-up.
emrec:
  ros__parameters:
    # model file written by `emrec train`, or "default" for the model shipped with emrec
    model: default
    # feature-point backend: "contour" (the thesis's contour points, Algorithm 4), or another one
    # this emrec offers; "": the one the model was trained with
    points: ""
    # the only folders paths on emrec_path may name (symbolic links resolved; relative paths are
    # taken inside them); not set: any file the node can read. For example:
    # data_roots: ["/srv/faces", "/home/robot/images"]
    # sensor_msgs/Image topic to recognise (bgr8, rgb8, mono8, bgra8, rgba8, mono16); "": off
    image_topic: ""
    # publish the input with face box, feature points and emotion on emrec/image
    publish_image: false
    # seconds between log lines of the processing rate (0: no rate log)
    rate_log_interval: 10.0
    # smallest face searched, as a share of the image's shorter side, in (0, 1]; 0.1 finds faces
    # half as large (further from the camera) at ~1.8 times the time per image
    min_face: 0.2
    # run the fallback face detector (BlazeFace) on every image too and add the faces the Haar
    # cascade missed (a masked or turned person beside others; the result's faces); ~1.3 times
    # the time of a 1024x681 image
    both_detectors: false
    # serve the web GUI (the thesis's four views, appendix E.2) beside the node at PORT or HOST:PORT
    # (host 127.0.0.1 unless given), showing each input as it arrives; needs emrec[web]; "": off
    gui: ""
