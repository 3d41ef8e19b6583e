"""Paced mode (``sim.lockstep: false``) when the controller cannot keep the plant's pace (issue 13).

Before the fix a follower slower than the plant answered every queued state in turn: each
executor wait hands a callback one message, so the backlog never drained and the plant applied
commands for ever older states (0.3 s old in a 20 s three-process run at the real-time factor
the machine could hold), and the closed loop tumbled. These tests make the follower slow without
depending on the machine's load: its step waits until the plant has advanced two more ticks, so it
answers at most one state in two and every command reaches the plant after its tick, whatever the
speed of the machine. No assertion here is about speed.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass

import _ros_support as rs
import numpy as np
import pytest
import rclpy
from ftquad_control.headless import build_follower, simulate
from ftquad_control.nodes.path_follower_node import PathFollowerNode
from ftquad_control.scenario import CONFIG_DIR, Scenario
from ftquad_sim.nodes.fault_manager_node import FaultManagerNode
from ftquad_sim.nodes.plant_simulator_node import PlantSimulatorNode
from rclpy.executors import SingleThreadedExecutor

from ftquad_msgs_py import SimStatusRecord
from ftquad_msgs_py import converters as cv

T = 0.002  # s, the scenarios' control period
NS = 2_000_000  # T in ns
#: Nominal flight from a point on the path, M2 fails at 3 s (announced 50 ms later), 6 s in all:
#: enough for today's backlog (it grows by one state every two ticks) to tumble the vehicle.
#: Paced at half real time: the plant idles between ticks, so the slowed follower's thread gets the
#: interpreter as soon as its wait is over and the follower is close to exactly two ticks late.
SLOW_RUN = {"sim.lockstep": False, "sim.real_time_factor": 0.5, "sim.duration": 6.0, "fault.time": 3.0,
            "initial.position": [0.0, 1.0, 3.0]}
SLOW_TICKS = 2  # plant ticks each follower step takes
#: The interpreter's thread switch interval during the slow run, s (default 5 ms, 2.5 ticks at this
#: pace): a shorter one keeps the follower's wake-up latency well below a tick.
SWITCH_INTERVAL = 0.0005


@pytest.fixture
def context() -> Iterator[None]:
    rs.fresh_context()
    yield
    rclpy.try_shutdown()


@dataclass
class SlowRun:
    plant: PlantSimulatorNode
    manager: FaultManagerNode
    follower: PathFollowerNode
    errors: np.ndarray  # (steps, 2): sim time of the state answered (s), its transversal error (m)
    statuses: list  # every /ftquad/sim_status message received


def run_with_slow_follower(tmp_path, overrides: dict, slow_ticks: int) -> SlowRun:
    """The three nodes in one process, the follower on its own executor thread (so that its wait
    does not stop the plant) with every PathFollower.step held until the plant has taken
    ``slow_ticks`` more ticks (capped at 2 s of wall time, so a stopped plant cannot hang it)."""
    params = rs.write_params(tmp_path, overrides, base="midflight_fault.yaml")
    plant = PlantSimulatorNode(cli_args=rs.node_args(params, sim_time=False), start_parameter_services=False)
    manager = FaultManagerNode(cli_args=rs.node_args(params), start_parameter_services=False)
    follower = PathFollowerNode(cli_args=rs.node_args(params), start_parameter_services=False)
    probe = rs.Probe(["sim_status"], name="paced_probe")
    errors: list[tuple[float, float]] = []
    step = follower.follower.step

    def slow_step(state, *args, **kwargs):
        start, deadline = plant.tick, time.monotonic() + 2.0
        while plant.tick < start + slow_ticks and not plant.done and time.monotonic() < deadline:
            time.sleep(0.0002)  # releases the GIL: the plant keeps its pace meanwhile
        cmd = step(state, *args, **kwargs)
        errors.append((follower._last_stamp * 1e-9, float(cmd.distance[0])))
        return cmd

    follower.follower.step = slow_step
    main, side = SingleThreadedExecutor(), SingleThreadedExecutor()
    rs.add(main, plant, manager, probe)
    side.add_node(follower)
    stop = threading.Event()

    def spin_side() -> None:
        while not stop.is_set():
            side.spin_once(timeout_sec=0.01)

    thread = threading.Thread(target=spin_side, daemon=True)
    switch = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL)
    thread.start()
    try:
        assert rs.spin_until(main, lambda: plant.done, 300.0), "the run did not end within 300 s of wall time"
        rs.spin_for(main, 0.2)  # the final sim status
    finally:
        stop.set()
        thread.join(timeout=10.0)
        sys.setswitchinterval(switch)
        for executor, nodes in ((main, (plant, manager, probe)), (side, (follower,))):
            for node in nodes:
                executor.remove_node(node)
            executor.shutdown()
        for node in (manager, follower, probe):
            node.destroy_node()
    plant.destroy_node()
    return SlowRun(plant, manager, follower, np.array(errors), probe.received["sim_status"])


def test_a_slow_follower_degrades_the_paced_run_instead_of_tumbling_it(context, tmp_path):
    run = run_with_slow_follower(tmp_path, SLOW_RUN, SLOW_TICKS)
    plant, follower = run.plant, run.follower
    # Today's main: "tumbling" at 5.2 s, the error growing from 1 cm (1.5 s) to 1.8 m (5 s).
    assert plant.reason == "completed", plant.detail
    t, err = run.errors[:, 0], run.errors[:, 1]
    # Nominal flight: the lockstep run stays below 1e-6 m; the paced one with commands two to three
    # ticks (4-6 ms) late measured 2e-4 m. 1 mm is five times that, and 50 times below today's
    # 5 cm at the same time: a controller whose state ran on messages instead of sim time
    # (2 T of sim time per step, T integrated) measured 1 cm.
    nominal = (t >= 0.5) & (t < SLOW_RUN["fault.time"])
    assert nominal.sum() > 100 and err[nominal].max() < 1e-3, err[nominal].max()
    # After the failure: the three-rotor law with late commands, against the same scenario in
    # lockstep (headless: bit-identical to a lockstep ROS run). Measured 1.4× (10.5 vs 7.5 cm).
    ref = simulate(Scenario.from_file(CONFIG_DIR / "midflight_fault.yaml", SLOW_RUN))
    after, ref_after = t >= SLOW_RUN["fault.time"], ref.time >= SLOW_RUN["fault.time"]
    assert err[after].max() <= 2.0 * ref.distance[ref_after, 0].max(), (err[after].max(), ref.distance[ref_after].max())
    assert int(follower.follower.mode[0]) == 2
    # Every step but tick 0's (the pace starts once tick 0 is answered) was taken without its own
    # command (the follower answers k only at tick k + 2), and the plant says so: exactly, in its
    # attribute and on /ftquad/sim_status.
    assert plant.late_commands == plant.tick - 1 and plant.tick == int(round(SLOW_RUN["sim.duration"] / T))
    final = cv.record_from_message(run.statuses[-1], SimStatusRecord)
    assert final.state == "ended" and final.late_commands == plant.late_commands and final.real_time_factor > 0
    # The follower dropped the states it had no time for instead of queueing them.
    assert follower.skipped_states > 0
    assert follower.steps + follower.skipped_states <= plant.tick + 1 + plant.resent_ticks  # (tick 0's resends)
    assert follower.steps < plant.tick


def test_a_paced_diagnoser_pairs_each_state_with_the_command_its_step_really_held(context, tmp_path):
    """Session 13: the diagnoser's residual pairs tick k's state with the command applied over the
    step into it. Paced, a late step holds an older command than tick k−1's, and the plant now says
    which (/ftquad/held_rotor_cmd). Before, the fault manager paired the state with tick k−1's
    command, or restarted its window when there was none: with the follower two ticks late on every
    step (it answers every other state) the window restarted every other tick, M2's failure at 3 s
    was never detected, the follower flew the nominal law on three rotors and the run ended
    "tumbling" (at 4.5 s, a body rate of 114 rad/s, on the commit before)."""
    overrides = dict(SLOW_RUN, **{"diagnoser.announce": "diagnosed", "fault.rotor": 2, **rs.TEST_NOISE})
    run = run_with_slow_follower(tmp_path, overrides, SLOW_TICKS)
    plant, manager, follower = run.plant, run.manager, run.follower
    assert plant.reason == "completed", plant.detail
    # Every step but tick 0's held a command, and the fault manager paired each such state with it.
    assert plant.late_commands == plant.tick - 1
    assert manager.held_commands >= plant.late_commands - 2  # (the last steps' states may be unprocessed)
    # Detected as in lockstep: within the documented bound (W + P − 1)·T = 24 ms, no false alarm,
    # announced a period later; the flight stays within 2× the lockstep excursion.
    fault_time = overrides["fault.time"]
    assert manager.detected_rotor == 2 and manager.false_alarms == 0
    assert 0.0 < manager.detected_time - fault_time <= 0.024 + 1e-9
    assert follower.switches and follower.switches[0][1] == 2
    # at the first state it answers from the announced tick on (it answers about one in three)
    assert manager.detected_time + T <= follower.switches[0][0] + 1e-9 <= manager.detected_time + 6 * T
    ref = simulate(Scenario.from_file(CONFIG_DIR / "midflight_fault.yaml", overrides))
    t, err = run.errors[:, 0], run.errors[:, 1]
    after, ref_after = t >= fault_time, ref.time >= fault_time
    assert err[after].max() <= 2.0 * ref.distance[ref_after, 0].max(), (err[after].max(), ref.distance[ref_after].max())


def test_a_paced_follower_answers_only_the_newest_of_the_states_waiting(context, tmp_path):
    params = rs.write_params(tmp_path, {"sim.lockstep": False}, base="midflight_fault.yaml")
    ex = SingleThreadedExecutor()
    follower = rs.add(ex, PathFollowerNode(cli_args=rs.node_args(params), start_parameter_services=False))
    fake = rs.add(ex, rs.Probe(["rotor_cmd"], name="fake_plant"))
    odom = fake.publisher("odom")
    sc = Scenario.from_file(params)
    try:
        assert rs.spin_until(ex, lambda: odom.get_subscription_count() > 0, 10)
        for k in range(5):  # a burst: the follower is busy (not spinning) while they arrive
            odom.publish(cv.odometry_from_state(sc.initial_state, k * NS))
        time.sleep(0.5)  # delivered into the follower's queue by DDS, no spin needed
        assert rs.spin_until(ex, lambda: follower.steps >= 1 and fake.received["rotor_cmd"], 5)
        rs.spin_for(ex, 0.3)
        answered = [cv.ns_from_time(m.header.stamp) for m in fake.received["rotor_cmd"]]
        # Today's main answers all five in turn, each one stale by the ones before it.
        assert answered == [4 * NS] and follower.steps == 1 and follower.skipped_states == 4
    finally:
        ex.shutdown()
        for node in (follower, fake):
            node.destroy_node()


def test_paced_event_consumers_get_the_event_sent_before_they_were_matched(context, tmp_path):
    """Paced health and diagnosis are events (on change, refreshed every 25 ticks). A run can start
    before the fault manager's writer has matched the follower's or the plant's reader (discovery
    is asymmetric); with volatile readers the first event (paper.yaml: M2 failed from t = 0) was
    lost and the follower flew the nominal law until a refresh, switching 50-300 ms late in 6 of 8
    paced runs. Here the events are sent before the consumers exist at all: both must hold them."""
    from ftquad_msgs_py.records import DiagnosisRecord, RotorHealthRecord

    params = rs.write_params(tmp_path, {"sim.lockstep": False, "sim.real_time_factor": 0.2, "sim.duration": 0.1})
    ex = SingleThreadedExecutor()
    fault = rs.add(ex, rs.Probe(["rotor_cmd"], name="fake_fault_manager"))
    health, diagnosis = fault.publisher("rotor_health"), fault.publisher("diagnosis")
    health.publish(cv.record_message(RotorHealthRecord(0, (1.0, 0.0, 1.0, 1.0))))
    diagnosis.publish(cv.record_message(DiagnosisRecord(0, 2, 0.0, "injected", 0, 0.0, 0.0, 0.0, 0)))
    follower = rs.add(ex, PathFollowerNode(cli_args=rs.node_args(params), start_parameter_services=False))
    plant = rs.add(ex, PlantSimulatorNode(cli_args=rs.node_args(params, sim_time=False),
                                          start_parameter_services=False))
    try:
        assert rs.spin_until(ex, lambda: plant._latest_health is not None, 10)
        assert plant._latest_health.tolist() == [1.0, 0.0, 1.0, 1.0]
        assert rs.spin_until(ex, lambda: plant.done, 20)
        assert plant.reason == "completed", plant.detail
        assert follower.steps > 0 and int(follower.follower.mode[0]) == 2  # the three-rotor law for M2
    finally:
        ex.shutdown()
        for node in (plant, follower, fault):
            node.destroy_node()


def test_a_paced_follower_acts_on_a_diagnosis_in_force_though_a_later_one_came_after_it(context, tmp_path):
    """The fault manager stamps each diagnosis with the tick it is in force at, one ahead of the
    state it read, and (while a detection builds up) sends one every tick. A follower a tick
    behind it then always has a newer diagnosis than its state: the one in force for the state
    must still be applied (today's main took only the newest, and waited: paced paper.yaml runs
    switched 0.3-0.7 s late)."""
    from ftquad_msgs_py.records import DiagnosisRecord

    params = rs.write_params(tmp_path, {"sim.lockstep": False}, base="midflight_fault.yaml")
    ex = SingleThreadedExecutor()
    follower = rs.add(ex, PathFollowerNode(cli_args=rs.node_args(params), start_parameter_services=False))
    fake = rs.add(ex, rs.Probe(["rotor_cmd"], name="fake_plant_and_fault_manager"))
    odom, diagnosis = fake.publisher("odom"), fake.publisher("diagnosis")
    sc = Scenario.from_file(params)
    try:
        assert rs.spin_until(ex, lambda: odom.get_subscription_count() > 0 and diagnosis.get_subscription_count() > 0,
                             10)
        odom.publish(cv.odometry_from_state(sc.initial_state, 0))
        assert rs.spin_until(ex, lambda: follower.steps == 1, 5)
        # M2 announced in force from tick 1, then (before the follower sees tick 1) tick 2's report
        diagnosis.publish(cv.record_message(DiagnosisRecord(1 * NS, 2, 0.002, "injected", 2, 1.0, 1.0, 50.0, 1)))
        diagnosis.publish(cv.record_message(DiagnosisRecord(2 * NS, 2, 0.002, "injected", 2, 1.0, 1.0, 60.0, 2)))
        rs.spin_for(ex, 0.3)  # both taken by the follower
        odom.publish(cv.odometry_from_state(sc.initial_state, 1 * NS))
        assert rs.spin_until(ex, lambda: follower.steps == 2, 5)
        assert follower.switches == [(0.002, 2)]  # at tick 1, the state the announcement is in force at
    finally:
        ex.shutdown()
        for node in (follower, fake):
            node.destroy_node()


def test_the_compensator_follows_the_sim_time_between_the_states_answered(context, tmp_path):
    """A paced follower that answers the states of 0 and 3T commands at 3T what a follower whose
    first period lasted 3T commands: the compensator (τf, τ̇f) integrated u_d over the 3T that
    passed, not over one period per message."""
    overrides = {"sim.lockstep": False, "initial.position": [0.0, 0.9, 2.9]}  # off the path: u_d ≠ 0
    params = rs.write_params(tmp_path, overrides, base="midflight_fault.yaml")
    sc = Scenario.from_file(params)
    ex = SingleThreadedExecutor()
    follower = rs.add(ex, PathFollowerNode(cli_args=rs.node_args(params), start_parameter_services=False))
    fake = rs.add(ex, rs.Probe(["rotor_cmd"], name="fake_plant"))
    odom = fake.publisher("odom")
    x0 = sc.initial_state
    x1 = x0.copy()
    x1[6:9] += [0.001, -0.0005, 0.0002]
    x1[9:12] += [0.01, 0.0, -0.02]
    try:
        assert rs.spin_until(ex, lambda: odom.get_subscription_count() > 0, 10)
        odom.publish(cv.odometry_from_state(x0, 0))
        assert rs.spin_until(ex, lambda: follower.steps == 1, 5)
        odom.publish(cv.odometry_from_state(x1, 3 * NS))
        assert rs.spin_until(ex, lambda: follower.steps == 2 and len(fake.received["rotor_cmd"]) == 2, 5)
        got = cv.rotors_from_message(fake.received["rotor_cmd"][1])
    finally:
        ex.shutdown()
        for node in (follower, fake):
            node.destroy_node()
    # The reference: one step with a 3T period, then one with T, on the states as the node read them.
    s0 = cv.state_from_odometry(cv.odometry_from_state(x0, 0), float(x0[2]))
    s1 = cv.state_from_odometry(cv.odometry_from_state(x1, 3 * NS), float(s0[2]))
    first = build_follower(Scenario.from_file(params, {"controller.period": 3 * T}))
    u_d = first.step(s0[None, :]).inputs[0, 0]
    second = build_follower(sc)
    second.thrust[:], second.thrust_rate[:], second.lam[:] = first.thrust, first.thrust_rate, first.lam
    want = second.step(s1[None, :]).rotor_thrusts[0]
    # One period per message (today's main) would be off by u_d·4T² in τf and 2 u_d T in τ̇f.
    assert abs(u_d) * 4 * T * T > 1e-7
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


def test_a_paced_plant_holds_the_newest_command_and_drops_ones_for_ticks_not_sent(context, tmp_path):
    params = rs.write_params(tmp_path, {"sim.lockstep": False, "sim.real_time_factor": 0.2, "sim.duration": 0.1})
    ex = SingleThreadedExecutor()
    peers = rs.add(ex, rs.Probe(["odom"], name="paced_peers"))
    cmd = peers.publisher("rotor_cmd")
    plant = PlantSimulatorNode(cli_args=rs.node_args(params, sim_time=False), start_parameter_services=False)
    rs.add(ex, plant)
    try:
        assert rs.spin_until(ex, lambda: plant.state == "running", 10)
        cmd.publish(cv.rotor_message([11.0] * 4, 0))
        assert rs.spin_until(ex, lambda: plant._latest_command is not None, 5)
        cmd.publish(cv.rotor_message([99.0] * 4, 5000 * NS))  # 10 s: a tick this 0.1 s run never sends
        cmd.publish(cv.rotor_message([98.0] * 4, NS + 1))  # off the tick grid
        assert rs.spin_until(ex, lambda: plant.done, 10)
        assert plant.reason == "completed", plant.detail
        # Held: the command for tick 0. No later tick got its own command (tick 0 may not have either:
        # its command was sent once the test saw the run start).
        assert np.array_equal(plant._latest_command, np.full(4, 11.0)) and plant.warned_bad_messages >= 2
        assert plant.tick == 50 and plant.tick - 1 <= plant.late_commands <= plant.tick
    finally:
        ex.shutdown()
        for node in (plant, peers):
            node.destroy_node()


def test_a_paced_follower_takes_a_status_sent_before_its_newest_state_as_no_garbage(context, tmp_path):
    """The plant's periodic status and its next state travel on different topics; a follower that
    keeps the pace may answer the state first. Only an "ended" behind the states answered is wrong."""
    params = rs.write_params(tmp_path, {"sim.lockstep": False}, base="midflight_fault.yaml")
    ex = SingleThreadedExecutor()
    follower = rs.add(ex, PathFollowerNode(cli_args=rs.node_args(params), start_parameter_services=False))
    fake = rs.add(ex, rs.Probe([], name="fake_plant"))
    odom, status = fake.publisher("odom"), fake.publisher("sim_status")
    sc = Scenario.from_file(params)
    try:
        assert rs.spin_until(ex, lambda: odom.get_subscription_count() > 0 and status.get_subscription_count() > 0, 10)
        odom.publish(cv.odometry_from_state(sc.initial_state, 4 * NS))
        assert rs.spin_until(ex, lambda: follower.steps == 1, 5)
        running = SimStatusRecord(stamp_ns=3 * NS, state="running", tick=3, sim_time=3 * T, lockstep=False)
        status.publish(cv.record_message(running))
        rs.spin_for(ex, 0.3)
        assert follower.ignored == 0 and not follower.run_ended
        ended = SimStatusRecord(stamp_ns=3 * NS, state="ended", reason="completed", tick=3, sim_time=3 * T,
                                lockstep=False)
        status.publish(cv.record_message(ended))
        assert rs.spin_until(ex, lambda: follower.ignored == 1, 5) and not follower.run_ended
    finally:
        ex.shutdown()
        for node in (follower, fake):
            node.destroy_node()


def test_sim_status_carries_late_commands_and_older_messages_still_count():
    record = SimStatusRecord(stamp_ns=4 * NS, state="ended", reason="completed", tick=4, sim_time=4 * T,
                             wall_time=0.01, real_time_factor=0.8, lockstep=False, late_commands=3)
    msg = cv.record_message(record)
    assert cv.record_from_message(msg, SimStatusRecord) == record and cv.record_problem(msg, record) == ""
    # An older plant (or bag) has no late_commands key: still a complete status, read as 0.
    msg.status[0].values = [kv for kv in msg.status[0].values if kv.key != "late_commands"]
    old = cv.record_from_message(msg, SimStatusRecord)
    assert old.late_commands == 0 and old.tick == 4 and cv.record_problem(msg, old) == ""
    # Still refused: the key twice, or another key missing.
    doubled = cv.record_message(record)
    doubled.status[0].values.append(type(doubled.status[0].values[0])(key="late_commands", value="3"))
    assert "repeated" in cv.record_problem(doubled, cv.record_from_message(doubled, SimStatusRecord))
    msg.status[0].values = [kv for kv in msg.status[0].values if kv.key != "tick"]
    assert "missing" in cv.record_problem(msg, cv.record_from_message(msg, SimStatusRecord))


def test_a_paced_plant_waits_a_bounded_lag_for_the_command_then_holds_and_catches_up(context, tmp_path,
                                                                                     monkeypatch):
    """Issue 13: a paced plant whose timer fires late (descheduled, a slow step) used to take one
    tick per callback, so the run fell behind the wall clock (real-time factor 0.6 with three
    processes). Then it stepped every tick whose deadline had passed at once, without its command,
    so a command only 0.1 ms behind its deadline was lost (71-87 % of the ticks late on this
    machine). Now a tick whose step is due waits for its own command for up to MAX_LAG of wall
    time (the command's arrival steps it at once), and only then is stepped with the newest
    command held, counted late; a plant further behind than MAX_LAG catches up (at most
    MAX_CATCH_UP steps per callback). The wall clock is patched: nothing here depends on the
    machine's speed."""
    from ftquad_sim.nodes import plant_simulator_node as psn

    params = rs.write_params(tmp_path, {"sim.lockstep": False, "sim.real_time_factor": 1.0, "sim.duration": 1.0})
    plant = PlantSimulatorNode(cli_args=rs.node_args(params, sim_time=False), start_parameter_services=False)
    now = [1000.0]
    monkeypatch.setattr(psn.time, "monotonic", lambda: now[0])
    lag_ticks = int(round(psn.MAX_LAG / T))
    try:
        plant._start()  # tick 0 sent
        plant._start_pace()  # the pace counts from now (as once tick 0 is answered: the test below)
        plant._pace_timer.cancel()  # the test calls the deadline itself
        assert plant.tick == 0 and plant._pace_origin == (1000.0, 0)
        now[0] += 0.5 * T
        plant._on_pace()  # early: no step due yet
        assert plant.tick == 0
        now[0] = 1000.0 + 3 * T
        plant._on_pace()  # ticks 0..2 due, 4 ms behind at most: within the lag, they wait
        assert plant.tick == 0 and plant.late_commands == 0
        plant._on_command(cv.rotor_message([11.0] * 4, 0))  # tick 0's command, 4 ms after its due time
        assert plant.tick == 1 and plant.late_commands == 0  # applied to its own tick at once
        assert plant.max_lag == pytest.approx(2 * T)
        now[0] = 1000.0 + 40 * T
        plant._on_pace()  # 80 ms: ticks up to 40 - lag_ticks cannot wait longer; held, late
        assert plant.tick == 1 + psn.MAX_CATCH_UP and plant.late_commands == psn.MAX_CATCH_UP
        for _ in range(5):
            plant._on_pace()
        overdue = 40 - lag_ticks
        assert plant.tick == overdue and plant.late_commands == overdue - 1
        plant._on_pace()  # caught up to the lag: the rest wait for their commands
        assert plant.tick == overdue
        assert np.array_equal(plant._latest_command, np.full(4, 11.0))  # the newest command, held
        assert plant.max_lag >= psn.MAX_LAG - T
    finally:
        plant.destroy_node()


def test_a_paced_plant_paces_from_the_answer_to_tick_0_and_sends_it_again_until_then(context, tmp_path, monkeypatch):
    """A peer whose publisher the plant sees may not have matched the odometry writer yet
    (discovery is asymmetric): a paced run started at once lost its first 50-130 ms of states in
    5 of 8 three-process runs. The pace starts when tick 0 is answered; until then tick 0 is sent
    again (every 0.1 s), sim time does not run, and nothing is counted late."""
    from ftquad_sim.nodes import plant_simulator_node as psn

    params = rs.write_params(tmp_path, {"sim.lockstep": False, "sim.real_time_factor": 1.0, "sim.duration": 1.0})
    plant = PlantSimulatorNode(cli_args=rs.node_args(params, sim_time=False), start_parameter_services=False)
    now = [1000.0]
    monkeypatch.setattr(psn.time, "monotonic", lambda: now[0])
    try:
        plant._start()
        for _ in range(5):  # 0.5 s without an answer
            now[0] += 0.1
            plant._on_watchdog()
        assert plant._pace_timer is None and plant.tick == 0 and plant.late_commands == 0
        assert plant.resent_ticks == 5
        plant._on_command(cv.rotor_message([11.0] * 4, 0))
        assert plant._pace_timer is not None and plant._pace_origin == (now[0], 0) and plant.tick == 0
        plant._pace_timer.cancel()
        now[0] += T
        plant._on_pace()  # tick 0 steps on its own command, due one period after the answer
        assert plant.tick == 1 and plant.late_commands == 0
    finally:
        plant.destroy_node()
