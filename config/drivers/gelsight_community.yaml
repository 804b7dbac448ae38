# Driver preset: two GelSight Mini sensors behind the community ROS 2 drivers this project defaults to:
# one node per finger publishing /gsmini_left/image_raw and /gsmini_right/image_raw as bgr8, stamped at
# publish time (not capture time: stamps jitter and lag), sensor-data QoS (best effort). 25 Hz.
# Use it beside the node's own params file (see config/drivers/realsense_ros.yaml for how).
/**:
  ros__parameters:
    tactile_left_topic: /gsmini_left/image_raw
    tactile_right_topic: /gsmini_right/image_raw
    tactile_transport: raw
    tactile_reliability: best_effort       # matches best-effort and reliable publishers alike
    tactile_stamp_source: auto             # publish-time header stamps; receipt time only if they are zero or frozen
    tactile_passthrough_encoding: bgr8
    tactile_min_interval_ms: 10.0          # publish-stamped 25 Hz frames jitter down to ~13 ms apart
