"""Quiet normal runs: a healthy run logs no WARN or ERROR line except the scenario's own events.

Issue 10, finding 4: three nodes started with ``ros2 run`` on config/paper.yaml logged
``[WARN] ... ignoring a /ftquad/sim_status message: stamped 1.022 s, before the last state answered
(1.024 s)`` every few seconds. The plant's periodic "running" status and the next state travel on
different topics; when both wait in one executor spin of the follower, the state is taken first.
A stale "running" status is nothing to act on, so it is dropped silently (a stale "ended" is still
an anomaly and still warned about: test_hardening_status_topics.py).

Every shipped scenario (config/*.yaml) is run fault-free and faulted (its own fault, moved into
the short run), in process; as three node processes, by default diagnosed_fault.yaml faulted (a
fault-free stretch, then noise, the residual diagnoser's announcement and the switch), and every
scenario both ways with ``FTQUAD_QUIET_ALL=1`` (each multi-process run costs ~7 s: all ten would add
over a minute to ``make test``; the race behind the reported warning is reproduced deterministically
below). The only WARN lines allowed are the events: injection, announcement
(injected or diagnosed), switch of law, recovery.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import _ros_support as rs
import pytest
import rclpy
from ftquad_control.nodes.path_follower_node import PathFollowerNode
from ftquad_control.scenario import CONFIG_DIR, load_params_file
from ftquad_control.tools.scenario_runner import run_scenario

from ftquad_msgs_py import TOPICS, SimStatusRecord
from ftquad_msgs_py import converters as cv

SCENARIOS = sorted(p.name for p in CONFIG_DIR.glob("*.yaml"))
MULTI_PROCESS = ([(name, faulted) for name in SCENARIOS for faulted in (False, True)]
                 if os.environ.get("FTQUAD_QUIET_ALL") else [("diagnosed_fault.yaml", True)])
#: Sim time of each run, s, and when a scenario's fault is injected at the latest.
DURATION = 0.2
FAULT_AT = 0.1
#: WARN lines that report the scenario's own events (fault_manager_node, path_follower_node).
EVENTS = re.compile(r"\]: (injecting \(|recovery: |announcing M\d |switching to the "
                    r"|resuming with the three-rotor law)")
LEVEL = re.compile(r"\[(WARN|ERROR|FATAL)\]")
NS = 2_000_000  # the shipped scenarios' control period, ns


def noisy(text: str) -> list[str]:
    """The WARN/ERROR lines (and tracebacks) of ``text`` that are not scenario events."""
    return [line for line in text.splitlines()
            if (LEVEL.search(line) and not EVENTS.search(line)) or line.startswith("Traceback")]


def overrides(name: str, faulted: bool) -> dict:
    base = {"sim.duration": DURATION}
    if not faulted:
        return {**base, "fault.rotor": 0}
    own = load_params_file(CONFIG_DIR / name)
    assert own.get("fault.rotor", 0) != 0, f"{name} has no fault of its own"
    return {**base, "fault.time": min(own.get("fault.time", 0.0), FAULT_AT)}


@pytest.mark.parametrize("faulted", [False, True], ids=["fault_free", "faulted"])
@pytest.mark.parametrize("name", SCENARIOS)
def test_in_process_run_is_quiet(name, faulted, capfd):
    run = run_scenario(str(CONFIG_DIR / name), overrides(name, faulted), in_process=True)
    out, err = capfd.readouterr()
    assert run.ok and run.exit_status == "completed", run.problems
    assert (run.fault_status.injected_rotor != 0) == faulted
    assert not noisy(out + err), "\n".join(noisy(out + err))


@pytest.mark.parametrize(("name", "faulted"), MULTI_PROCESS,
                         ids=[f"{n}-{'faulted' if f else 'fault_free'}" for n, f in MULTI_PROCESS])
def test_multi_process_run_is_quiet(name, faulted, tmp_path, capfd):
    run = run_scenario(str(CONFIG_DIR / name), overrides(name, faulted), in_process=False,
                       log_dir=str(tmp_path / "logs"))
    out, err = capfd.readouterr()
    logs = {p.name: p.read_text(errors="replace") for p in Path(run.log_dir).glob("*.log")}
    # Not run.ok: the runner's own start-service call sometimes reports "no reply" under load
    # although the plant started (a runner matter, not a log line of the nodes).
    assert run.exit_status == "completed", run.problems
    assert (run.fault_status.injected_rotor != 0) == faulted
    assert len(logs) == 3
    found = {name: noisy(text) for name, text in {**logs, "runner": out + err}.items() if noisy(text)}
    assert not found, found


# --- the offender, deterministically ----------------------------------------------------------


class FakePlant(rs.Probe):
    """Sends states and a status to the follower, as the plant does; keeps its answers."""

    def __init__(self):
        super().__init__(["rotor_cmd"], name="fake_plant")
        self.odom_pub = self.publisher("odom")
        self.sim_pub = self.publisher("sim_status")

    def answered(self, stamp: int) -> bool:
        return any(cv.ns_from_time(m.header.stamp) == stamp for m in self.received["rotor_cmd"])


def test_a_stale_running_status_is_dropped_without_a_warning(tmp_path):
    """Lockstep: the status of tick 1 arrives after the follower answered tick 2 (what `ros2 run` showed)."""
    rs.fresh_context()
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor()
    params = rs.write_params(tmp_path, {"fault.rotor": 0, "lockstep.wait_for_fault_manager": False},
                             base="midflight_fault.yaml")
    node = PathFollowerNode(cli_args=rs.node_args(params), start_parameter_services=False)
    fake = FakePlant()
    try:
        log = rs.spy(node)
        rs.add(ex, fake, node)
        assert rs.spin_until(ex, lambda: fake.count_subscribers(TOPICS["odom"].name) > 0
                             and fake.count_subscribers(TOPICS["sim_status"].name) > 0, 10)
        x = node.scenario.initial_state.copy()
        running = SimStatusRecord(stamp_ns=NS, state="running", tick=1, sim_time=0.002, lockstep=True)
        fake.sim_pub.publish(cv.record_message(running))  # tick 1's status, taken at once: fresh
        rs.spin_for(ex, 0.2)
        for k in (1, 2):
            fake.odom_pub.publish(cv.odometry_from_state(x, k * NS))
            assert rs.spin_until(ex, lambda k=k: fake.answered(k * NS), 5)
        fake.sim_pub.publish(cv.record_message(running))  # the same status, now behind tick 2
        rs.spin_for(ex, 0.3)
        assert not log.warnings() and not log.errors(), log.calls
        assert node.ignored == 0 and not node.run_ended
        # A stale *end* is impossible in a healthy run: still dropped with a warning.
        ended = SimStatusRecord(stamp_ns=NS, state="ended", reason="completed", tick=1, sim_time=0.002)
        fake.sim_pub.publish(cv.record_message(ended))
        assert rs.spin_until(ex, lambda: node.ignored == 1, 5)
        assert not node.run_ended and len(log.warnings("before the last state answered")) == 1
    finally:
        ex.shutdown()
        node.destroy_node()
        fake.destroy_node()
        rclpy.try_shutdown()
