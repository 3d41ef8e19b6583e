<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ftquad_sim</name>
  <version>0.1.0</version>
  <description>ftquad plant: quadrotor rigid-body dynamics and rotors; plant simulator, fault manager and MCAP bag recorder/player nodes.</description>
  <maintainer email="ftquad@example.com">ftquad developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ftquad_msgs_py</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- The bag tools also need the PyPI packages mcap and mcap-ros2-support. rosdep has no
       reliable key for them, so they are listed only in setup.py install_requires and
       requirements.txt: install them with pip (pip install mcap mcap-ros2-support). -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
