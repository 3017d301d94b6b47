<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lpv_bringup</name>
  <version>0.1.0</version>
  <description>Bring-up of the live network: the runner behind `lpv run` (which starts lpv_recorder's recorder), network emulation, launch files for full ROS 2 installs.</description>
  <maintainer email="maintainers@lpv-tracking.invalid">LPV tracking maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>lpv_core</exec_depend>
  <exec_depend>lpv_ros</exec_depend>
  <exec_depend>lpv_recorder</exec_depend>
  <exec_depend>lpv_analysis</exec_depend>
  <exec_depend>lpv_msgs</exec_depend>
  <exec_depend>gain_server</exec_depend>
  <exec_depend>agent_node</exec_depend>
  <exec_depend>plant_sim</exec_depend>

  <!-- the linter tests in test/ run ruff (flake8 and pydocstyle rules), not ament_flake8 -->
  <test_depend>ruff</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
