"""Each node alone against fake peers, in one executor (no launch)."""

from __future__ import annotations

import math

import _ros_support as rs
import numpy as np
import pytest
from _ros_support import add
from ftquad_control.headless import build_follower
from ftquad_control.laws.transverse_feedback import LawStatus
from ftquad_control.nodes.path_follower_node import PATH_SAMPLES, PathFollowerNode
from ftquad_control.scenario import load_params_file, validate
from ftquad_msgs_py.records import (
    ControllerStatusRecord,
    DiagnosisRecord,
    FaultStatusRecord,
    RotorHealthRecord,
    SimStatusRecord,
)
from ftquad_msgs_py.topics import BODY_FRAME, TOPICS, WORLD_FRAME
from ftquad_sim.nodes.fault_manager_node import FaultManagerNode
from ftquad_sim.nodes.plant_simulator_node import PlantSimulatorNode
from ftquad_sim.plant import Plant
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from ftquad_msgs_py import converters as cv

T = 0.002
NS = 2_000_000




def sim_status(probe):
    msgs = probe.received["sim_status"]
    return cv.record_from_message(msgs[-1]) if msgs else None


# --- plant simulator ------------------------------------------------------------------------

class FakeController(rs.Probe):
    """Answers every odometry stamp with fixed thrusts (and a health record, as the fault manager)."""

    def __init__(self, thrusts, health_from=None, answer=True, fault_manager=True):
        super().__init__(["odom", "clock", "ground_truth", "rotor_thrust", "sim_status"], name="fake_peers")
        self.thrusts = np.asarray(thrusts, float)
        self.health_from = health_from  # (stamp_ns, health tuple) from which a degraded health is sent
        self.answer = answer
        self.cmd_pub = self.publisher("rotor_cmd")
        self.health_pub = self.publisher("rotor_health") if fault_manager else None
        self.status_pub = self.publisher("controller_status")
        self.create_subscription(TOPICS["odom"].msg_type, TOPICS["odom"].name, self._on_odom, TOPICS["odom"].qos)
        self.answered: list[int] = []

    def _on_odom(self, msg):
        if not self.answer:
            return
        stamp = cv.ns_from_time(msg.header.stamp)
        self.answered.append(stamp)
        if self.health_pub is not None:
            health = (1.0, 1.0, 1.0, 1.0)
            if self.health_from is not None and stamp >= self.health_from[0]:
                health = self.health_from[1]
            self.health_pub.publish(cv.record_message(RotorHealthRecord(stamp_ns=stamp, health=health)))
        self.cmd_pub.publish(cv.rotor_message(self.thrusts, stamp))


def plant_node(tmp_path, **overrides):
    params = rs.write_params(tmp_path, {"sim.duration": 0.02, **overrides})
    return PlantSimulatorNode(cli_args=rs.node_args(params, sim_time=False), start_parameter_services=False), params


def test_plant_lockstep_publishes_clock_and_odometry_and_integrates_like_the_core(ex, tmp_path):
    thrusts = [11.5, 10.5, 11.0, 11.2]
    health = (1.0, 0.4, 1.0, 1.0)
    peers = add(ex, FakeController(thrusts, health_from=(4 * NS, health)))
    plant, params = plant_node(tmp_path)
    add(ex, plant)
    assert rs.spin_until(ex, lambda: plant.done, 30)
    rs.spin_for(ex, 0.2)
    assert plant.reason == "completed" and plant.tick == 10
    stamps = [cv.ns_from_time(m.header.stamp) for m in peers.received["odom"]]
    assert sorted(set(stamps)) == [k * NS for k in range(11)]
    clocks = sorted({cv.ns_from_time(m.clock) for m in peers.received["clock"]})
    assert clocks == [k * NS for k in range(11)]
    odom = peers.received["odom"][-1]
    assert odom.header.frame_id == WORLD_FRAME and odom.child_frame_id == BODY_FRAME
    # The same sequence with the core's Plant, bit for bit.
    sc = validate(load_params_file(params)).scenario
    ref = Plant(sc.vehicle, sc.rotors, sc.initial_state, sc.noise)
    applied = []
    for k in range(10):
        if k == 4:
            ref.set_health(health)
        applied.append(ref.applied_thrusts()[0].copy())
        for _ in range(2):
            ref.step(np.array(thrusts), sc.plant_step)
    truth = {cv.ns_from_time(m.header.stamp): m for m in peers.received["ground_truth"]}
    p = truth[10 * NS].pose.pose.position
    assert (p.x, p.y, p.z) == tuple(ref.state[0, 6:9])
    published = {cv.ns_from_time(m.header.stamp): cv.rotors_from_message(m) for m in peers.received["rotor_thrust"]}
    assert np.array_equal(published[3 * NS], applied[3]) and np.array_equal(published[4 * NS], applied[4])
    assert published[4 * NS][1] == pytest.approx(0.4 * 10.5)  # M2 at 40 % of its command
    status = sim_status(peers)
    assert status.state == "ended" and status.reason == "completed" and status.tick == 10


