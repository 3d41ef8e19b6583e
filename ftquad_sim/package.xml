<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ftquad_sim</name>
  <version>0.1.0</version>
  <description>ftquad simulated world: quadrotor rigid-body dynamics, rotors, plant, fault injection and the residual diagnoser; the plant_simulator and fault_manager nodes.</description>
  <maintainer email="ftquad@example.com">ftquad developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ftquad_msgs_py</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- Optional: numba (PyPI, pinned in requirements.txt) for the compiled plant and diagnoser
       (sim.engine: compiled); without it the numpy engine runs. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
