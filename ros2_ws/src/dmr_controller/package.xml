<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dmr_controller</name>
  <version>0.1.0</version>
  <description>Reference trajectories, the SMC + robust saturation controller, baseline controllers, and the trajectory_planner and controller nodes.</description>
  <maintainer email="maintainers@dmr.invalid">DMR maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>dmr_common</exec_depend>
  <exec_depend>dmr_dynamics</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