def test_plant_with_sensor_noise_publishes_the_measured_state_as_odometry_and_the_true_one_as_ground_truth(
        ex, tmp_path):
    """Without noise the two are the same bytes (the plant writes them once); with noise each is
    its own state, the core Plant's measurement and truth tick by tick."""
    thrusts = [11.5, 10.5, 11.0, 11.2]
    peers = add(ex, FakeController(thrusts))
    plant, params = plant_node(tmp_path, **{"noise.position": 0.01, "noise.body_rate": 0.002, "noise.seed": 3})
    add(ex, plant)
    assert rs.spin_until(ex, lambda: plant.done, 30)
    rs.spin_for(ex, 0.2)
    assert plant.reason == "completed" and plant.tick == 10
    sc = validate(load_params_file(params)).scenario
    ref = Plant(sc.vehicle, sc.rotors, sc.initial_state, sc.noise)
    measured, true = {}, {}
    for k in range(11):
        measured[k * NS], true[k * NS] = ref.measure()[0], ref.state[0].copy()
        for _ in range(2):
            ref.step(np.array(thrusts), sc.plant_step)
    odom = {cv.ns_from_time(m.header.stamp): m for m in peers.received["odom"]}
    truth = {cv.ns_from_time(m.header.stamp): m for m in peers.received["ground_truth"]}
    assert sorted(odom) == sorted(truth) == sorted(measured)
    for stamp in measured:
        assert np.array_equal(cv.state_from_odometry(odom[stamp])[3:9], measured[stamp][3:9])
        assert np.array_equal(cv.state_from_odometry(truth[stamp])[3:9], true[stamp][3:9])
        assert not np.array_equal(measured[stamp][6:9], true[stamp][6:9])


def test_plant_waits_resends_and_times_out_saying_what_is_missing(ex, tmp_path):
    peers = add(ex, FakeController([11.0] * 4, answer=False))
    plant, _ = plant_node(tmp_path, **{"lockstep.startup_timeout": 1.0, "lockstep.resend_period": 0.2})
    add(ex, plant)
    assert rs.spin_until(ex, lambda: plant.done, 20)
    assert plant.tick == 0 and plant.reason == "lockstep_timeout"
    assert "/ftquad/rotor_cmd (path_follower)" in plant.detail and "/ftquad/rotor_health" in plant.detail
    assert len(peers.received["odom"]) >= 3  # tick 0 was sent again while waiting
    rs.spin_for(ex, 0.2)
    assert sim_status(peers).reason == "lockstep_timeout"


def test_plant_without_fault_manager_and_divergence_end(ex, tmp_path):
    peers = add(ex, FakeController([11.0] * 4, fault_manager=False))
    plant, _ = plant_node(tmp_path, **{"lockstep.wait_for_fault_manager": False, "sim.duration": 1.0})
    add(ex, plant)
    assert rs.spin_until(ex, lambda: plant.tick >= 5, 20)
    peers.status_pub.publish(cv.record_message(ControllerStatusRecord(stamp_ns=5 * NS, transversal_error=1e3)))
    assert rs.spin_until(ex, lambda: plant.done, 10)
    assert plant.reason == "diverged" and "1e+03 m" in plant.detail


