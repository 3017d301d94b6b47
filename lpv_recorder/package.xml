<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lpv_recorder</name>
  <version>0.1.0</version>
  <description>The bag recorder node (`ros2 run lpv_recorder record`, `lpv record`): the network's topics taken raw from DDS into a rosbag2 bag (MCAP) written by lpv_bag, and its parameter file.</description>
  <maintainer email="maintainers@lpv-tracking.invalid">LPV tracking maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lpv_core</exec_depend>
  <exec_depend>lpv_ros</exec_depend>
  <exec_depend>lpv_bag</exec_depend>
  <exec_depend>lpv_msgs</exec_depend>
  <!-- the types of the recorded /diagnostics and /clock, imported by name -->
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>

  <!-- the linter tests in test/ run ruff (flake8 and pydocstyle rules), not ament_flake8 -->
  <test_depend>ruff</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
