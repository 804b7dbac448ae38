# Example launch file (skillformer-launch): replay a recording, synchronize its three sensor streams
# with skillformer-sync, and record the synchronized observations into a new bag.
#
#   skillformer-launch config/launch/record_synced.yaml --set bag=bags/lamp_replacement_0000 out=/tmp/synced
#
# The schema is documented in skillformer_core/live/launch_spec.py. Relative paths are taken from the
# directory skillformer-launch is started in (run it from the repository root).
name: record_synced

arguments:
  bag: bags/lamp_replacement_0000       # the recording to replay
  out: bags/synced_observations         # where the synchronized observations are written
  rate: 1.0                             # playback speed factor

env:
  ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST   # keep this session's traffic on this machine
  FASTRTPS_DEFAULT_PROFILES_FILE: config/dds/fastdds_large_frames.xml   # frames over shared memory (robot.yaml)

sigint_timeout_s: 5.0
sigterm_timeout_s: 5.0
exit_grace_s: 2.0     # time for the last synced sets to reach the recorder after the player finished

processes:
  - name: sync
    command: skillformer-sync
    params_file: config/nodes/sync.yaml
    params: {slop_ms: 40.0}
    required: true                        # no synchronizer, no session

  - name: recorder
    module: skillformer_ros.bag_cli
    args: [record, /skillformer/synced_observation, -o, "${out}", --overwrite]
    required: true                        # a failed recording fails the launch

  - name: player
    bag_play:
      bag: "${bag}"
      rate: "${rate}"
      loop: false
      # Start only once the synchronizer subscribes to all three sensor topics (no lost first frames),
      # then give the recorder a moment to connect to the synchronizer's output as well.
      wait_for_subscribers: 1
      wait_timeout_s: 15.0
      delay_s: 1.0
    exit_when_done: true                  # the session ends exit_grace_s after the bag was played