def test_plant_paced_mode_runs_on_the_wall_clock(ex, tmp_path):
    peers = add(ex, FakeController([11.0] * 4))
    plant, _ = plant_node(tmp_path, **{"sim.lockstep": False, "sim.real_time_factor": 0.5, "sim.duration": 0.1})
    add(ex, plant)
    assert rs.spin_until(ex, lambda: plant.done, 20)
    rs.spin_for(ex, 0.1)
    status = sim_status(peers)
    assert status.reason == "completed" and not status.lockstep
    # Paced: never faster than asked (unpaced it runs at several times real time); how much slower
    # depends on the machine's load, so no lower bound.
    assert 0.0 < status.real_time_factor < 0.6
    (r,) = plant.set_parameters([Parameter("sim.real_time_factor", value=2000.0)])
    assert not r.successful and "sim.real_time_factor" in r.reason


def test_plant_waits_for_its_start_service_when_asked(ex, tmp_path):
    peers = add(ex, FakeController([11.0] * 4))
    plant, _ = plant_node(tmp_path, **{"sim.autostart": False})
    add(ex, plant)
    rs.spin_for(ex, 0.5)
    assert plant.state == "waiting" and not peers.received["odom"]
    client = peers.create_client(Trigger, "/plant_simulator/start")
    future = client.call_async(Trigger.Request())
    assert rs.spin_until(ex, future.done, 10) and future.result().success
    assert rs.spin_until(ex, lambda: plant.done, 20) and plant.reason == "completed"


# --- path follower --------------------------------------------------------------------------

class FakePlant(rs.Probe):
    def __init__(self):
        super().__init__(["rotor_cmd", "wrench_cmd", "controller_status", "path"], name="fake_plant")
        self.odom_pub = self.publisher("odom")
        self.diag_pub = self.publisher("diagnosis")

    def send(self, state, stamp, announced=None):
        self.odom_pub.publish(cv.odometry_from_state(state, stamp))
        if announced is not None:
            self.diag_pub.publish(cv.record_message(DiagnosisRecord(stamp_ns=stamp, announced_rotor=announced)))

    def commands(self):
        return {cv.ns_from_time(m.header.stamp): cv.rotors_from_message(m) for m in self.received["rotor_cmd"]}

    def statuses(self):
        return [cv.record_from_message(m) for m in self.received["controller_status"]]


def follower_node(tmp_path, **overrides):
    params = rs.write_params(tmp_path, {"fault.rotor": 0, **overrides}, base="midflight_fault.yaml")
    node = PathFollowerNode(cli_args=rs.node_args(params), start_parameter_services=False)
    return node, validate(load_params_file(params)).scenario


def hover_state(scenario):
    return scenario.initial_state.copy()


def test_follower_answers_each_state_after_its_diagnosis_exactly_like_the_core(ex, tmp_path):
    fake = add(ex, FakePlant())
    node, sc = follower_node(tmp_path)
    add(ex, node)
    assert rs.spin_until(ex, lambda: fake.count_subscribers(TOPICS["odom"].name) > 0
                         and node.count_publishers(TOPICS["diagnosis"].name) > 0, 10)
    reference = build_follower(sc)
    x = hover_state(sc)
    fake.send(x, 0)
    rs.spin_for(ex, 0.3)
    assert 0 not in fake.commands()  # lockstep: no answer before the fault manager's word on tick 0
    fake.diag_pub.publish(cv.record_message(DiagnosisRecord(stamp_ns=0)))
    assert rs.spin_until(ex, lambda: 0 in fake.commands(), 5)
    expected = reference.step(cv.state_from_odometry(cv.odometry_from_state(x, 0), x[2])[None])
    assert np.array_equal(fake.commands()[0], expected.rotor_thrusts[0])
    # A repeated stamp (the plant resending a tick) is answered from the cache, not stepped again.
    fake.send(x, 0)
    assert rs.spin_until(ex, lambda: len(fake.received["rotor_cmd"]) == 2, 5)
    assert node.steps == 1
    # An announcement switches to the three-rotor law for that rotor, at that tick.
    fake.send(x, NS, announced=2)
    assert rs.spin_until(ex, lambda: NS in fake.commands() and any(s.stamp_ns == NS for s in fake.statuses()), 5)
    status = [s for s in fake.statuses() if s.stamp_ns == NS][0]
    assert status.mode == 2 and fake.commands()[NS][1] == 0.0
    wrench = cv.wrench_from_message(fake.received["wrench_cmd"][-1])
    assert np.all(np.isfinite(wrench))


