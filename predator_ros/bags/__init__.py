"""Bag I/O without rclpy (rosbags): reading rosbag2 (mcap, sqlite3) and ROS 1 bags, writing the replay's
output bag, converting KITTI sequences to bags, and recovering truncated mcap files."""
