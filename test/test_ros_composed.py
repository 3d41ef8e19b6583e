"""``ftquad_nodes``: the fault manager and the path follower in one process (issue 13).

The runner started with the composed processes (plant; fault manager + follower) flies a lockstep
mid-flight fault bit for bit as the headless runner does, and the executable validates its
parameters like the single-node ones (exit status 2)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import _ros_support as rs  # noqa: F401 - loopback DDS, a domain of its own
from ftquad_control.scenario import CONFIG_DIR
from ftquad_control.tools import scenario_runner
from ftquad_control.tools.scenario_runner import run_scenario

COMPOSED = (("plant_simulator", "ftquad_sim.nodes.plant_simulator_node"),
            ("ftquad_nodes", "ftquad_control.nodes.composed"))


def test_a_lockstep_run_with_the_composed_nodes_is_the_headless_run(tmp_path, monkeypatch):
    monkeypatch.setattr(scenario_runner, "NODE_MODULES", COMPOSED)
    run = run_scenario(str(CONFIG_DIR / "midflight_fault.yaml"), {"sim.duration": 0.6, "fault.time": 0.3},
                       compare_headless=True, log_dir=str(tmp_path / "logs"))
    assert run.ok, run.problems
    assert run.metrics["ros_max_position_difference_m"] <= 1e-12
    assert run.metrics["ros_runner"] == "multi-process"
    logs = {p.name: p.read_text() for p in (tmp_path / "logs").iterdir()}
    assert set(logs) == {"plant_simulator.log", "ftquad_nodes.log"}
    assert "switching to the three-rotor law for failed M2 at t = 0.35 s" in logs["ftquad_nodes.log"]


def test_the_composed_executable_refuses_invalid_parameters(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "ftquad_control.nodes.composed", "--ros-args",
                           "-p", "sim.duration:=-1.0"], capture_output=True, text=True, timeout=120,
                          cwd=Path(tmp_path))
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "ftquad_nodes: invalid parameters" in proc.stderr and "sim.duration" in proc.stderr