def test_a_lockstep_follower_does_not_call_a_resend_gap_stale(ex, tmp_path):
    """Session 13: a lockstep plant sends an unanswered tick again after lockstep.resend_period, so
    a first state whose command was lost (writers not matched yet at a cold start) is followed by a
    gap of one resend period. With controller.stale_timeout below it, the follower reported "stale
    odometry" then (seen under ros2 launch on a cold cache); now its limit in lockstep is at least
    two resend periods, as the fault manager's. A plant really gone is still reported."""
    fake = add(ex, FakePlant())
    node, sc = follower_node(tmp_path, **{"lockstep.wait_for_fault_manager": False, "controller.stale_timeout": 0.3,
                                          "lockstep.resend_period": 0.4})
    add(ex, node)
    assert rs.spin_until(ex, lambda: fake.count_subscribers(TOPICS["odom"].name) > 0, 10)
    x = hover_state(sc)
    fake.send(x, 0)
    assert rs.spin_until(ex, lambda: 0 in fake.commands(), 5)
    rs.spin_for(ex, 0.6)  # a resend period and a half: above stale_timeout, below two resend periods
    assert not any(s.holding for s in fake.statuses())
    fake.send(x, 0)  # the resend, answered from the cache
    assert rs.spin_until(ex, lambda: len(fake.received["rotor_cmd"]) == 2, 5)
    assert rs.spin_until(ex, lambda: any("stale odometry" in s.note for s in fake.statuses()), 3)
    stale = [s for s in fake.statuses() if s.holding][0]
    assert "limit 0.8 s" in stale.note


def test_a_restarted_follower_takes_the_announced_rotor_from_the_latched_fault_status(ex, tmp_path):
    """A follower started after M2 was announced flies its very first command with the M2 law, even
    answering at once (no per-tick diagnosis to wait for); a later diagnosis still rules."""
    fake = add(ex, FakePlant())
    fault_pub = fake.publisher("fault_status")
    fault_pub.publish(cv.record_message(FaultStatusRecord(stamp_ns=3 * NS, injected_rotor=2, injected_health=0.0,
                                                          injected_time=0.004, announced_rotor=2,
                                                          announced_time=0.006)))
    node, sc = follower_node(tmp_path, **{"lockstep.wait_for_fault_manager": False})
    add(ex, node)
    assert rs.spin_until(ex, lambda: int(node.follower.mode[0]) == 2, 5), "the latched status did not arrive"
    assert rs.spin_until(ex, lambda: fake.count_subscribers(TOPICS["odom"].name) > 0, 10)
    x = hover_state(sc)
    fake.send(x, 4 * NS)
    assert rs.spin_until(ex, lambda: 4 * NS in fake.commands() and any(s.stamp_ns == 4 * NS for s in fake.statuses()),
                         5)
    assert fake.commands()[4 * NS][1] == 0.0  # M2 commanded nothing: the three-rotor law
    assert [s.mode for s in fake.statuses() if s.stamp_ns == 4 * NS] == [2]
    # From now on the diagnosis is the authority: a recovery announcement switches back (answering at
    # once, the newest diagnosis applies from the next state on).
    fake.diag_pub.publish(cv.record_message(DiagnosisRecord(stamp_ns=5 * NS, announced_rotor=0)))
    rs.spin_for(ex, 0.3)
    fake.send(x, 6 * NS)
    assert rs.spin_until(ex, lambda: any(s.stamp_ns == 6 * NS for s in fake.statuses()), 5)
    assert [s.mode for s in fake.statuses() if s.stamp_ns == 6 * NS] == [0]


