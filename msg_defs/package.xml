<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>maisac_msgs</name>
  <version>0.1.0</version>
  <description>Interfaces of the maisac_ros emulator (privacy-aware FD monostatic ISAC with movable
    antennas): transmitted pulses, antenna states, observations, delay-Doppler maps, detections,
    designs, link reports and per-CPI consumer status. Complex arrays travel as separate float64
    real/imaginary arrays plus a row-major shape.</description>
  <maintainer email="maintainers@maisac-ros.org">maisac_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>std_msgs</depend>
  <depend>builtin_interfaces</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
