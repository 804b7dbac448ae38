# skillformer-infer parameters (ROS params file). Every key is a field of
# skillformer_core.live.node_config.InferNodeConfig; unknown keys and bad values are refused at start.
skillformer_infer:
  ros__parameters:
    checkpoint: checkpoints/cpu_lamp_replacement   # a shipped checkpoint, or <run>/model of skillformer-train
    task: ""                      # "" = the task the checkpoint was trained on; or a built-in name / task YAML path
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
    rgb_max_lag_ms: 0.0           # in_process mode only; see config/nodes/sync.yaml
    tactile_max_lag_ms: 30.0
    rgb_max_delay_ms: 0.0         # in_process mode only: the clock releases held sets (arrivals and a timer)
    tactile_max_delay_ms: 0.0
    release_period_ms: 2.0        # in_process mode, with a receipt delay bound: the clock-release timer
    gc_freeze: false              # true: freeze the objects alive after start-up (GC pauses walk only new ones)
    encode_ahead: true            # in_process mode only: encode each frame as it arrives, not once its set is complete
    sync_policy: approximate      # approximate (ApproximateTime) | latest (no policy wait, larger spread)
    rgb_stamp_source: auto        # header | receipt (arrival time) | auto (header; receipt if zero or frozen)
    tactile_stamp_source: auto
    rgb_passthrough_encoding: bgr8     # channel order of 'passthrough' / 8UC3 images (cv_bridge: BGR)
    tactile_passthrough_encoding: bgr8
    queue_size: 2                 # observations waiting for the model; older ones are dropped and counted
    progress_topic: /skill_progress
    events_topic: /skill_events
    active_skill_topic: /skillformer/active_skill
    stale_after_s: 0.5
    diagnostics_period_s: 1.0
    num_threads: 1                # 1 beat 2 end to end on a 2-core machine shared with sync + drivers
    device: cpu
    precision: fp32               # fp32 | bf16 | mixed (bf16 fusion, fp32 encoders); bf16/mixed need engine: torch
    engine: onnxruntime           # onnxruntime (ONNX graphs of the checkpoint, CPU fp32; faster) | torch
    onnx_cache_dir: ""            # "" = <checkpoint>/onnx; a writable directory for read-only checkpoints
    rate_adaptation: resample     # sets at another rate than trained: resample | refuse | off
    trained_tick_rate_hz: 0.0     # 0 = from the checkpoint (assumed 25 Hz where it stores none)
    rate_tolerance: 0.1           # within 10% of the trained rate every set is one tick
    min_rate_ratio: 0.5           # slower than half the trained rate is refused
    upstream_status: "skillformer_sync: synchronizer"   # synced mode: names the stream that stopped
