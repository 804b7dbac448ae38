# skillformer-launch config/launch/robot.yaml --set checkpoint=checkpoints/cpu_bottle_capping
# skillformer-launch config/launch/robot.yaml --set checkpoint=artifacts/runs/my_task/model   # your own model
#
# task "" runs the task the checkpoint was trained on (its stored task graph); --set task=NAME_OR_YAML
# picks another one of its tasks (a built-in name or a task YAML path, checked against its skills).
#
# The online pipeline next to the real UMI-Tac drivers (started separately): synchronizer, inference
# node and the example planner. How the drivers publish (topics, encodings, QoS, stamp source) comes from
# the driver presets in config/drivers/; GelSight's own ROS 2 example (/gsmini_rawimg_<i>, passthrough,
# never stamped, 20 Hz) instead of the community drivers:
#   skillformer-launch config/launch/robot.yaml \
#       --set 'drivers=[config/drivers/realsense_ros.yaml, config/drivers/gsrobotics.yaml]'
# A single topic can still be changed: --set sync.params.rgb_topic=/my/cam (a -p wins over every file).
name: robot

arguments:
  task: ""
  checkpoint: checkpoints/cpu_lamp_replacement
  drivers: [config/drivers/realsense_ros.yaml, config/drivers/gelsight_community.yaml]

env:
  ROS_AUTOMATIC_DISCOVERY_RANGE: LOCALHOST   # remove to let other machines see /skill_progress
  # Fast DDS (Jazzy's default middleware) carries a 921 KB camera frame in UDP fragments unless its
  # shared-memory segment holds one (config/dds/fastdds_large_frames.xml; docs/performance.md). Start the
  # drivers with the same variable: the publisher's segment is the one that counts. Your own profile:
  # --set env.FASTRTPS_DEFAULT_PROFILES_FILE=/path/to/profile.xml
  FASTRTPS_DEFAULT_PROFILES_FILE: config/dds/fastdds_large_frames.xml

processes:
  - name: sync
    command: skillformer-sync
    params_file: config/nodes/sync.yaml
    drivers: "${drivers}"
    required: true

  - name: infer
    command: skillformer-infer
    params_file: config/nodes/infer.yaml
    drivers: "${drivers}"                   # the same presets: passthrough order, rates and in_process inputs
    params: {checkpoint: "${checkpoint}", task: "${task}"}
    required: true

  - name: planner
    command: skillformer-planner-example
    args: [--every, "25"]
