<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tf2_msgs</name>
  <version>0.0.0</version>
  <description>
    Stand-in for tf2_msgs where it is not installed (the PyPI ROS 2 wheels): only TFMessage, defined
    as upstream, so /tf and /tf_static are wire-compatible. COLCON_IGNORE keeps colcon from building
    it in a real ROS 2 workspace, where the distribution's tf2_msgs is used instead.
  </description>
  <maintainer email="predator_ros@example.com">predator_ros maintainers</maintainer>
  <license>MIT</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>geometry_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
