<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lpv_ros</name>
  <version>0.1.0</version>
  <description>Shared ROS-side code of the lpv nodes, the recorder and the runner: topic and node names and QoS as plain data, their rclpy profiles, the spin helper and the codec of the fixed-layout per-step messages.</description>
  <maintainer email="maintainers@lpv-tracking.invalid">LPV tracking maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>

  <!-- the linter tests in test/ run ruff (flake8 and pydocstyle rules), not ament_flake8 -->
  <test_depend>ruff</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
