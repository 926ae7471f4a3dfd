<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>kw_tools</name>
  <version>0.1.0</version>
  <description>Tools of the kneed walker stack that belong to no single node: topic introspection (kw_topic), rosbag2 recording and playback (kw_record, kw_play), the launch-free bringup, and the live view in Foxglove (kw_foxglove).</description>
  <maintainer email="maintainers@kneed-walker.invalid">Kneed walker maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>kw_msgs</exec_depend>
  <exec_depend>kw_contract</exec_depend>
  <exec_depend>kw_walker</exec_depend>
  <exec_depend>kw_mocap_node</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
