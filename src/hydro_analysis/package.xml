<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hydro_analysis</name>
  <version>0.1.0</version>
  <description>hydro-servo results from records: step metrics, spectra and Bode, identification, energy, model curves, run specs, evaluation and reports with figures. Imports no ROS package (no rclpy): a rig bag is analysed on any machine.</description>
  <maintainer email="hydro-servo@example.org">hydro-servo developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>hydro_msgs_py</exec_depend>
  <exec_depend>hydro_plant</exec_depend>
  <exec_depend>hydro_controller</exec_depend>
  <exec_depend>hydro_estimator</exec_depend>
  <exec_depend>hydro_bag</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-rosbags</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
