# Driver preset: two GelSight Mini sensors published by GelSight's own ROS 2 example
# (gelsightinc/gsrobotics, examples/ros/showimages_ros2.py) and the lab drivers built from it:
#   - one topic per sensor, /gsmini_rawimg_<i> (0 = left finger, 1 = right finger here: swap if yours differ);
#   - sensor_msgs/Image from cv_bridge with encoding "passthrough": the BGR uint8 frame as captured;
#   - the header is never stamped (stamp 0, frame_id ''), so the stamp is the receipt time;
#   - published from a 20 Hz timer with the default QoS (reliable, depth 10).
# Use it beside the node's own params file (see config/drivers/realsense_ros.yaml for how).
/**:
  ros__parameters:
    tactile_left_topic: /gsmini_rawimg_0
    tactile_right_topic: /gsmini_rawimg_1
    tactile_transport: raw
    tactile_reliability: reliable          # the example publishes reliable: a reliable subscription gets every frame
    tactile_stamp_source: receipt          # never stamped: synchronize by arrival time (auto would find that out too, with a warning)
    tactile_passthrough_encoding: bgr8     # cv_bridge passthrough of an OpenCV frame
    tactile_min_interval_ms: 0.0           # both sensors leave the same timer callback: arrival gaps are not bounded
    # Receipt stamps lag the camera's capture stamps by the transport time and a 20 Hz timer adds up to
    # 25 ms to the nearest-frame distance: 50 ms keeps every set the camera and the sensors can form.
    slop_ms: 50.0