def test_follower_publishes_the_path_latched(ex, tmp_path):
    node, sc = follower_node(tmp_path)
    add(ex, node)
    rs.spin_for(ex, 0.3)
    late = add(ex, rs.Probe(["path"], name="late"))
    assert rs.spin_until(ex, lambda: late.received["path"], 5)
    msg = late.received["path"][0]
    assert msg.header.frame_id == WORLD_FRAME and len(msg.poses) == PATH_SAMPLES
    pts = cv.points_from_path(msg)
    lam = np.linspace(*sc.path.lambda_range, PATH_SAMPLES)
    assert np.allclose(pts, sc.path.sample(lam))


def test_follower_refuses_bad_odometry_and_reports_singularities_without_nan(ex, tmp_path):
    fake = add(ex, FakePlant())
    node, sc = follower_node(tmp_path, **{"lockstep.wait_for_fault_manager": False, "controller.stale_timeout": 0.3})
    add(ex, node)
    assert rs.spin_until(ex, lambda: fake.count_subscribers(TOPICS["odom"].name) > 0, 10)
    x = hover_state(sc)
    x[6] = np.nan
    fake.send(x, 0)
    assert rs.spin_until(ex, lambda: fake.statuses(), 5)
    assert fake.statuses()[-1].holding and "non-finite" in fake.statuses()[-1].note
    assert not fake.commands()
    wrong = cv.odometry_from_state(hover_state(sc), NS)
    wrong.child_frame_id = "base_link"
    fake.odom_pub.publish(wrong)
    assert rs.spin_until(ex, lambda: len(fake.statuses()) >= 2, 5)
    assert "frames" in fake.statuses()[-1].note and not fake.commands()
    # θ near 90°: the Euler-angle singularity of both laws.
    x = hover_state(sc)
    x[1] = math.pi / 2 - 1e-3
    fake.send(x, 2 * NS)
    assert rs.spin_until(ex, lambda: 2 * NS in fake.commands()
                         and any(s.stamp_ns == 2 * NS and not s.holding for s in fake.statuses()), 5)
    status = [s for s in fake.statuses() if s.stamp_ns == 2 * NS and not s.holding][0]
    assert status.law_status & LawStatus.ATTITUDE_SINGULAR and "Euler-angle singularity" in status.note
    assert np.all(np.isfinite(fake.commands()[2 * NS]))
    # No new state: stale odometry is reported.
    n = len(fake.statuses())
    assert rs.spin_until(ex, lambda: len(fake.statuses()) > n, 3)
    assert fake.statuses()[-1].holding and "stale odometry" in fake.statuses()[-1].note


# --- fault manager --------------------------------------------------------------------------

class FakeLoop(rs.Probe):
    """Publishes odometry ticks and commands; records what the fault manager says."""

    def __init__(self):
        super().__init__(["rotor_health", "diagnosis", "fault_status"], name="fake_loop")
        self.odom_pub = self.publisher("odom")
        self.cmd_pub = self.publisher("rotor_cmd")

    def tick(self, k, state=None, command=(11.0, 11.0, 11.0, 11.0)):
        if k > 0:
            self.cmd_pub.publish(cv.rotor_message(command, (k - 1) * NS))
        x = np.zeros(12) if state is None else state
        self.odom_pub.publish(cv.odometry_from_state(x, k * NS))

    def health(self):
        return {r.stamp_ns: r.health for r in map(cv.record_from_message, self.received["rotor_health"])}

    def diagnosis(self):
        return {r.stamp_ns: r for r in map(cv.record_from_message, self.received["diagnosis"])}


def fm_node(tmp_path, **overrides):
    params = rs.write_params(tmp_path, overrides)
    return FaultManagerNode(cli_args=rs.node_args(params), start_parameter_services=False)


def run_ticks(ex, fake, ticks, **kw):
    """Send tick k's state (and tick k-1's command) for each k; wait until the fault manager has
    answered it with tick k+1's diagnosis (tick k's state sets tick k+1's outputs)."""
    for k in ticks:
        fake.tick(k, **kw)
        assert rs.spin_until(ex, lambda k=k: (k + 1) * NS in fake.diagnosis(), 5), f"tick {k} not answered"


