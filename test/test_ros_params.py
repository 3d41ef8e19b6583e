"""ROS parameters: declared with descriptors, params files accepted, bad values rejected with reasons."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Mapping

import _ros_support as rs
import pytest
import rclpy
from ftquad_control.nodes.path_follower_node import PathFollowerNode
from ftquad_control.scenario import CONFIG_DIR, Scenario, load_params_file, validate
from ftquad_msgs_py.param_schema import PARAM_BY_KEY, PARAMS, RosParameterError
from ftquad_sim.nodes.fault_manager_node import FaultManagerNode
from ftquad_sim.nodes.plant_simulator_node import PlantSimulatorNode
from rclpy.exceptions import ParameterUninitializedException
from rclpy.parameter import Parameter

NODES = {"plant_simulator": PlantSimulatorNode, "fault_manager": FaultManagerNode, "path_follower": PathFollowerNode}


@pytest.fixture
def ros():
    rs.fresh_context()
    yield
    rclpy.try_shutdown()


class Recording(Mapping):
    """A params mapping that records every key the core asks for."""

    def __init__(self, data):
        self.data = dict(data)
        self.asked: set[str] = set()

    def __getitem__(self, key):
        self.asked.add(key)
        return self.data[key]

    def __contains__(self, key):
        self.asked.add(key)
        return key in self.data

    def get(self, key, default=None):
        self.asked.add(key)
        return self.data.get(key, default)

    def __iter__(self):
        return iter(self.data)

    def __len__(self):
        return len(self.data)


PATH_CASES = [
    {"path.type": "paper_curve"},
    {"path.type": "line"},
    {"path.type": "circle"},
    {"path.type": "helix"},
    {"path.type": "expression", "path.sigma": ["cos(lam)", "sin(lam)", "0"], "path.closed": True,
     "path.period": 6.283185307179586,
     "path.s": ["y1**2 + y2**2 - 1", "y3"], "path.reference_axis": [0.0, 0.0, 1.0]},
    {"speed.profile": "expression", "speed.expression": "0.3"},
]


@pytest.mark.parametrize("case", PATH_CASES, ids=lambda c: c.get("path.type", c.get("speed.profile")))
def test_every_key_the_core_reads_is_declared(case):
    rec = Recording(case)
    Scenario.from_params(rec)
    from ftquad_sim.diagnosis import DiagnoserParams

    DiagnoserParams.from_params(rec)
    undeclared = sorted(k for k in rec.asked if k not in PARAM_BY_KEY)
    assert undeclared == []


def test_every_config_file_uses_only_declared_keys_and_validates():
    files = sorted(CONFIG_DIR.glob("*.yaml"))
    assert files
    for path in files:
        flat = load_params_file(path)
        unknown = sorted(k for k in flat if k not in PARAM_BY_KEY)
        assert unknown == [], f"{path.name}: {unknown}"
        validate(flat, name=path.stem)


def test_descriptors_have_descriptions_and_types():
    for spec in PARAMS:
        assert spec.description and spec.kind in ("double", "integer", "bool", "string", "double_array",
                                                    "string_array")


@pytest.mark.parametrize("name", sorted(NODES))
def test_each_node_accepts_the_paper_params_file(ros, name):
    node = NODES[name](cli_args=rs.node_args(str(CONFIG_DIR / "paper.yaml")), start_parameter_services=False)
    try:
        assert node.get_parameter("vehicle.mass").value == 4.493
        assert node.describe_parameter("vehicle.mass").description.startswith("m, kg")
        assert node.get_parameter("controller.transversal_poles").value == [-2.0, -2.5, -3.0, -3.5]
        with pytest.raises(ParameterUninitializedException):  # not set: the core's default applies
            node.get_parameter("path.radius")
        assert node.describe_parameter("path.radius").type == Parameter.Type.DOUBLE.value
        assert node.params.scenario.name == "paper"
    finally:
        node.destroy_node()


@pytest.mark.parametrize(("override", "message"), [
    ({"vehicle.mass": -1.0}, r"vehicle.mass: -1.0 is out of range \[0.0, inf\]"),
    ({"vehicle.inertia_z": 1.0}, "triangle inequality"),
    ({"path.type": "spiral"}, "path.type: unknown path type 'spiral'"),
    ({"fault.rotor": 7}, r"fault.rotor: 7 is out of range \[0, 4\]"),
    ({"controller.period": 0.0015}, "controller.period: must be a whole multiple"),
    ({"controller.law": "bold"}, "controller.law: unknown law 'bold'"),
    ({"diagnoser.announce": "psychic"}, "diagnoser.announce: unknown mode 'psychic'"),
    ({"diagnoser.window": 0}, r"diagnoser.window: 0 is out of range \[1, 100000\]"),
    ({"sim.real_time_factor": 0.0}, "sim.real_time_factor"),
    ({"vehicle.mass": "heavy"}, "vehicle.mass: expected a double"),
    ({"initial.position": [0.0, 1.0]}, "initial.position: expected a list of 3 finite numbers"),
    ({"fault.recovery_time": -0.5}, None),  # negative: never (accepted)
], ids=lambda v: next(iter(v)) if isinstance(v, dict) else None)
def test_bad_parameters_are_rejected_at_startup_with_the_reason(ros, tmp_path, override, message):
    params = rs.write_params(tmp_path, {"fault.time": 1.0, **override})
    # Each node validates the values it reads: the path and speed keys are the follower's (the
    # simulated world knows no path); every node still refuses unknown keys, wrong types and ranges.
    node = PathFollowerNode if next(iter(override)).startswith(("path.", "speed.")) else PlantSimulatorNode
    if message is None:
        node(cli_args=["--ros-args", "--params-file", params]).destroy_node()
        return
    with pytest.raises(RosParameterError, match=message):
        node(cli_args=["--ros-args", "--params-file", params])


def test_command_line_overrides_are_validated_too(ros, tmp_path):
    with pytest.raises(RosParameterError, match=r"sim.step: 0.5 is out of range \[0.0, 0.1\]"):
        PathFollowerNode(cli_args=["--ros-args", "--params-file", rs.write_params(tmp_path), "-p", "sim.step:=0.5"])


def test_an_integer_for_a_double_is_that_double(ros, tmp_path):
    params = rs.write_params(tmp_path, {"vehicle.mass": 4, "initial.position": [0, 1, 0]})
    node = PathFollowerNode(cli_args=["--ros-args", "--params-file", params])
    try:
        assert node.params.scenario.vehicle.mass == 4.0
        assert node.get_parameter("initial.position").value == [0.0, 1.0, 0.0]
    finally:
        node.destroy_node()


def test_inconsistent_recovery_time_is_rejected(ros, tmp_path):
    params = rs.write_params(tmp_path, {"fault.time": 2.0, "fault.recovery_time": 1.0})
    with pytest.raises(RosParameterError, match=r"fault.recovery_time: must be < 0 \(never\) or > fault.time"):
        FaultManagerNode(cli_args=["--ros-args", "--params-file", params])


def test_unknown_keys_are_refused(ros, tmp_path):
    params = rs.write_params(tmp_path, {"vehicle.mas": 4.0})
    with pytest.raises(RosParameterError, match=r"unknown parameter vehicle\.mas \(did you mean vehicle\.mass\?\)"):
        FaultManagerNode(cli_args=["--ros-args", "--params-file", params])


def test_runtime_changes_are_validated_with_reasons(ros, tmp_path):
    node = FaultManagerNode(cli_args=["--ros-args", "--params-file", rs.write_params(tmp_path)])
    try:
        (r,) = node.set_parameters([Parameter("vehicle.mass", value=3.0)])
        assert not r.successful and "read at startup only by fault_manager" in r.reason
        (r,) = node.set_parameters([Parameter("fault.rotor", value=9)])
        assert not r.successful and "fault.rotor" in r.reason and "4" in r.reason
        (r,) = node.set_parameters([Parameter("diagnoser.announce", value="telepathy")])
        assert not r.successful and "diagnoser.announce: unknown mode 'telepathy'" in r.reason
        r = node.set_parameters_atomically([Parameter("fault.time", value=5.0),
                                            Parameter("fault.recovery_time", value=4.0)])
        assert not r.successful and "fault.recovery_time" in r.reason
        assert node.params.scenario.fault.time == 0.0  # nothing applied
        r = node.set_parameters_atomically([Parameter("fault.rotor", value=3), Parameter("fault.time", value=0.5)])
        assert r.successful and node.schedule.rotor == 3 and node.schedule.time == 0.5
    finally:
        node.destroy_node()


def test_a_node_with_bad_parameters_exits_with_status_2_naming_it(tmp_path):
    params = rs.write_params(tmp_path)
    proc = subprocess.run(
        [sys.executable, "-m", "ftquad_sim.nodes.plant_simulator_node", "--ros-args", "--params-file", params,
         "-p", "sim.step:=0.5"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "plant_simulator: invalid parameters: sim.step" in proc.stderr
