<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kw_contract</name>
  <version>0.1.0</version>
  <description>What crosses the kneed walker stack's process boundaries: topic and service names (relative), each topic's QoS, state codes mirroring kw_msgs, joint names and leg-pair conventions, and the helpers every node shares.</description>
  <maintainer email="maintainers@kneed-walker.invalid">Kneed walker maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- qos and node_support; topics, codes, joints and frames need nothing. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- frame_msgs: /tf, /tf_static and the markers. -->
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>

  <test_depend>kw_msgs</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
