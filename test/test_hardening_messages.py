"""Hardening of subscribed messages: each node against fake peers that send malformed messages.

(a) plant_simulator ← /ftquad/rotor_cmd with NaN/Inf effort, wrong lengths, wrong/unknown/extra/
    repeated rotor names, stamps that answer no pending tick: dropped with a throttled warning,
    never integrated; lockstep goes on with the valid command and the state is bit-identical to
    the core's Plant fed only the valid commands.
(b) path_follower ← /ftquad/odom with NaN/Inf fields, zero/non-unit/NaN quaternions, past and
    far-future stamps: dropped (a holding status says why) with a throttled warning; nothing
    non-finite is published and rotor commands stay within rotors.thrust_min/max.
(c) fault_manager ← malformed odometry and rotor commands: no crash, no false announcement.
"""

from __future__ import annotations

import dataclasses
import math

import _ros_support as rs
import numpy as np
import pytest
from _ros_support import add, all_throttled, spy
from ftquad_control.headless import build_follower
from ftquad_control.nodes.path_follower_node import MAX_STAMP_JUMP_NS, PathFollowerNode
from ftquad_control.scenario import load_params_file, validate
from ftquad_msgs_py.records import FaultStatusRecord, RotorHealthRecord
from ftquad_msgs_py.topics import ROTOR_NAMES, TOPICS
from ftquad_sim.nodes.fault_manager_node import FaultManagerNode
from ftquad_sim.nodes.plant_simulator_node import PlantSimulatorNode
from ftquad_sim.plant import Plant

from ftquad_msgs_py import converters as cv

T = 0.002
NS = 2_000_000
POISON = 29.0  # N: a thrust that would visibly change the state if a bad command were integrated




def finite_record(record) -> bool:
    for f in dataclasses.fields(record):
        value = getattr(record, f.name)
        values = value if isinstance(value, tuple) else (value,)
        if any(isinstance(v, float) and not math.isfinite(v) for v in values):
            return False
    return True


# --- (a) plant simulator ------------------------------------------------------------------

def bad_rotor_commands(stamp: int) -> list[tuple[str, object]]:
    """(label, JointState) pairs that the plant must drop when tick ``stamp`` is pending."""
    out = []

    def msg(effort, names=ROTOR_NAMES, s=stamp):
        m = cv.rotor_message([POISON] * 4, s)
        m.name = list(names)
        m.effort = [float(v) for v in effort]
        return m

    out.append(("nan effort", msg([POISON, math.nan, POISON, POISON])))
    out.append(("inf effort", msg([POISON, POISON, math.inf, POISON])))
    out.append(("-inf effort", msg([-math.inf, POISON, POISON, POISON])))
    out.append(("3 names, 3 efforts", msg([POISON] * 3, ROTOR_NAMES[:3])))
    out.append(("4 names, 3 efforts", msg([POISON] * 3)))
    out.append(("4 names, 5 efforts", msg([POISON] * 5)))
    out.append(("no names, no efforts", msg([], [])))
    out.append(("unknown name", msg([POISON] * 4, ["m1", "m2", "m3", "rotor4"])))
    out.append(("extra name", msg([POISON] * 5, [*ROTOR_NAMES, "m5"])))
    out.append(("repeated name", msg([POISON] * 5, [*ROTOR_NAMES, "m1"])))
    out.append(("future tick", msg([POISON] * 4, s=stamp + NS)))
    out.append(("far future", msg([POISON] * 4, s=stamp + 1000 * NS)))
    out.append(("off-grid stamp", msg([POISON] * 4, s=stamp + 1)))
    if stamp >= 3 * NS:
        out.append(("past tick", msg([POISON] * 4, s=stamp - 3 * NS)))
    return out


def bad_healths(stamp: int) -> list:
    """Rotor health records the plant must drop: NaN, out of [0, 1], wrong count, a future tick."""
    out = [cv.record_message(RotorHealthRecord(stamp_ns=stamp, health=h))
           for h in [(math.nan, 1.0, 1.0, 1.0), (1.0, 1.5, 1.0, 1.0), (1.0, 1.0, -0.1, 1.0), (0.0, 1.0, 1.0),
                     (1.0, 1.0, 1.0, math.inf)]]
    out.append(cv.record_message(RotorHealthRecord(stamp_ns=stamp + NS, health=(0.0, 1.0, 1.0, 1.0))))
    return out


