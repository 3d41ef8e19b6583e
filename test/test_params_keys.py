"""Unknown keys are errors, with the closest known key suggested, in params files and in ``--set``.

Issue 10, finding 2: ``--set controller.perod=0.001`` ran the default period and said nothing, and
so did a misspelt key in a params file (the nodes only warned). Keys under a node's own section are
checked against that node's parameters; a node started with an unknown key under its name exits 2
with the same message the command-line tools print.
"""

from __future__ import annotations

import subprocess
import sys

import _ros_support as rs
import pytest
import rclpy
from ftquad_control.nodes.path_follower_node import PathFollowerNode
from ftquad_control.scenario import CONFIG_DIR, Scenario, ScenarioError, load_params_file
from ftquad_control.tools import headless_cli, scenario_runner, sweep_cli
from ftquad_control.tools.analyze_cli import _scenario_from_bag
from ftquad_control.tools.cli_common import parse_overrides
from ftquad_msgs_py.bag.writer import BagWriter
from ftquad_msgs_py.param_schema import RosParameterError

PAPER = CONFIG_DIR / "paper.yaml"
TYPO = "unknown parameter controller.perod (did you mean controller.period?)"


@pytest.fixture
def ros():
    rs.fresh_context()
    yield
    rclpy.try_shutdown()


def with_section(tmp_path, section: str, name: str = "params.yaml") -> str:
    """paper.yaml plus ``section`` (YAML text) appended."""
    path = tmp_path / name
    path.write_text(PAPER.read_text() + section)
    return str(path)


def test_set_typo_is_refused_with_the_closest_key():
    with pytest.raises(ScenarioError) as exc:
        parse_overrides(["controller.perod=0.001"])
    assert str(exc.value) == f"--set: {TYPO}"


@pytest.mark.parametrize("cli", [headless_cli.main, sweep_cli.main, scenario_runner.main])
def test_every_cli_exits_2_on_a_set_typo(cli, capsys):
    extra = ["--vehicles", "1"] if cli is sweep_cli.main else ["--no-figures"] if cli is headless_cli.main else []
    code = cli([str(PAPER), "--set", "sim.duration=0.01", "--set", "controller.perod=0.001", *extra])
    err = capsys.readouterr().err
    assert code == 2 and TYPO in err and len(err.strip().splitlines()) == 1, err


def test_params_file_typo_is_refused_with_line_and_closest_key(tmp_path):
    path = tmp_path / "typo.yaml"
    path.write_text(PAPER.read_text().replace("      period: 0.002", "      perod: 0.002"))
    with pytest.raises(ScenarioError, match=r"typo\.yaml', line \d+: " + TYPO.replace("(", r"\(").replace(")", r"\)")
                       .replace("?", r"\?")):
        Scenario.from_file(path)
    assert headless_cli.main([str(path), "--no-figures", "--set", "sim.duration=0.01"]) == 2


def test_node_exits_2_with_the_same_message(tmp_path):
    params = with_section(tmp_path, "path_follower:\n  ros__parameters:\n    controller:\n      perod: 0.001\n")
    with pytest.raises(ScenarioError, match=r"controller\.perod \(did you mean controller\.period\?\)"):
        load_params_file(params)
    proc = subprocess.run([sys.executable, "-m", "ftquad_control.nodes.path_follower_node", "--ros-args",
                           "--params-file", params], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert f"path_follower: invalid parameters: {TYPO}" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_node_in_process_refuses_unknown_keys_and_wrong_types(ros, tmp_path):
    typo = with_section(tmp_path, "path_follower:\n  ros__parameters:\n    controller.perod: 0.001\n")
    with pytest.raises(RosParameterError, match=r"^unknown parameter controller\.perod \(did you mean"):
        PathFollowerNode(cli_args=["--ros-args", "--params-file", typo])
    wrong = with_section(tmp_path, "path_follower:\n  ros__parameters:\n    fault.rotor: 2.0\n", "wrong.yaml")
    message = "fault.rotor: expected an integer (0..4), got the double 2.0 (write 2)"
    with pytest.raises(RosParameterError) as exc:
        PathFollowerNode(cli_args=["--ros-args", "--params-file", wrong])
    assert str(exc.value) == message
    with pytest.raises(ScenarioError, match=message.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")):
        load_params_file(wrong)


def test_sections_are_checked_against_their_node(tmp_path):
    ok = with_section(tmp_path, "bag_recorder:\n  ros__parameters:\n    output: bag\n    compression: lz4\n")
    assert load_params_file(ok) == load_params_file(PAPER)
    assert load_params_file(ok, node_name="bag_recorder")["compression"] == "lz4"
    cases = {
        "bag_recorder:\n  ros__parameters:\n    outptu: bag\n": "unknown parameter outptu (did you mean output?)",
        "bag_recorder:\n  ros__parameters:\n    vehicle.mass: 5.0\n":
            "unknown parameter vehicle.mass for bag_recorder (a parameter of plant_simulator",
        "path_follower:\n  ros__parameters:\n    output: bag\n":
            "unknown parameter output for path_follower (a parameter of bag_recorder",
        "path_folower:\n  ros__parameters:\n    sim.duration: 1.0\n":
            "section 'path_folower' configures no ftquad node (did you mean path_follower?)",
        "/**:\n  ros__parameters:\n    vehicle.mass: 1.0\n":
            "vehicle.mass is set twice in section /** (lines 13 and 84)",
        "/*:\n  ros__parameters:\n    vehicle.mas: 1.0\n": "unknown parameter vehicle.mas (did you mean vehicle.mass?)",
    }
    for i, (section, message) in enumerate(cases.items()):
        path = with_section(tmp_path, section, f"case{i}.yaml")
        with pytest.raises(ScenarioError) as exc:
            load_params_file(path)
        assert message in str(exc.value), (section, str(exc.value))


def test_node_sections_that_disagree_are_not_one_scenario(tmp_path):
    params = with_section(tmp_path, "plant_simulator:\n  ros__parameters:\n    vehicle.mass: 5.0\n")
    assert load_params_file(params, node_name="plant_simulator")["vehicle.mass"] == 5.0
    assert load_params_file(params, node_name="path_follower")["vehicle.mass"] == 4.493
    with pytest.raises(ScenarioError, match="vehicle.mass is 5.0 for plant_simulator but 4.493 for fault_manager"):
        load_params_file(params)


def test_analyzer_reads_the_stored_file_with_the_same_rules(tmp_path):
    def stored(text: str, name: str):
        bag = tmp_path / name
        with BagWriter(bag) as writer:
            writer.add_attachment("run.yaml", text.encode(), "application/yaml")
        return _scenario_from_bag(bag, {})

    scenario, source = stored(PAPER.read_text().replace("value: 0.3 ", "value: 3e-1 "), "good")
    assert source == "bag attachment run.yaml" and scenario.speed.constant == 0.3
    scenario, reason = stored(PAPER.read_text().replace("      period: 0.002", "      perod: 0.002"), "typo")
    assert scenario is None and TYPO in reason


def test_known_keys_of_the_recorder_are_what_it_declares(ros, tmp_path):
    from ftquad_msgs_py.bag.recorder_node import BagRecorder
    from ftquad_msgs_py.param_schema import node_parameter_names
    from rclpy.parameter import Parameter

    node = BagRecorder(parameter_overrides=[Parameter("output", value=str(tmp_path / "bag"))])
    try:
        declared = set(node._parameters)
    finally:
        node.destroy_node()
    assert declared == set(node_parameter_names("bag_recorder"))
