<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tripod_runtime</name>
  <version>0.1.0</version>
  <description>The rclpy node runtime every shell shares: parameters, executor and spinning, diagnostics counters, the clock guard, graph checks, signals, real-time priority.</description>
  <maintainer email="maintainers@tripod-stack.invalid">tripod stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>tripod_common</exec_depend>
  <exec_depend>tripod_description</exec_depend>
  <exec_depend>tripod_msgs_py</exec_depend>
  <exec_depend>rclpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
