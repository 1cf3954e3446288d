<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>formation_analysis</name>
  <version>0.1.0</version>
  <description>The analysis of recorded runs (bag -> arrays -> metrics -> figures, JSON and Markdown report) and ROS-free parameter sweeps on the batch simulator (Dask or a process pool, CSV + Parquet, phase diagram). Never imports rclpy.</description>
  <maintainer email="maintainers@formation-control.org">Formation control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>formation_bag</exec_depend>
  <exec_depend>formation_core</exec_depend>
  <exec_depend>formation_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-pyarrow</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
