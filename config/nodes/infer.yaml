# skillformer-infer parameters (ROS params file). Every key is a field of
# skillformer_core.node_config.InferNodeConfig; unknown keys and bad values are refused at start.
skillformer_infer:
  ros__parameters:
    checkpoint: artifacts/checkpoints/cpu_lamp_replacement
    task: lamp_replacement
    input_mode: synced            # synced (from skillformer-sync) | in_process (synchronize here)
    synced_topic: /skillformer/synced_observation
    rgb_topic: /camera/camera/color/image_raw
    tactile_left_topic: /gsmini_left/image_raw
    tactile_right_topic: /gsmini_right/image_raw
    rgb_transport: raw
    tactile_transport: raw
    rgb_reliability: reliable     # realsense-ros publishes reliable; best_effort for a best-effort driver
    tactile_reliability: best_effort  # matches reliable and best-effort GelSight drivers alike
    slop_ms: 40.0
    rgb_min_interval_ms: 25.0     # in_process mode only; see config/nodes/sync.yaml
    tactile_min_interval_ms: 10.0
    sync_policy: approximate      # approximate (ApproximateTime) | latest (no policy wait, larger spread)
    queue_size: 2                 # observations waiting for the model; older ones are dropped and counted
    progress_topic: /skill_progress
    events_topic: /skill_events
    active_skill_topic: /skillformer/active_skill
    stale_after_s: 0.5
    diagnostics_period_s: 1.0
    num_threads: 1                # 1 beat 2 end to end on a 2-core machine shared with sync + drivers
    device: cpu
    precision: fp32               # fp32 | bf16 | mixed (bf16 fusion, fp32 encoders)
