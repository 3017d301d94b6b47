<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lpv_core</name>
  <version>0.1.0</version>
  <description>Numerical core (no rclpy): scenarios, graphs, Theorem 1 LMIs, Lemma 1 interpolation, Theorem 2 certificate, gain tables, plant model and reference simulator, and the lpv CLI.</description>
  <maintainer email="maintainers@lpv-tracking.invalid">LPV tracking maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- the per-step kernels (lpv_core/_kernels.pyx) are compiled at build: Cython, pinned in
       requirements/core.txt (pip), and a C compiler -->
  <build_depend>cython3</build_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <!-- the linter tests in test/ run ruff (flake8 and pydocstyle rules), not ament_flake8 -->
  <test_depend>ruff</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
