"""ROS 2 messages without ROS: the stamp conversion, decoders that read any message object (rclpy's or
the rosbags typestore's), and the one builder of the registrar's output messages. The node builds
them with rclpy classes (predator_ros/ros/conversions.py), the replay's output bag with the rosbags
typestore (predator_ros/bags/typestore.py): the same code, so both carry the same messages."""
