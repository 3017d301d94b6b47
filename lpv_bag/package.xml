<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lpv_bag</name>
  <version>0.1.0</version>
  <description>Run bags without ROS: the MCAP file and rosbag2 writer of the recorder, the reader, the repair of a cut bag (`lpv repair`), the message types. No rclpy.</description>
  <maintainer email="maintainers@lpv-tracking.invalid">LPV tracking maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>lpv_core</exec_depend>
  <!-- the .msg definitions of the network's types, read as files (no import) -->
  <exec_depend>lpv_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- mcap and rosbags come from pip (requirements/ros-jazzy.txt): no rosdep keys -->

  <!-- the linter tests in test/ run ruff (flake8 and pydocstyle rules), not ament_flake8 -->
  <test_depend>ruff</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