class HostileController(rs.Probe):
    """For every odometry stamp: first every bad command, then the valid one (and the health)."""

    def __init__(self, thrusts):
        super().__init__(["odom", "ground_truth", "sim_status"], name="hostile_peers")
        self.thrusts = np.asarray(thrusts, float)
        self.cmd_pub = self.publisher("rotor_cmd")
        self.health_pub = self.publisher("rotor_health")
        self.create_subscription(TOPICS["odom"].msg_type, TOPICS["odom"].name, self._on_odom, TOPICS["odom"].qos)
        self.bad_sent = 0

    def _on_odom(self, msg):
        stamp = cv.ns_from_time(msg.header.stamp)
        for _, bad in bad_rotor_commands(stamp):
            self.cmd_pub.publish(bad)
            self.bad_sent += 1
        for bad in bad_healths(stamp):
            self.health_pub.publish(bad)
            self.bad_sent += 1
        self.health_pub.publish(cv.record_message(RotorHealthRecord(stamp_ns=stamp, health=(1.0,) * 4)))
        self.cmd_pub.publish(cv.rotor_message(self.thrusts, stamp))


def test_plant_drops_bad_rotor_commands_and_integrates_only_the_valid_one(ex, tmp_path):
    thrusts = [11.5, 10.5, 11.0, 11.2]
    peers = add(ex, HostileController(thrusts))
    params = rs.write_params(tmp_path, {"sim.duration": 0.02})
    plant = PlantSimulatorNode(cli_args=rs.node_args(params, sim_time=False), start_parameter_services=False)
    log = spy(plant)
    add(ex, plant)
    assert rs.spin_until(ex, lambda: plant.done, 30)
    rs.spin_for(ex, 0.1)
    assert plant.reason == "completed" and plant.tick == 10, plant.detail
    assert np.all(np.isfinite(plant.plant.state))
    # The same run with only the valid commands in the core's Plant: bit for bit.
    sc = validate(load_params_file(params)).scenario
    ref = Plant(sc.vehicle, sc.rotors, sc.initial_state, sc.noise)
    for _ in range(10 * 2):
        ref.step(np.array(thrusts), sc.plant_step)
    assert np.array_equal(plant.plant.state, ref.state)
    truth = {cv.ns_from_time(m.header.stamp): m for m in peers.received["ground_truth"]}
    p = truth[10 * NS].pose.pose.position
    assert (p.x, p.y, p.z) == tuple(ref.state[0, 6:9])
    # Every bad command was noticed (each class at least once) with a throttled warning.
    assert plant.warned_bad_messages >= (len(bad_rotor_commands(5 * NS)) + len(bad_healths(0))) * 5
    assert all_throttled(log.warnings("/ftquad/rotor_cmd")) and all_throttled(log.warnings("/ftquad/rotor_health"))
    assert not [c for c in log.calls if "rotor health from" in c[1]]  # the health never changed
    assert not [c for c in log.calls if c[0] == "error"]


@pytest.mark.parametrize("label", ["nan effort", "unknown name", "future tick"])
def test_plant_waits_when_only_bad_commands_arrive_then_continues(ex, tmp_path, label):
    """A tick answered only by bad commands is not advanced; the valid one releases it."""
    peers = add(ex, rs.Probe(["odom"], name="slow_peers"))
    cmd_pub, health_pub = peers.publisher("rotor_cmd"), peers.publisher("rotor_health")
    params = rs.write_params(tmp_path, {"sim.duration": 0.004, "lockstep.resend_period": 0.1})
    plant = PlantSimulatorNode(cli_args=rs.node_args(params, sim_time=False), start_parameter_services=False)
    add(ex, plant)
    assert rs.spin_until(ex, lambda: plant.state == "running" and peers.received["odom"], 10)
    health_pub.publish(cv.record_message(RotorHealthRecord(stamp_ns=0, health=(1.0,) * 4)))
    cmd_pub.publish(dict(bad_rotor_commands(0))[label])
    rs.spin_for(ex, 0.3)
    assert plant.tick == 0 and not plant.done and plant.warned_bad_messages >= 1
    cmd_pub.publish(cv.rotor_message([11.0] * 4, 0))
    assert rs.spin_until(ex, lambda: plant.tick == 1, 5)
    assert np.all(np.isfinite(plant.plant.state))