def test_fault_manager_injects_and_announces_on_schedule(ex, tmp_path):
    fake = add(ex, FakeLoop())
    fm = add(ex, fm_node(tmp_path, **{"fault.rotor": 3, "fault.time": 4 * T, "fault.health": 0.25,
                                      "fault.detection_delay": 2 * T}))
    assert rs.spin_until(ex, lambda: fake.count_subscribers(TOPICS["odom"].name) > 0, 10)
    run_ticks(ex, fake, range(9))
    health, diag = fake.health(), fake.diagnosis()
    assert health[3 * NS] == (1.0, 1.0, 1.0, 1.0) and health[4 * NS] == (1.0, 1.0, 0.25, 1.0)
    assert [diag[k * NS].announced_rotor for k in range(9)] == [0] * 6 + [3] * 3
    assert diag[6 * NS].announced_time == pytest.approx(6 * T) and diag[6 * NS].announce_mode == "injected"
    late = add(ex, rs.Probe(["fault_status"], name="late"))
    assert rs.spin_until(ex, lambda: late.received["fault_status"], 5)
    fs = cv.record_from_message(late.received["fault_status"][-1], FaultStatusRecord)
    assert (fs.injected_rotor, fs.injected_health, fs.injected_time) == (3, 0.25, 4 * T)
    assert (fs.announced_rotor, fs.announced_time) == (3, pytest.approx(6 * T))
    assert fm.processed == 9


