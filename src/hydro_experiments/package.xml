<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hydro_experiments</name>
  <version>0.1.0</version>
  <description>hydro-servo bring-up and the work on top of the graph: offline simulator, run configuration, launch (separate and composed), experiments, the fault campaign, the benchmark and the hydro command line.</description>
  <maintainer email="hydro-servo@example.org">hydro-servo developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>hydro_msgs_py</exec_depend>
  <exec_depend>hydro_plant</exec_depend>
  <exec_depend>hydro_estimator</exec_depend>
  <exec_depend>hydro_controller</exec_depend>
  <exec_depend>hydro_daq</exec_depend>
  <exec_depend>hydro_bag</exec_depend>
  <exec_depend>hydro_analysis</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-rosbags</exec_depend>
  <exec_depend>foxglove-sdk-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
