<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>formation_bag</name>
  <version>0.1.0</version>
  <description>rosbag2 (metadata v9, MCAP) bags without ROS: the writer (crash-safe flushes, split and continued bags), the reader (types from the bag's own definitions), the damaged-MCAP walker, metadata, inspection and repair, and message definitions from the ament index. Imports mcap, rosbags and yaml; never rclpy.</description>
  <maintainer email="maintainers@formation-control.org">Formation control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-mcap</exec_depend>
  <exec_depend>python3-rosbags</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
