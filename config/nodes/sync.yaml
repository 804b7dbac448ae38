# skillformer-sync parameters (ROS params file). Every key is a field of
# skillformer_core.live.node_config.SyncNodeConfig; unknown keys and bad values are refused at start.
skillformer_sync:
  ros__parameters:
    rgb_topic: /camera/camera/color/image_raw
    tactile_left_topic: /gsmini_left/image_raw
    tactile_right_topic: /gsmini_right/image_raw
    rgb_transport: raw            # raw | compressed
    tactile_transport: raw
    rgb_reliability: reliable     # realsense-ros publishes reliable; best_effort for a best-effort driver
    tactile_reliability: best_effort  # matches reliable and best-effort GelSight drivers alike
    input_depth: 10
    slop_ms: 40.0                 # largest stamp spread of a synchronized set
    queue_size: 30
    age_penalty: 0.0
    rgb_min_interval_ms: 25.0     # stamp-gap lower bounds: sets go out sooner (0 = none); see SyncNodeConfig
    tactile_min_interval_ms: 10.0
    rgb_max_lag_ms: 0.0           # arrival lag bounds, as stamps (0 = none): a lost frame is known lost sooner; see SyncNodeConfig
    tactile_max_lag_ms: 30.0
    rgb_max_delay_ms: 0.0         # receipt delay bounds on this node's clock (0 = none): the clock releases held sets; see SyncNodeConfig
    tactile_max_delay_ms: 0.0     # (/diagnostics <stream>.delay_max_ms: the longest receipt - stamp seen)
    sync_policy: approximate      # approximate (ApproximateTime) | latest (no policy wait, larger spread)
    rgb_stamp_source: auto        # header | receipt (arrival time) | auto (header; receipt if zero or frozen)
    tactile_stamp_source: auto
    rgb_passthrough_encoding: bgr8     # channel order of 'passthrough' / 8UC3 images (cv_bridge: BGR)
    tactile_passthrough_encoding: bgr8
    output_topic: /skillformer/synced_observation
    output_queue_size: 4
    release_period_ms: 2.0        # the clock-release timer, with a receipt delay bound only
    stale_after_s: 0.5            # no frame from a sensor for this long: reported stale on /diagnostics
    diagnostics_period_s: 1.0