def test_paced_plant_drops_non_finite_commands_and_holds_the_last_valid_one(ex, tmp_path):
    peers = add(ex, rs.Probe(["odom"], name="paced_peers"))
    cmd_pub = peers.publisher("rotor_cmd")
    params = rs.write_params(tmp_path, {"sim.lockstep": False, "sim.real_time_factor": 1.0, "sim.duration": 0.1})
    plant = PlantSimulatorNode(cli_args=rs.node_args(params, sim_time=False), start_parameter_services=False)
    add(ex, plant)
    assert rs.spin_until(ex, lambda: plant.state == "running", 10)
    cmd_pub.publish(cv.rotor_message([11.0] * 4, 0))
    assert rs.spin_until(ex, lambda: plant._latest_command is not None, 5)
    for _, bad in bad_rotor_commands(0)[:10]:
        cmd_pub.publish(bad)
    assert rs.spin_until(ex, lambda: plant.done, 10)
    assert plant.reason == "completed", plant.detail
    assert np.array_equal(plant._latest_command, np.full(4, 11.0)) and plant.warned_bad_messages >= 10
    assert np.all(np.isfinite(plant.plant.state))


# --- (b) path follower --------------------------------------------------------------------

class FakePlant(rs.Probe):
    def __init__(self):
        super().__init__(["rotor_cmd", "wrench_cmd", "controller_status"], name="fake_plant")
        self.odom_pub = self.publisher("odom")

    def commands(self):
        return {cv.ns_from_time(m.header.stamp): cv.rotors_from_message(m) for m in self.received["rotor_cmd"]}

    def statuses(self):
        return [cv.record_from_message(m) for m in self.received["controller_status"]]


def bad_odometry(state: np.ndarray, stamp: int) -> list[tuple[str, object]]:
    out = []
    for label, index, value in [("nan roll rate", 3, math.nan), ("inf x", 6, math.inf), ("-inf z", 8, -math.inf),
                                ("nan yaw", 2, math.nan)]:
        x = state.copy()
        x[index] = value
        out.append((label, cv.odometry_from_state(x, stamp)))
    m = cv.odometry_from_state(state, stamp)
    m.twist.twist.linear.y = math.nan
    out.append(("nan body velocity", m))
    m = cv.odometry_from_state(state, stamp)
    m.pose.pose.position.y = math.inf
    out.append(("inf position", m))
    for label, q in [("zero quaternion", (0.0, 0.0, 0.0, 0.0)), ("quaternion of norm 2", (0.0, 0.0, 0.0, 2.0)),
                     ("quaternion of norm 0.9", (0.0, 0.0, 0.3, 0.8)), ("nan quaternion", (math.nan, 0.0, 0.0, 1.0)),
                     ("inf quaternion", (0.0, math.inf, 0.0, 1.0))]:
        m = cv.odometry_from_state(state, stamp)
        o = m.pose.pose.orientation
        o.x, o.y, o.z, o.w = q
        out.append((label, m))
    return out


def limited_follower(tmp_path):
    """A follower answering every state at once, rotor thrust limited to [0, 30] N; and its scenario."""
    overrides = {"fault.rotor": 0, "lockstep.wait_for_fault_manager": False, "rotors.limited": True,
                 "rotors.thrust_min": 0.0, "rotors.thrust_max": 30.0}
    params = rs.write_params(tmp_path, overrides, base="midflight_fault.yaml")
    node = PathFollowerNode(cli_args=rs.node_args(params), start_parameter_services=False)
    sc = validate(load_params_file(params)).scenario
    assert (sc.rotors.thrust_min, sc.rotors.thrust_max) == (0.0, 30.0)
    return node, sc


