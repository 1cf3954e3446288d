<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>formation_coordinator</name>
  <version>0.1.0</version>
  <description>Leader, monitor, recorder and visualisation nodes, the scenario runner and replay, and the formation command line (the analysis and the sweeps it runs are formation_analysis').</description>
  <maintainer email="maintainers@formation-control.org">Formation control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>formation_analysis</exec_depend>
  <exec_depend>formation_core</exec_depend>
  <exec_depend>formation_bag</exec_depend>
  <exec_depend>formation_ros</exec_depend>
  <exec_depend>formation_msgs</exec_depend>
  <exec_depend>robot_agent</exec_depend>
  <exec_depend>range_sensor_sim</exec_depend>
  <exec_depend>physics_world</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-foxglove-sdk</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
