<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>batwing_common</name>
  <version>0.1.0</version>
  <description>Shared node plumbing for batwing: typed, range-checked parameters, the node main loop, QoS profiles, the low-pass filters.</description>
  <maintainer email="batwing@example.com">batwing lab</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>diagnostic_msgs</exec_depend>  <!-- worker: the ERROR of a dead work thread -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- cdr.py: message layouts from their definitions; currents_cdr.py: MotorCurrents' -->
  <exec_depend>rosidl_parser</exec_depend>
  <exec_depend>batwing_msgs</exec_depend>
  <!-- filters.py: the low-pass design and streaming filters -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>std_msgs</test_depend>
  <test_depend>geometry_msgs</test_depend>  <!-- test_common_cdr: layouts of real types -->
  <test_depend>sensor_msgs</test_depend>
  <test_depend>python3-yaml</test_depend>
  <test_depend>python3-matplotlib</test_depend>  <!-- test_common_figures: save_figure on a real figure -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
