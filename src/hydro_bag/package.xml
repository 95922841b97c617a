<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hydro_bag</name>
  <version>0.1.0</version>
  <description>hydro-servo bags: rosbag2 (version 9, MCAP) through rosbags: the kill-safe writer, reader, arrays, stamp checks, reindex and recovery; the recorder and player nodes and hydro bag.</description>
  <maintainer email="hydro-servo@example.org">hydro-servo developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>hydro_msgs_py</exec_depend>
  <exec_depend>hydro_plant</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-rosbags</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
