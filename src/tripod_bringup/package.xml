<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tripod_bringup</name>
  <version>0.1.0</version>
  <description>Launcher, MCAP recorder and player, offline analysis and plots for the tripod stack.</description>
  <maintainer email="maintainers@tripod-stack.invalid">tripod stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>tripod_common</exec_depend>
  <exec_depend>tripod_controller</exec_depend>
  <exec_depend>tripod_description</exec_depend>
  <exec_depend>tripod_estimator</exec_depend>
  <exec_depend>tripod_loop</exec_depend>
  <exec_depend>tripod_msgs_py</exec_depend>
  <exec_depend>tripod_runtime</exec_depend>
  <exec_depend>tripod_scenario</exec_depend>
  <exec_depend>tripod_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- from PyPI (no rosdep key): mujoco; see requirements.txt for the pinned versions -->
  <!-- from PyPI: mcap -->
  <!-- from PyPI: dask, distributed (tripod-sweep) -->
  <!-- from PyPI: foxglove-sdk (tripod-view), pillow (the report's GIF) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
