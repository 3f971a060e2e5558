<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>batwing_rig</name>
  <version>0.1.0</version>
  <description>The hardware-free batwing rig (batwing-fake-rig): the Uno firmware emulated in Python or the real image in simavr (firmware in the loop), on a physical plant with a truth of its own, behind a pseudo-terminal.</description>
  <maintainer email="batwing@example.com">batwing lab</maintainer>
  <license>Apache-2.0</license>

  <!-- the wire protocol and the firmware sources (share/batwing_driver/firmware) -->
  <exec_depend>batwing_common</exec_depend>
  <exec_depend>batwing_driver</exec_depend>
  <!-- the plant's wing load and motor model -->
  <exec_depend>batwing_sim</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- firmware in the loop (rig_backend simavr) builds with Debian's gcc-avr, avr-libc,
       arduino-core-avr, arduino-mk and libsimavr-dev (README, firmware/README.md) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
