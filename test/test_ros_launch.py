"""``ros2 launch ftquad_control ftquad.launch.py`` with the real ROS 2 command line (../shared/ros2cli).

Builds (cached) the harness's ros2cli + launch venv, colcon-builds this checkout into it as a ROS
user would, launches the three nodes, the markers node and the recorder on a 1 s scenario and checks that the
run completes, launch exits 0 when the plant ends it, and the bag holds the run. Skipped where
../shared/ros2cli is absent (a user's clone).
"""

from __future__ import annotations

import os
import signal
import subprocess

import _ros2cli_support as cli
import pytest
import yaml

ROOT = cli.ROOT

pytestmark = cli.needs_ros2cli


@pytest.fixture(scope="module")
def env_file():
    return cli.env_file()



def _launch_to_the_end(launch_args: str, domain: int, tmp_path) -> str:
    """``ros2 launch ftquad_control ftquad.launch.py <launch_args>`` until the run ends: its output,
    after checking it exited 0 with the run completed (SIGINT and a failure if it hangs)."""
    script = cli.script(f"exec ros2 launch ftquad_control ftquad.launch.py {launch_args}", domain, tmp_path / "log")
    proc = subprocess.Popen(["bash", "-c", script], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=240)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
        pytest.fail("ros2 launch did not end with the run:\n" + out[-4000:])
    assert proc.returncode == 0, out[-4000:]
    assert "run ended (completed)" in out, out[-4000:]
    return out

def test_ros2_launch_runs_the_system_to_its_end_and_records_it(env_file, tmp_path):
    text = (ROOT / "config" / "paper.yaml").read_text()
    params = yaml.safe_load(text)
    body = params["/**"]["ros__parameters"]
    body["sim"]["duration"] = 1.0
    body["sim"]["engine"] = "numpy"  # no numba compile in the fresh prefix
    short = tmp_path / "short.yaml"
    short.write_text(yaml.safe_dump(params))
    bag = tmp_path / "bag"
    out = _launch_to_the_end(f"params_file:={short} record:={bag}", cli.domain(0), tmp_path)
    for node in ("plant_simulator", "fault_manager", "path_follower", "bag_recorder", "markers"):
        assert f"[{node}-" in out, (node, out[-3000:])
    assert (bag / "metadata.yaml").is_file(), out[-3000:]
    assert any(bag.glob("*.mcap"))
    # the markers node runs by default (markers:=true) and ends cleanly with the others
    assert "[ERROR] [markers-" not in out, out[-3000:]


def test_ros2_launch_composed_runs_fault_manager_and_follower_in_one_process(env_file, tmp_path):
    """composed:=true: the fault manager and the follower as one ftquad_nodes process; same run end."""
    params = yaml.safe_load((ROOT / "config" / "midflight_fault.yaml").read_text())
    body = params["/**"]["ros__parameters"]
    body["sim"]["duration"] = 0.5
    body["sim"]["engine"] = "numpy"  # no numba compile in the fresh prefix
    body["fault"]["time"] = 0.1  # the switch happens inside the composed process
    short = tmp_path / "short.yaml"
    short.write_text(yaml.safe_dump(params))
    out = _launch_to_the_end(f"params_file:={short} composed:=true markers:=false", cli.domain(1), tmp_path)
    assert "[ftquad_nodes-" in out and "[fault_manager-" not in out and "[path_follower-" not in out, out[-3000:]
    assert "[path_follower]: switching to the three-rotor law for failed M2" in out, out[-3000:]
    assert "[ERROR]" not in out, out[-3000:]
