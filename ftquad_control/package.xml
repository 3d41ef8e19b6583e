<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ftquad_control</name>
  <version>0.1.0</version>
  <description>ftquad controller: path geometry, the nominal and three-rotor path-following laws, the path follower and its compiled kernels, the path_follower node, the launch file, scenario runner, sweeps and analysis tools.</description>
  <maintainer email="ftquad@example.com">ftquad developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ftquad_sim</exec_depend>
  <exec_depend>ftquad_msgs_py</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-sympy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <!-- Optional, PyPI only (pinned in requirements.txt): numba for the compiled engine (without it
       the numpy engine runs), distributed (Dask) for the sweeps on a Dask cluster. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
