<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>plant_sim</name>
  <version>0.1.0</version>
  <description>Plant node: the coupled LPV agents with uncertain Delta_ij(t), integrated with the core's zero-order-hold RK4 step; publishes rho, every agent's state and the sim clock, reads the followers' controls (lockstep or realtime) and writes a run summary.</description>
  <maintainer email="maintainers@lpv-tracking.invalid">LPV tracking maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>lpv_msgs</exec_depend>
  <exec_depend>lpv_core</exec_depend>
  <exec_depend>lpv_ros</exec_depend>

  <!-- the linter tests in test/ run ruff (flake8 and pydocstyle rules), not ament_flake8 -->
  <test_depend>ruff</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
