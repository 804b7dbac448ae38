"""What the live nodes do, without ROS: their validated configuration (:mod:`.node_config`), the
inference runtime (:mod:`.runtime`: load, estimate, watch the sensors, recover), the bounded queue
between callbacks and the worker (:mod:`.queues`) and launch files as data (:mod:`.launch_spec`).
``skillformer_ros`` only translates between these and rclpy.
"""
