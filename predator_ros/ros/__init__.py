"""The registrar node and its ROS 2 adapters: the only part of predator_ros that imports rclpy and ROS
message packages (each module here does; the import tests check both ways)."""