def test_paced_fault_manager_publishes_health_and_diagnosis_as_events(ex, tmp_path):
    """Issue 13: paced, nobody waits for tick k's health or diagnosis, so they are events: on change
    (the injection, the announcement) and every EVENT_REFRESH_TICKS ticks, never every tick."""
    from ftquad_sim.nodes.fault_manager_node import EVENT_REFRESH_TICKS

    fake = add(ex, FakeLoop())
    fm = add(ex, fm_node(tmp_path, **{"sim.lockstep": False, "fault.rotor": 3, "fault.time": 30 * T,
                                      "fault.health": 0.0, "fault.detection_delay": 4 * T}))
    assert rs.spin_until(ex, lambda: fake.count_subscribers(TOPICS["odom"].name) > 0, 10)
    ticks = 60
    for k in range(ticks):
        fake.tick(k)
        assert rs.spin_until(ex, lambda k=k: fm.processed == k + 1 or fm._last_stamp >= k * NS, 5), k
    rs.spin_for(ex, 0.3)
    health, diag = fake.health(), fake.diagnosis()
    # refreshes at ticks 0, 25, 50; the injection at tick 30 (health), the announcement at 34
    assert sorted(health) == [k * NS for k in (0, 25, 30, 50)], sorted(k // NS for k in health)
    assert health[30 * NS] == (1.0, 1.0, 0.0, 1.0)
    assert {0, 25, 34, 50} <= {k // NS for k in diag} and len(diag) < ticks // 2
    assert diag[34 * NS].announced_rotor == 3 and diag[25 * NS].announced_rotor == 0
    assert EVENT_REFRESH_TICKS == 25


def test_fault_manager_waits_for_the_previous_command_in_lockstep(ex, tmp_path):
    fake = add(ex, FakeLoop())
    add(ex, fm_node(tmp_path, **{"fault.rotor": 0}))
    assert rs.spin_until(ex, lambda: fake.count_subscribers(TOPICS["odom"].name) > 0, 10)
    run_ticks(ex, fake, [0])
    fake.odom_pub.publish(cv.odometry_from_state(np.zeros(12), NS))  # tick 1 without tick 0's command
    rs.spin_for(ex, 0.3)
    # tick 0's state set ticks 0 and 1; tick 1's state sets tick 2, once tick 0's command is in
    assert NS in fake.diagnosis() and 2 * NS not in fake.diagnosis()
    fake.cmd_pub.publish(cv.rotor_message([11.0] * 4, 0))
    assert rs.spin_until(ex, lambda: 2 * NS in fake.diagnosis(), 5)


def test_fault_manager_on_demand_injection_recovery_and_reannouncement(ex, tmp_path):
    fake = add(ex, FakeLoop())
    fm = add(ex, fm_node(tmp_path, **{"fault.rotor": 0, "fault.detection_delay": 0.0}))
    assert rs.spin_until(ex, lambda: fake.count_subscribers(TOPICS["odom"].name) > 0, 10)
    run_ticks(ex, fake, range(2))
    inject = fake.create_client(Trigger, "/fault_manager/inject")
    future = inject.call_async(Trigger.Request())
    assert rs.spin_until(ex, future.done, 5)
    assert not future.result().success and "fault.rotor is 0" in future.result().message
    assert fm.set_parameters([Parameter("fault.rotor", value=4), Parameter("fault.time", value=100.0)])[0].successful
    future = inject.call_async(Trigger.Request())
    assert rs.spin_until(ex, future.done, 5) and future.result().success
    run_ticks(ex, fake, range(2, 4))
    # "at the next tick": the next state processed (tick 2's) sets tick 3
    assert fake.health()[2 * NS][3] == 1.0
    assert fake.health()[3 * NS][3] == 0.0 and fake.diagnosis()[3 * NS].announced_rotor == 4
    recover = fake.create_client(Trigger, "/fault_manager/recover")
    future = recover.call_async(Trigger.Request())
    assert rs.spin_until(ex, future.done, 5) and future.result().success
    run_ticks(ex, fake, range(4, 6))
    assert fake.health()[5 * NS] == (1.0, 1.0, 1.0, 1.0) and fake.diagnosis()[5 * NS].announced_rotor == 0
    # A runtime change of the schedule re-arms it (a time already past injects at the next tick).
    assert fm.set_parameters_atomically([Parameter("fault.rotor", value=1), Parameter("fault.time", value=0.0)]
                                        ).successful
    run_ticks(ex, fake, [6])
    assert fake.health()[6 * NS][0] == 1.0 and fake.health()[7 * NS][0] == 0.0


def test_fault_manager_diagnoses_from_odometry_and_commands_only(ex, tmp_path):
    fm = fm_node(tmp_path, **{"diagnoser.announce": "diagnosed"})
    # (the rotor commands wait in its inbox, a node no executor spins: they wake nobody)
    topics = {s.topic_name for s in fm.subscriptions} | {s.topic_name for s in fm._inbox.subscriptions}
    # The simulator status only says whether the run goes on (for the silent-plant watchdog).
    assert topics - {"/clock", "/parameter_events"} == {TOPICS["odom"].name, TOPICS["rotor_cmd"].name,
                                                         TOPICS["sim_status"].name}
    fm.destroy_node()


def test_fault_manager_diagnosed_mode_detects_a_rotor_from_fake_flight(ex, tmp_path):
    """Hover with constant commands in a real Plant; M1 dies at tick 10; only odometry is sent."""
    fake = add(ex, FakeLoop())
    fm = add(ex, fm_node(tmp_path, **{"diagnoser.announce": "diagnosed", "fault.rotor": 1, "fault.time": 10 * T}))
    assert rs.spin_until(ex, lambda: fake.count_subscribers(TOPICS["odom"].name) > 0, 10)
    sc = fm.scenario
    plant = Plant(sc.vehicle, sc.rotors, np.zeros(12))
    cmd = np.full(4, sc.vehicle.hover_thrust / 4)
    for k in range(30):
        fake.tick(k, state=plant.state[0].copy(), command=cmd)
        assert rs.spin_until(ex, lambda k=k: k * NS in fake.health(), 5)
        plant.set_health(np.asarray(fake.health()[k * NS]))  # the injector's truth drives the plant ...
        for _ in range(2):
            plant.step(cmd, sc.plant_step)
    diag = fake.diagnosis()  # ... the diagnoser only saw the odometry and the commands
    first = min(s for s, d in diag.items() if d.announced_rotor)
    assert diag[first].announced_rotor == 1 and diag[first].announce_mode == "diagnosed"
    # announced one tick after the detection (tick k's state sets tick k+1's diagnosis)
    latency = first * 1e-9 - 10 * T - T
    assert 0 < latency <= fm.params.diagnoser.latency_bound(T) + 1e-12
    # The latched status is its own topic: it may arrive after the tick's health and diagnosis.
    def detected():
        return [r for r in (cv.record_from_message(m, FaultStatusRecord) for m in fake.received["fault_status"])
                if r.detected_rotor]

    assert rs.spin_until(ex, lambda: bool(detected()), 5), "no fault status with a detection"
    fs = detected()[-1]
    assert fs.detected_rotor == 1 and fs.detection_latency == pytest.approx(latency) and fs.false_alarms == 0
    assert fs.evidence_loss >= 0.45 and len(fs.evidence_residual) == 3


def test_sim_status_record_is_what_the_runner_reads():
    rec = SimStatusRecord(stamp_ns=NS, state="ended", reason="completed", tick=1)
    assert cv.record_from_message(cv.record_message(rec)) == rec


def clock_readers(node) -> set[str]:
    return {i.node_name for i in node.get_subscriptions_info_by_topic("/clock")}


def test_follower_takes_sim_time_from_the_states_it_accepts(ex, tmp_path):
    """Session 13: in sim time the follower does not read /clock (one reader and one callback fewer
    per tick); its clock is the stamp of the newest state it accepted, as the plant's /clock after
    that state would set it. A refused state (non-finite) does not move it."""
    plant = add(ex, FakePlant())
    follower, sc = follower_node(tmp_path)
    add(ex, follower)
    assert rs.spin_until(ex, lambda: plant.count_subscribers(TOPICS["odom"].name) > 0
                         and follower.count_publishers(TOPICS["diagnosis"].name) > 0, 10)
    assert follower.get_parameter("use_sim_time").value is True
    assert "path_follower" not in clock_readers(plant)
    x = hover_state(sc)
    for k in range(3):
        plant.send(x, k * NS, announced=0)
        assert rs.spin_until(ex, lambda k=k: k * NS in plant.commands(), 5)
        assert follower.get_clock().now().nanoseconds == k * NS
    bad = x.copy()
    bad[0] = math.nan
    plant.send(bad, 3 * NS, announced=0)
    assert rs.spin_until(ex, lambda: follower.refused == 1, 5)
    assert follower.get_clock().now().nanoseconds == 2 * NS


def test_fault_manager_takes_sim_time_from_the_states_it_accepts(ex, tmp_path):
    """As the follower (above): no /clock reader, the clock at the newest accepted state's stamp."""
    loop = add(ex, FakeLoop())
    fm = add(ex, fm_node(tmp_path))
    assert rs.spin_until(ex, lambda: loop.count_subscribers(TOPICS["odom"].name) > 0, 10)
    assert fm.get_parameter("use_sim_time").value is True
    assert "fault_manager" not in clock_readers(loop)
    run_ticks(ex, loop, range(3))
    assert fm.get_clock().now().nanoseconds == 2 * NS
    bad = np.zeros(12)
    bad[3] = math.inf
    loop.tick(3, state=bad)
    assert rs.spin_until(ex, lambda: fm.dropped == 1, 5)
    assert fm.get_clock().now().nanoseconds == 2 * NS


def test_stamp_clock_takes_over_only_in_sim_time_and_clocks_attached_later_agree(ex):
    """A wall-time node keeps its clock (StampClock inactive, advance does nothing); in sim time
    the /clock reader goes, and a ROS clock attached after an advance starts at that time, as
    rclpy's own time source would start it from the last /clock sample."""
    from ftquad_msgs_py.sim_clock import StampClock
    from rclpy.clock import ROSClock
    from rclpy.node import Node

    wall = add(ex, Node("wall_node"))
    wall_clock = StampClock(wall)
    wall_clock.advance(5 * NS)
    assert not wall_clock.active and wall.get_clock().now().nanoseconds > 10**18
    sim = add(ex, Node("sim_node", parameter_overrides=[Parameter("use_sim_time", value=True)]))
    assert "sim_node" in clock_readers(sim)
    stamp_clock = StampClock(sim)
    assert stamp_clock.active and "sim_node" not in clock_readers(sim)
    stamp_clock.advance(7 * NS)
    assert sim.get_clock().now().nanoseconds == 7 * NS
    later = ROSClock()
    sim._time_source.attach_clock(later)
    assert later.now().nanoseconds == 7 * NS
    stamp_clock.advance(8 * NS)
    assert later.now().nanoseconds == sim.get_clock().now().nanoseconds == 8 * NS
