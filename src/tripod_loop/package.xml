<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tripod_loop</name>
  <version>0.1.0</version>
  <description>The per-period loop without ROS (ClosedLoop) and the metrics: what tests, benches, sweeps and tuning share.</description>
  <maintainer email="maintainers@tripod-stack.invalid">tripod stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>tripod_controller</exec_depend>
  <exec_depend>tripod_description</exec_depend>
  <exec_depend>tripod_estimator</exec_depend>
  <exec_depend>tripod_scenario</exec_depend>
  <exec_depend>tripod_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
