"""Process faults in a multi-process run: a controller killed and started again, a plant killed.

The runner's ``supervisor`` hook (``ftquad_control.tools.scenario_runner.ProcessControl``) signals the
node processes at a chosen sim time, as an operator's ``kill`` would.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
from ftquad_control.headless import simulate
from ftquad_control.scenario import CONFIG_DIR, load_params_file, validate
from ftquad_control.tools.scenario_runner import run_scenario
from ftquad_msgs_py.bag.loader import load_bag

MIDFLIGHT = str(CONFIG_DIR / "midflight_fault.yaml")
#: M2 fails at 0.1 s and is announced 10 ms later; the controller is killed well after the switch.
FAULT = {"fault.time": 0.1, "fault.detection_delay": 0.01}
KILL_AT = 0.3  # s of sim time
PERIOD_NS = 2_000_000


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far, s (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _stamps_ns(topic) -> np.ndarray:
    return np.rint(topic.time * 1e9).astype(np.int64)


def test_a_killed_controller_restarts_in_the_three_rotor_mode_and_the_run_and_the_bag_carry_on(tmp_path):
    bag = tmp_path / "bag"
    state = {"killed": False, "stopped_at": None}

    def supervisor(control):
        # Kill between two ticks: freeze the follower (SIGSTOP), let what it sent arrive, and kill
        # it only if it stopped with every output (status, command, wrench) of its last tick sent;
        # else let it go on and try again. A tick half answered by a SIGKILLed writer would lose
        # its other outputs (seen in fresh-clone CI runs: 1 of 751 commands, then 1 of 751 wrenches
        # missing, when the kill only waited for the runner to have the newest tick's command).
        if state["killed"] or control.sim_time < KILL_AT:
            return
        follower = control.process("path_follower")
        if state["stopped_at"] is None:
            follower.send_signal(signal.SIGSTOP)
            state["stopped_at"] = time.monotonic()
        elif time.monotonic() - state["stopped_at"] > 0.2:  # what it sent has arrived by now
            if control.controller_time == control.controller_newest:
                state["killed"] = True
                control.send_signal("path_follower", signal.SIGKILL, restart_after=0.5)
            else:
                follower.send_signal(signal.SIGCONT)
                state["stopped_at"] = None

    # A loaded machine takes seconds to start a Python node: the plant waits up to a minute.
    overrides = {"sim.duration": 1.5, "lockstep.timeout": 60.0, **FAULT}
    run = run_scenario(MIDFLIGHT, overrides, log_dir=str(tmp_path / "logs"), record=str(bag), supervisor=supervisor)
    assert run.ok, run.problems
    assert run.exit_status == "completed"
    assert [e.split(": ", 1)[1].split(" (")[0] for e in run.events] == ["SIGKILL path_follower",
                                                                      "restarted path_follower"]
    log = (tmp_path / "logs" / "path_follower.log").read_text()
    assert "restarted by the runner" in log
    # The new process switched at its first step, from the diagnosis alone: every tick after the
    # announcement, before and after the restart, was flown by the M2 law.
    result = run.result
    announced = result.time >= 0.11 - 1e-9
    assert np.all(result.mode[announced, 0] == 2)
    # The new process takes M2 from the latched fault status before its first step ("resuming"), or,
    # if that arrives after the resent tick's diagnosis, from the diagnosis ("switching").
    first, restarted = log.split("restarted by the runner")
    assert first.count("switching to the three-rotor law for failed M2") == 1
    assert ("resuming with the three-rotor law for failed M2" in restarted
            or "switching to the three-rotor law for failed M2" in restarted)
    # Every tick has its command (the plant waited for the new controller), and the vehicle goes
    # on converging to the path (it starts 2.4 m away). The new controller starts its thrust
    # compensator afresh (τf = m·g, τ̇f = 0), which costs a little: measured 1.40 m at 1.44 s
    # against 1.09 m at 1.5 s without the restart.
    assert np.all(np.isfinite(result.rotor_command))
    killed = int(round(KILL_AT / 0.002))
    assert result.distance[-1, 0] < result.distance[killed, 0] - 0.5
    reference = simulate(validate({**load_params_file(MIDFLIGHT), **overrides}).scenario)
    assert abs(result.distance[-1, 0] - reference.distance[-1, 0]) < 0.5
    # The recorder carried on: every tick of the truth and of the commands is in the bag.
    data = load_bag(bag, topics=["/ftquad/ground_truth/odom", "/ftquad/rotor_cmd"])
    ticks = np.arange(len(result.time)) * PERIOD_NS
    truth_stamps = np.unique(_stamps_ns(data["/ftquad/ground_truth/odom"]))
    assert np.array_equal(truth_stamps, ticks)
    assert set(ticks[:-1].tolist()) <= set(_stamps_ns(data["/ftquad/rotor_cmd"]).tolist())


def test_a_killed_plant_is_reported_by_every_other_node_and_nobody_spins(tmp_path):
    cpu: dict[str, float] = {}
    state = {"killed_at": None}

    def supervisor(control):
        if state["killed_at"] is None and control.sim_time >= KILL_AT:
            state["killed_at"] = time.monotonic()
            control.send_signal("plant_simulator", signal.SIGKILL, report_after=3.0)
            return
        if state["killed_at"] is None:
            return
        waited = time.monotonic() - state["killed_at"]
        for name in ("path_follower", "fault_manager"):
            pid = control.process(name).pid
            if waited >= 1.0 and f"{name} start" not in cpu:
                cpu[f"{name} start"] = _cpu_seconds(pid)
            if waited >= 2.5 and f"{name} end" not in cpu:
                cpu[f"{name} end"] = _cpu_seconds(pid)

    run = run_scenario(MIDFLIGHT, {"sim.duration": 2.0, **FAULT}, log_dir=str(tmp_path / "logs"),
                       supervisor=supervisor)
    assert not run.ok
    assert any("plant_simulator exited with status -9 before the run ended" in p for p in run.problems)
    # The survivors said what happened, and were stopped cleanly by the runner afterwards.
    logs = tmp_path / "logs"
    assert "stale odometry" in (logs / "path_follower.log").read_text()
    assert "the plant is silent" in (logs / "fault_manager.log").read_text()
    assert not any(p.startswith(("path_follower exited", "fault_manager exited")) for p in run.problems)
    # Idle while they waited: 1.5 s of wall time cost each a small fraction of a core (timers at 10 Hz).
    for name in ("path_follower", "fault_manager"):
        used = cpu[f"{name} end"] - cpu[f"{name} start"]
        assert used < 0.3, f"{name} used {used:.2f} s of CPU in 1.5 s with the plant dead"


def test_nodes_stopped_by_sigint_and_sigterm_mid_run_exit_cleanly(tmp_path):
    """Both signals arrive while messages are flowing: the stop must not surface as a traceback
    from inside rclpy (a KeyboardInterrupt raised in message conversion did, about once in 20)."""
    signals = {"fault_manager": signal.SIGINT, "path_follower": signal.SIGTERM}
    stopped: dict[str, subprocess.Popen] = {}

    def supervisor(control):
        if not stopped and control.sim_time >= KILL_AT:
            for name, sig in signals.items():
                stopped[name] = control.process(name)
                control.send_signal(name, sig, report_after=3.0)

    run = run_scenario(MIDFLIGHT, {"sim.duration": 2.0, **FAULT}, log_dir=str(tmp_path / "logs"),
                       supervisor=supervisor)
    assert not run.ok  # the run cannot go on without them
    for name, proc in stopped.items():
        assert proc.wait(timeout=1.0) == 0, name
        log = (tmp_path / "logs" / f"{name}.log").read_text()
        assert "Traceback" not in log, log
