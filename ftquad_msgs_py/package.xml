<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ftquad_msgs_py</name>
  <version>0.1.0</version>
  <description>ftquad contract shared by every node: topic names, message types, QoS profiles, frames and converters; the parameter schema and the params-file reader; MCAP bags (writer, reader, loader, bag_recorder and bag_player nodes).</description>
  <maintainer email="ftquad@example.com">ftquad developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-lz4</exec_depend>
  <!-- The bag tools also need the PyPI packages mcap and mcap-ros2-support. rosdep has no
       reliable key for them, so they are listed only in setup.py install_requires and
       requirements.txt: install them with pip (pip install mcap mcap-ros2-support). -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
