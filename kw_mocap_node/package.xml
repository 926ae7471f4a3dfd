<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kw_mocap_node</name>
  <version>0.1.0</version>
  <description>Vicon CSV and C3D ingest, sagittal projection, derivatives, replay and parameter estimation for the kneed walker.</description>
  <maintainer email="maintainers@kneed-walker.invalid">Kneed walker maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>kw_msgs</exec_depend>
  <exec_depend>kw_contract</exec_depend>
  <exec_depend>kw_walker</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
