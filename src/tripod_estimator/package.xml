<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tripod_estimator</name>
  <version>0.1.0</version>
  <description>The stance unscented Kalman filter of the tripod (33 states, the feet as landmarks) on its noisy sensors.</description>
  <maintainer email="maintainers@tripod-stack.invalid">tripod stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>tripod_common</exec_depend>
  <exec_depend>tripod_description</exec_depend>
  <exec_depend>tripod_msgs_py</exec_depend>
  <exec_depend>tripod_runtime</exec_depend>
  <exec_depend>tripod_scenario</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- from PyPI (no rosdep key): mujoco; see requirements.txt for the pinned versions -->
  <!-- from PyPI: filterpy -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
