"""ROS 2 adapter: the only part of predator_ros that imports rclpy and ROS message packages."""
