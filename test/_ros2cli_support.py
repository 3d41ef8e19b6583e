"""The real ROS 2 command line for the tests: ../shared/ros2cli's harness, built once per session.

The harness builds (cached) a venv with the Jazzy wheels, ros2cli, launch and colcon, and
colcon-builds this checkout into a fresh prefix as a ROS user would. Tests using it skip where
../shared/ros2cli is absent (a user's clone). Every command runs in bash with the harness's env
file sourced, DDS on loopback and a domain of its own.
"""

from __future__ import annotations

import functools
import os
import signal
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HARNESS = ROOT.parent / "shared" / "ros2cli" / "ros2cli_env.sh"

#: Mark for tests (or modules) that need the harness.
needs_ros2cli = pytest.mark.skipif(not HARNESS.exists(), reason="../shared/ros2cli (the ros2 CLI harness) is absent")


@functools.lru_cache(maxsize=1)
def env_file() -> str:
    """Path of the env file to ``source``: the ros2 CLI and this checkout's colcon install (built once)."""
    env = dict(os.environ, ROS2CLI_PIP_EXTRA=f"-r {ROOT / 'requirements.txt'}")
    proc = subprocess.run(["bash", str(HARNESS), "--print-env-file", str(ROOT)], env=env, capture_output=True,
                          text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout.strip().splitlines()[-1]


def domain(offset: int = 1) -> str:
    """A ROS domain next to this test run's own (each module that runs a system takes its own offset)."""
    return str((int(os.environ.get("ROS_DOMAIN_ID", "42")) + offset) % 100 + 1)


def script(command: str, ros_domain: str, log_dir: Path) -> str:
    """``command`` as a bash script with the harness environment, loopback DDS and ``ros_domain``."""
    return (f"source {env_file()} && export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID={ros_domain} "
            f"ROS_LOG_DIR={log_dir} && {command}")


def run(command: str, ros_domain: str, log_dir: Path, timeout: float = 60.0) -> subprocess.CompletedProcess:
    """Run a ros2 command to its end; stdout and stderr as text."""
    return subprocess.run(["bash", "-c", script(command, ros_domain, log_dir)], capture_output=True, text=True,
                          timeout=timeout, start_new_session=True)


def start(command: str, ros_domain: str, log_dir: Path, cwd: Path, output: Path) -> subprocess.Popen:
    """Start a long-running ros2 command in its own process group, output to the file ``output``."""
    with open(output, "w") as out:
        return subprocess.Popen(["bash", "-c", script("exec " + command, ros_domain, log_dir)], cwd=cwd,
                                stdout=out, stderr=subprocess.STDOUT, start_new_session=True)


def stop(proc: subprocess.Popen, timeout: float = 20.0) -> int:
    """SIGINT to the process group (as Ctrl-C), SIGKILL if it does not end; the exit status."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=timeout)
    return proc.returncode
