<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dmr_bringup</name>
  <version>0.1.0</version>
  <description>Launcher and CLI, configuration and scenarios, MCAP recorder, replay, reports and benchmarks for DMR.</description>
  <maintainer email="maintainers@dmr.invalid">DMR maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>dmr_dynamics</exec_depend>
  <exec_depend>dmr_estimator</exec_depend>
  <exec_depend>dmr_controller</exec_depend>
  <exec_depend>dmr_xbee_bridge</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
