"""The ROS nodes and the plant section: the plant simulator flies ``plant.*``, the path follower and the
fault manager's diagnoser keep the controller's model."""

from __future__ import annotations

import _ros_support as rs
import pytest
import rclpy
from ftquad_control.nodes.path_follower_node import PathFollowerNode
from ftquad_msgs_py.param_schema import RosParameterError
from ftquad_sim.nodes.fault_manager_node import FaultManagerNode
from ftquad_sim.nodes.plant_simulator_node import PlantSimulatorNode


@pytest.fixture
def ros():
    rs.fresh_context()
    yield
    rclpy.try_shutdown()


def test_the_plant_node_flies_the_plant_section_and_the_others_ignore_it(ros, tmp_path):
    params = rs.write_params(tmp_path, {"plant.vehicle.mass": 5.0, "plant.rotors.time_constant": 0.02})
    nodes = [cls(cli_args=rs.node_args(params), start_parameter_services=False)
             for cls in (PlantSimulatorNode, PathFollowerNode, FaultManagerNode)]
    plant_node, follower_node, fault_node = nodes
    try:
        assert plant_node.plant.vehicle.mass == 5.0 and plant_node.plant.rotors.time_constant == 0.02
        assert plant_node.plant.rotor_thrust[0, 0] == pytest.approx(5.0 * 9.8 / 4, rel=1e-15)
        assert follower_node.follower.vehicle.mass == 4.493 and follower_node.follower.rotors.time_constant == 0.0
        assert fault_node.diagnoser.vehicle.mass == 4.493
    finally:
        for node in nodes:
            node.destroy_node()


def test_a_bad_plant_value_stops_the_node_naming_it(ros, tmp_path):
    params = rs.write_params(tmp_path, {"plant.vehicle.mass": -2.0})
    with pytest.raises(RosParameterError, match=r"plant\.vehicle\.mass: -2\.0 is out of range \[0\.0, inf\] \(> 0\)"):
        PlantSimulatorNode(cli_args=rs.node_args(params), start_parameter_services=False)
