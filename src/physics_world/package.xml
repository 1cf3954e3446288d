<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>physics_world</name>
  <version>0.1.0</version>
  <description>The physics world: the robots' bodies in one MuJoCo world, cmd_vel (Twist) in, odom (Odometry) out.</description>
  <maintainer email="maintainers@formation-control.org">Formation control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>formation_core</exec_depend>
  <exec_depend>formation_ros</exec_depend>
  <exec_depend>formation_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-mujoco</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
