<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>batwing_driver</name>
  <version>0.1.0</version>
  <description>Driver of the batwing rig: Arduino Uno firmware, binary serial protocol, the serial bridge node (driver_node).</description>
  <maintainer email="batwing@example.com">batwing lab</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>batwing_msgs</exec_depend>
  <exec_depend>batwing_common</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <exec_depend>ament_index_python</exec_depend>
  <!-- Without a port, driver_node starts batwing_rig's batwing-fake-rig executable as a child
       process (found through the ament index; nothing of batwing_rig is imported). It is not a
       run dependency: the driver of a real board does not need the rig's physics (batwing_sim,
       numba). batwing_bringup, which runs the hardware-free graph, depends on batwing_rig; the
       driver's own tests that start the rig need it built (it depends on this package). -->
  <test_depend>python3-pytest</test_depend>
  <!-- test_firmware_host: the firmware's ramp against the twin's FlapSchedule -->
  <test_depend>batwing_sim</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