def test_follower_drops_bad_odometry_and_never_publishes_non_finite_or_out_of_limit_commands(ex, tmp_path):
    fake = add(ex, FakePlant())
    node, sc = limited_follower(tmp_path)
    log = spy(node)
    add(ex, node)
    assert rs.spin_until(ex, lambda: fake.count_subscribers(TOPICS["odom"].name) > 0, 10)
    reference = build_follower(sc)
    yaw = float(sc.initial_state[2])
    x0 = sc.initial_state.copy()
    x0[7] += 1.5  # far from the path: the law asks for more than the rotors give
    x0[4] = 2.0
    valid = [x0, x0 + 0.01, x0 + 0.02]
    expected = {}

    def answered(stamp):
        return rs.spin_until(ex, lambda: stamp in fake.commands(), 5)

    def send_valid(k):
        nonlocal yaw
        fake.odom_pub.publish(cv.odometry_from_state(valid[k], k * NS))
        state = cv.state_from_odometry(cv.odometry_from_state(valid[k], k * NS), yaw)
        expected[k * NS] = reference.step(state[None]).rotor_thrusts[0]
        yaw = float(state[2])
        assert answered(k * NS)

    send_valid(0)
    labels = []
    for label, msg in bad_odometry(valid[1], NS):  # bad messages with the next tick's stamp ...
        fake.odom_pub.publish(msg)
        labels.append(label)
    n_bad = len(labels)
    assert rs.spin_until(ex, lambda: sum(s.holding for s in fake.statuses()) >= n_bad, 5)
    assert NS not in fake.commands() and node.steps == 1
    send_valid(1)  # ... do not claim the stamp: the valid state for it is still answered
    # A state from the past and one from the far future: dropped, not stepped.
    fake.odom_pub.publish(cv.odometry_from_state(valid[2], 0))
    fake.odom_pub.publish(cv.odometry_from_state(valid[2], NS + MAX_STAMP_JUMP_NS + NS))
    fake.odom_pub.publish(cv.odometry_from_state(valid[2], 10**6 * NS))
    rs.spin_for(ex, 0.3)
    assert node.steps == 2 and set(fake.commands()) == {0, NS}
    send_valid(2)  # and the far-future stamp did not lock out the next genuine tick
    assert node.steps == 3 and node.refused == n_bad + 3
    # The controller state was never touched by the bad messages: same commands as the core's.
    for stamp, thrusts in expected.items():
        assert np.array_equal(fake.commands()[stamp], thrusts)
    # Nothing non-finite anywhere; rotor commands within the limits (and the limits were needed).
    rs.spin_for(ex, 0.1)
    for m in fake.received["rotor_cmd"]:
        f = cv.rotors_from_message(m)
        assert np.all(np.isfinite(f)) and np.all((f >= 0.0) & (f <= 30.0))
    assert any(np.any(f == 30.0) or np.any(f == 0.0) for f in fake.commands().values())
    for m in fake.received["wrench_cmd"]:
        assert np.all(np.isfinite(cv.wrench_from_message(m)))
    statuses = fake.statuses()
    assert all(finite_record(s) for s in statuses)
    holding = [s for s in statuses if s.holding]
    assert len(holding) == n_bad
    assert any("non-finite" in s.note for s in holding) and any("unit quaternion" in s.note for s in holding)
    assert all_throttled(log.warnings("no command sent"))
    assert all_throttled(log.warnings("older than the last one")) and all_throttled(log.warnings("far future"))
    assert not [c for c in log.calls if c[0] == "error"]


def test_follower_never_publishes_non_finite_for_huge_finite_odometry(ex, tmp_path):
    fake = add(ex, FakePlant())
    node, sc = limited_follower(tmp_path)
    add(ex, node)
    assert rs.spin_until(ex, lambda: fake.count_subscribers(TOPICS["odom"].name) > 0, 10)
    for k, (index, value) in enumerate([(6, 1e200), (7, -1e300), (3, 1e150), (11, 1e250), (8, 1e308)]):
        x = sc.initial_state.copy()
        x[index] = value
        fake.odom_pub.publish(cv.odometry_from_state(x, k * NS))
        assert rs.spin_until(ex, lambda k=k: any(s.stamp_ns == k * NS for s in fake.statuses()), 5)
    rs.spin_for(ex, 0.1)
    assert all(finite_record(s) for s in fake.statuses())
    # Unboundedly far from the path: refused, with the largest finite error (the plant ends the run as diverged).
    far = [s for s in fake.statuses() if s.stamp_ns in (0, NS, 4 * NS)]
    assert far and all(s.holding and s.transversal_error == np.finfo(float).max for s in far)
    assert {0, NS, 4 * NS}.isdisjoint(fake.commands())
    for m in fake.received["rotor_cmd"]:
        f = cv.rotors_from_message(m)
        assert np.all(np.isfinite(f)) and np.all((f >= 0.0) & (f <= 30.0))
    for m in fake.received["wrench_cmd"]:
        assert np.all(np.isfinite(cv.wrench_from_message(m)))


