# Driver preset: the wrist camera as realsense-ros (ros2 launch realsense2_camera rs_launch.py) publishes it.
# A ROS params file for every node (/**): give it as a second --params-file after the node's own,
#   skillformer-sync --ros-args --params-file config/nodes/sync.yaml --params-file config/drivers/realsense_ros.yaml
# or as `drivers:` in a launch file (config/launch/robot.yaml); `skillformer-bag export|eval --drivers` read it too.
# Only sensor-input parameters are allowed here (skillformer_core.live.node_config.SENSOR_INPUT_FIELDS).
/**:
  ros__parameters:
    rgb_topic: /camera/camera/color/image_raw   # rgb8 by default; .../image_raw/compressed with rgb_transport: compressed
    rgb_transport: raw
    rgb_reliability: reliable      # realsense-ros image QoS is the system default (reliable)
    rgb_stamp_source: auto         # capture-stamped (global time); auto only steps in if stamps were zero or frozen
    rgb_passthrough_encoding: rgb8 # not used by realsense-ros (it names its encoding); kept explicit
    # Profiles are WxHxFPS (15, 30 or 60 Hz): 12 ms stays below the 60 Hz frame gap (16.7 ms), so the
    # ApproximateTime proof by lower bounds holds at every profile. A model trained at 25 Hz sets sees the
    # sets resampled to its rate by skillformer-infer (rate_adaptation).
    rgb_min_interval_ms: 12.0
