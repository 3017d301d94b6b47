<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lpv_live</name>
  <version>0.1.0</version>
  <description>Live view of a run in Foxglove: the network's topics as their CDR bytes and derived channels (tracking errors and relative distances, J(t) against the certified bound and the sampled reference, late controls and latency) served over Foxglove's WebSocket protocol by foxglove-sdk.</description>
  <maintainer email="maintainers@lpv-tracking.invalid">LPV tracking maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lpv_msgs</exec_depend>
  <exec_depend>lpv_core</exec_depend>
  <exec_depend>lpv_ros</exec_depend>
  <!-- message definitions of the channels' schemas (lpv_bag.bag_types) -->
  <exec_depend>lpv_bag</exec_depend>
  <!-- foxglove-sdk is a PyPI package (requirements/ros-jazzy.txt), not a rosdep key -->

  <!-- the linter tests in test/ run ruff (flake8 and pydocstyle rules), not ament_flake8 -->
  <test_depend>ruff</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