def test_follower_in_lockstep_answers_the_valid_state_after_a_bad_one_with_its_stamp(ex, tmp_path):
    from ftquad_msgs_py.records import DiagnosisRecord

    fake = add(ex, FakePlant())
    diag_pub = fake.publisher("diagnosis")
    params = rs.write_params(tmp_path, {"fault.rotor": 0}, base="midflight_fault.yaml")
    node = PathFollowerNode(cli_args=rs.node_args(params), start_parameter_services=False)
    sc = validate(load_params_file(params)).scenario
    add(ex, node)
    assert rs.spin_until(ex, lambda: fake.count_subscribers(TOPICS["odom"].name) > 0
                         and node.count_publishers(TOPICS["diagnosis"].name) > 0, 10)
    x = sc.initial_state.copy()
    for _, msg in bad_odometry(x, 0)[:3]:
        fake.odom_pub.publish(msg)
    diag_pub.publish(cv.record_message(DiagnosisRecord(stamp_ns=0)))
    rs.spin_for(ex, 0.2)
    assert not fake.commands()
    fake.odom_pub.publish(cv.odometry_from_state(x, 0))
    assert rs.spin_until(ex, lambda: 0 in fake.commands(), 5)
    assert np.all(np.isfinite(fake.commands()[0])) and node.steps == 1


# --- (c) fault manager --------------------------------------------------------------------

class HostileLoop(rs.Probe):
    """Sends malformed commands and odometry before each valid tick."""

    def __init__(self):
        super().__init__(["rotor_health", "diagnosis", "fault_status"], name="hostile_loop")
        self.odom_pub = self.publisher("odom")
        self.cmd_pub = self.publisher("rotor_cmd")

    def tick(self, k, state, command):
        if k > 0:
            for _, bad in bad_rotor_commands((k - 1) * NS)[:10]:  # the malformed ones (not the stamp tests)
                self.cmd_pub.publish(bad)
            self.cmd_pub.publish(cv.rotor_message(command, (k - 1) * NS))
        for _, bad in bad_odometry(state, k * NS):
            self.odom_pub.publish(bad)
        wrong = cv.odometry_from_state(state, k * NS)
        wrong.header.frame_id = "map"
        self.odom_pub.publish(wrong)
        self.odom_pub.publish(cv.odometry_from_state(state, k * NS))

    def diagnosis(self):
        return {r.stamp_ns: r for r in map(cv.record_from_message, self.received["diagnosis"])}


def test_fault_manager_survives_malformed_inputs_without_false_announcement(ex, tmp_path):
    fake = add(ex, HostileLoop())
    params = rs.write_params(tmp_path, {"diagnoser.announce": "diagnosed", "fault.rotor": 0})
    fm = FaultManagerNode(cli_args=rs.node_args(params), start_parameter_services=False)
    log = spy(fm)
    add(ex, fm)
    assert rs.spin_until(ex, lambda: fake.count_subscribers(TOPICS["odom"].name) > 0, 10)
    sc = fm.scenario
    plant = Plant(sc.vehicle, sc.rotors, np.zeros(12))
    cmd = np.full(4, sc.vehicle.hover_thrust / 4)
    ticks = 40
    for k in range(ticks):
        fake.tick(k, plant.state[0].copy(), cmd)
        assert rs.spin_until(ex, lambda k=k: (k + 1) * NS in fake.diagnosis(), 5), f"tick {k} not answered"
        for _ in range(2):
            plant.step(cmd, sc.plant_step)
    diag = fake.diagnosis()
    assert fm.processed == ticks and fm.dropped >= ticks * 12
    assert all(d.announced_rotor == 0 for d in diag.values())
    assert all(finite_record(d) for d in diag.values())
    fs = cv.record_from_message(fake.received["fault_status"][-1], FaultStatusRecord)
    assert fs.false_alarms == 0 and fs.detected_rotor == 0 and fs.announced_rotor == 0
    assert all_throttled(log.warnings("ignoring"))
    assert not log.warnings("residual window restarts")  # every valid command was used
