<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dmr_dynamics</name>
  <version>0.1.0</version>
  <description>DMR dynamics model (M, V, B, A, J, reduced dynamics (9)), plant integrator and mocap measurement model: pure math.</description>
  <maintainer email="maintainers@dmr.invalid">DMR maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
