"""predator_ros: PREDATOR overlap-aware point-cloud registration for LiDAR loop closure.

The core (geometry, data, model, training, registration, mapping) is plain Python and never
imports rclpy; `predator_ros.ros` is the thin ROS 2 adapter over it.
"""

__version__ = "0.1.0"
