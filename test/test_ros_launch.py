"""``ros2 launch ftquad_control ftquad.launch.py`` with the real ROS 2 command line (../shared/ros2cli).

Builds (cached) the harness's ros2cli + launch venv, colcon-builds this checkout into it as a ROS
user would, launches the three nodes (and the recorder) on a 1 s scenario and checks that the run
completes, launch exits 0 when the plant ends it, and the bag holds the run. Skipped where
../shared/ros2cli is absent (a user's clone).
"""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
HARNESS = ROOT.parent / "shared" / "ros2cli" / "ros2cli_env.sh"

pytestmark = pytest.mark.skipif(not HARNESS.exists(), reason="../shared/ros2cli (the ros2 CLI harness) is absent")


@pytest.fixture(scope="module")
def env_file():
    env = dict(os.environ, ROS2CLI_PIP_EXTRA=f"-r {ROOT / 'requirements.txt'}")
    proc = subprocess.run(["bash", str(HARNESS), "--print-env-file", str(ROOT)], env=env, capture_output=True,
                          text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout.strip().splitlines()[-1]


def test_ros2_launch_runs_the_system_to_its_end_and_records_it(env_file, tmp_path):
    text = (ROOT / "config" / "paper.yaml").read_text()
    params = yaml.safe_load(text)
    body = params["/**"]["ros__parameters"]
    body["sim"]["duration"] = 1.0
    body["sim"]["engine"] = "numpy"  # no numba compile in the fresh prefix
    short = tmp_path / "short.yaml"
    short.write_text(yaml.safe_dump(params))
    bag = tmp_path / "bag"
    domain = str(int(os.environ.get("ROS_DOMAIN_ID", "42")) % 100 + 1)
    script = (f"source {env_file} && export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID={domain} "
              f"ROS_LOG_DIR={tmp_path / 'log'} && exec ros2 launch ftquad_control ftquad.launch.py "
              f"params_file:={short} record:={bag}")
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
    for node in ("plant_simulator", "fault_manager", "path_follower", "bag_recorder"):
        assert f"[{node}-" in out, (node, out[-3000:])
    assert (bag / "metadata.yaml").is_file(), out[-3000:]
    assert any(bag.glob("*.mcap"))
