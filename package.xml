<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>predator_ros</name>
  <version>0.1.0</version>
  <description>
    LiDAR loop closure where ICP fails (low overlap, opposite direction, lateral offset): keyframes from
    PointCloud2 are verified with PREDATOR overlap-aware registration (Huang et al., CVPR 2021).
  </description>
  <maintainer email="predator_ros@example.com">predator_ros maintainers</maintainer>
  <license>MIT</license>

  <!-- Every import of the code (tests/test_foundation_package.py checks them); rosdep keys, *-pip where
       the package is only on PyPI. -->
  <depend>rclpy</depend>
  <depend>builtin_interfaces</depend>
  <depend>rcl_interfaces</depend>
  <depend>rosgraph_msgs</depend>
  <depend>std_msgs</depend>
  <depend>std_srvs</depend>
  <depend>sensor_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>nav_msgs</depend>
  <depend>visualization_msgs</depend>
  <depend>tf2_msgs</depend>
  <depend>predator_ros_interfaces</depend>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-open3d</exec_depend>
  <exec_depend>python3-gtsam</exec_depend>
  <exec_depend>python3-rosbags</exec_depend>
  <exec_depend>python3-pydantic</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-typer</exec_depend>
  <exec_depend>python3-kiss-icp-pip</exec_depend>
  <exec_depend>python3-kiss-matcher-pip</exec_depend>
  <exec_depend>python3-ray-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>ament_index_python</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
