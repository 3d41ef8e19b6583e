"""Every entry point reads a params file and ``--set`` values as ROS 2 Jazzy's parser does.

Issue 10, finding 1: a params file with ``value: 3e-1`` (a double to ROS: ``ros2 param get`` prints
``Double value is: 0.3``) was refused by ``ftquad_run`` and ``ftquad_headless`` as the string
'3e-1' (PyYAML's YAML 1.1), and ``--set sim.duration=1e6`` was the string '1e6'. These tests use
only the entry points (no new API), so they fail on the code before the fix for that reason.
"""

from __future__ import annotations

import _ros_support as rs
import pytest
import rclpy
from ftquad_control.scenario import CONFIG_DIR, Scenario, load_params_file
from ftquad_control.tools.cli_common import parse_overrides
from ftquad_control.tools.scenario_runner import effective_params_file
from rclpy.node import Node


@pytest.fixture
def ros():
    rs.fresh_context()
    yield
    rclpy.try_shutdown()


def _paper_with(tmp_path, *edits: tuple[str, str]) -> str:
    """config/paper.yaml with each (old, new) text replacement made."""
    text = (CONFIG_DIR / "paper.yaml").read_text()
    for old, new in edits:
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "paper_variant.yaml"
    path.write_text(text)
    return str(path)


def test_headless_reads_exponent_notation_as_ros_does(tmp_path):
    params = _paper_with(tmp_path, ("value: 0.3 ", "value: 3e-1 "))
    assert load_params_file(params)["speed.value"] == 0.3
    assert Scenario.from_file(params).speed.constant == 0.3


def test_set_reads_values_as_ros_does():
    assert parse_overrides(["sim.duration=1e6"]) == {"sim.duration": 1e6}
    assert isinstance(parse_overrides(["sim.duration=1e6"])["sim.duration"], float)
    assert parse_overrides(["controller.period=2e-3", "rotors.limited=off"]) == {
        "controller.period": 0.002, "rotors.limited": False}
    assert Scenario.from_file(CONFIG_DIR / "paper.yaml", parse_overrides(["sim.duration=1e6"])).duration == 1e6


def test_ftquad_run_hands_the_nodes_the_same_values(ros, tmp_path):
    """The runner's effective params file (what every node and the bag get) keeps 3e-1 a double and
    the string "y" a string (PyYAML wrote it back plain, which ROS reads as the bool true)."""
    params = _paper_with(tmp_path, ("value: 0.3 ", "value: 3e-1 "), ("name: paper", 'name: "y"'))
    run_file = effective_params_file(params, {"sim.duration": 10.0}, str(tmp_path))
    node = Node("plant_simulator", cli_args=["--ros-args", "--params-file", run_file],
                automatically_declare_parameters_from_overrides=True)
    try:
        got = {k: node.get_parameter(k).value
               for k in ("speed.value", "sim.duration", "sim.autostart", "path.type", "scenario.name")}
    finally:
        node.destroy_node()
    assert got["scenario.name"] == "y"
    assert got["speed.value"] == 0.3 and isinstance(got["speed.value"], float)
    assert got["sim.duration"] == 10.0 and isinstance(got["sim.duration"], float)
    assert got["sim.autostart"] is False and got["path.type"] == "paper_curve"
    assert load_params_file(run_file) == {**load_params_file(params), "sim.duration": 10.0, "sim.autostart": False}
