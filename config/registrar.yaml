# Parameters of the `registrar` node (ros2 run predator_ros registrar --ros-args --params-file <this file>).
registrar:
  ros__parameters:
    # QoS reliability of the `points` subscription: reliable | best_effort.
    # A LiDAR driver that publishes best_effort needs best_effort here (the node warns on a mismatch).
    reliability: reliable
    # QoS history depth of the `points` subscription, 1..1000.
    depth: 10
    # Seconds between count reports in the log, 0.1..3600.
    report_period_s: 5.0
