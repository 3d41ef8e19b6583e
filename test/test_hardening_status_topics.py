"""Hardening of the status topics: malformed records into the nodes that act on them.

(a) path_follower ← /ftquad/diagnosis with a wrong status name, garbage values, NaN/Inf numbers,
    announced_rotor 7 or −1, NUL characters, missing or repeated keys, stamps in the past or the
    future, an empty DiagnosticArray: dropped with a throttled warning, never a mode switch; the
    next valid diagnosis is honoured (lockstep and answering at once).
(b) path_follower ← /ftquad/sim_status with the same classes of garbage: never taken as the end
    of the run (the stale-odometry watchdog keeps watching); a valid "ended" still is.
(c) plant_simulator ← /ftquad/controller_status: garbage that looks like a divergence report
    (transversal_error inf, NaN, 1e3 with a malformed field or stamp) never ends the run; the valid
    report that follows does, at its tick.

NUL characters: rclpy cuts a string at its first NUL when it converts the message for DDS, so a
NUL never crosses the wire; the receiver sees the prefix ("\\x002" arrives as ""). The tests send
such values over DDS, and also hand a message holding a NUL straight to the callback.
"""

from __future__ import annotations

import dataclasses

import _ros_support as rs
from _ros_support import add
from diagnostic_msgs.msg import DiagnosticArray, KeyValue
from ftquad_control.nodes.path_follower_node import MAX_STAMP_JUMP_NS, PathFollowerNode
from ftquad_control.scenario import load_params_file, validate
from ftquad_msgs_py.records import ControllerStatusRecord, DiagnosisRecord, SimStatusRecord
from ftquad_msgs_py.topics import TOPICS
from ftquad_sim.nodes.plant_simulator_node import PlantSimulatorNode
from std_srvs.srv import Trigger

from ftquad_msgs_py import converters as cv

NS = 2_000_000  # one control period (T = 2 ms), ns
FAR = 10**6 * NS  # far future: 2000 s




# --- malformed records ----------------------------------------------------------------------

def edited(record, name: str | None = None, keep=None, extra=(), **raw) -> DiagnosticArray:
    """``record_message(record)`` with key values replaced by raw text, the status renamed, only
    the keys in ``keep`` left, and ``extra`` (key, value) pairs appended."""
    msg = cv.record_message(record)
    status = msg.status[0]
    if name is not None:
        status.name = name
    values = list(status.values)
    for kv in values:
        if kv.key in raw:
            kv.value = raw.pop(kv.key)
    assert not raw, f"not keys of {type(record).__name__}: {sorted(raw)}"
    if keep is not None:
        values = [kv for kv in values if kv.key in keep]
    status.values = values + [KeyValue(key=k, value=v) for k, v in extra]
    return msg


def empty(stamp: int) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = cv.time_from_ns(stamp)
    return msg


def doubled(record) -> DiagnosticArray:
    msg = cv.record_message(record)
    msg.status = [msg.status[0], cv.record_message(record).status[0]]
    return msg


def common_garbage(record, key: str, other: str) -> list[tuple[str, DiagnosticArray]]:
    """The classes every record topic must drop; ``key`` is the field the node acts on."""
    return [
        ("empty DiagnosticArray", empty(record.stamp_ns)),
        ("two statuses", doubled(record)),
        ("unknown status name", edited(record, name="someone/else")),
        ("another record's name", edited(record, name=other)),
        ("NUL in the status name (arrives as '')", edited(record, name="\x00" + record.NAME)),
        ("missing keys", edited(record, keep={key})),
        ("repeated key", edited(record, extra=[(key, str(getattr(record, key)))])),
    ]


def bad_diagnoses(stamp: int) -> list[tuple[str, DiagnosticArray]]:
    """Diagnoses announcing M2 for ``stamp`` that the follower must drop."""
    r = DiagnosisRecord(stamp_ns=stamp, announced_rotor=2, announced_time=stamp * 1e-9, announce_mode="diagnosed",
                        best_rotor=2, loss_estimate=1.0, match=0.9, significance=12.0, persistence=3)
    return common_garbage(r, "announced_rotor", ControllerStatusRecord.NAME) + [
        ("garbage rotor", edited(r, announced_rotor="two")),
        ("rotor 2.0", edited(r, announced_rotor="2.0")),
        ("rotor 7", edited(r, announced_rotor="7")),
        ("rotor -1", edited(r, announced_rotor="-1")),
        ("best rotor 9", edited(r, best_rotor="9")),
        ("unknown announce mode", edited(r, announce_mode="bogus")),
        ("NaN loss estimate", edited(r, loss_estimate="nan")),
        ("Inf significance", edited(r, significance="inf")),
        ("-Inf match", edited(r, match="-inf")),
        ("NaN announced time", edited(r, announced_time="nan")),
        ("garbage persistence", edited(r, persistence="3.5")),
        ("NUL before the rotor (arrives as '')", edited(r, announced_rotor="\x002")),
    ]


def bad_sim_statuses(stamp: int) -> list[tuple[str, DiagnosticArray]]:
    """Sim statuses saying the run ended at ``stamp`` that the follower must drop."""
    r = SimStatusRecord(stamp_ns=stamp, state="ended", reason="completed", detail="ran the whole scenario",
                        tick=stamp // NS, sim_time=stamp * 1e-9, wall_time=0.5, real_time_factor=1.0, lockstep=False)
    return common_garbage(r, "state", DiagnosisRecord.NAME) + [
        ("state ENDED", edited(r, state="ENDED")),
        ("state finished", edited(r, state="finished")),
        ("NUL before the state (arrives as '')", edited(r, state="\x00ended")),
        ("ended without a reason", edited(r, reason="")),
        ("NaN sim time", edited(r, sim_time="nan")),
        ("Inf wall time", edited(r, wall_time="inf")),
        ("-Inf real-time factor", edited(r, real_time_factor="-inf")),
        ("garbage tick", edited(r, tick="x")),
        ("negative tick", edited(r, tick="-1")),
        ("garbage lockstep flag", edited(r, lockstep="yes")),
    ]


def bad_controller_statuses(stamp: int, lockstep: bool = True) -> list[tuple[str, DiagnosticArray]]:
    """Controller statuses for ``stamp`` that look like a divergence report; the plant must drop them.

    In lockstep the plant is at tick ``stamp`` when they arrive (the test sends the command after
    them): the next tick answers nothing yet. A paced plant runs ahead of its follower, so there
    only an off-grid or far-future stamp is wrong."""
    r = ControllerStatusRecord(stamp_ns=stamp, transversal_error=1000.0, speed=0.3, arc_length=1.0, lam=1.0, det=1.0)
    out = common_garbage(r, "transversal_error", DiagnosisRecord.NAME) + [
        ("transversal error inf", edited(r, transversal_error="inf")),
        ("transversal error nan", edited(r, transversal_error="nan")),
        ("transversal error -1e3", edited(r, transversal_error="-1000.0")),
        ("transversal error 1e3m", edited(r, transversal_error="1e3m")),
        ("NUL in the error (arrives as '')", edited(r, transversal_error="\x001000.0")),
        # Not here: a NaN speed or λ* next to a finite error. The follower publishes those when the
        # projection fails (far off the path, exactly when a divergence report matters).
        ("mode 7", edited(r, mode="7")),
        ("mode -1", edited(r, mode="-1")),
        ("three saturation flags", edited(r, saturated="false,false,true")),
        ("garbage holding flag", edited(r, holding="yes")),
        ("far future", cv.record_message(ControllerStatusRecord(stamp_ns=stamp + FAR, transversal_error=1e3))),
        ("off-grid stamp", cv.record_message(ControllerStatusRecord(stamp_ns=stamp + 1, transversal_error=1e3))),
    ]
    if lockstep:
        out.append(("next tick", cv.record_message(ControllerStatusRecord(stamp_ns=stamp + NS, transversal_error=1e3))))
    return out


def test_the_garbage_really_is_garbage():
    """Each malformed message differs from a valid one in the way its label says (the test data
    cannot silently become valid); the decoder itself refuses only part of it."""
    for stamp in (0, 5 * NS):
        for batch in (bad_diagnoses(stamp), bad_sim_statuses(stamp), bad_controller_statuses(stamp)):
            labels = [label for label, _ in batch]
            assert len(labels) == len(set(labels))
    refused_by_decoder = 0
    for _, msg in bad_controller_statuses(5 * NS):
        try:
            cv.record_from_message(msg, ControllerStatusRecord)
        except cv.ConversionError:
            refused_by_decoder += 1
    # inf/NaN/negative errors, missing/repeated keys and every stamp decode fine: the node must check.
    assert 0 < refused_by_decoder < len(bad_controller_statuses(5 * NS)) - 8


# --- (a), (b) path follower -----------------------------------------------------------------

class FakeLoop(rs.Probe):
    """The plant and the fault manager as seen by the follower."""

    def __init__(self):
        super().__init__(["rotor_cmd", "controller_status"], name="fake_loop")
        self.odom_pub = self.publisher("odom")
        self.diag_pub = self.publisher("diagnosis")
        self.sim_pub = self.publisher("sim_status")

    def odom(self, state, stamp):
        self.odom_pub.publish(cv.odometry_from_state(state, stamp))

    def diagnosis(self, stamp, rotor=0):
        self.diag_pub.publish(cv.record_message(DiagnosisRecord(stamp_ns=stamp, announced_rotor=rotor)))

    def commands(self):
        return {cv.ns_from_time(m.header.stamp): cv.rotors_from_message(m) for m in self.received["rotor_cmd"]}

    def statuses(self):
        return [cv.record_from_message(m) for m in self.received["controller_status"]]

    def answered(self, stamp) -> bool:
        return stamp in self.commands() and any(s.stamp_ns == stamp and not s.holding for s in self.statuses())

    def mode_at(self, stamp):
        modes = {s.mode for s in self.statuses() if s.stamp_ns == stamp and not s.holding}
        assert len(modes) == 1, f"answers for {stamp} ns: {modes}"
        return modes.pop()


def follower(ex, tmp_path, **overrides):
    params = rs.write_params(tmp_path, {"fault.rotor": 0, **overrides}, base="midflight_fault.yaml")
    node = PathFollowerNode(cli_args=rs.node_args(params), start_parameter_services=False)
    sc = validate(load_params_file(params)).scenario
    assert sc.law == "fault_tolerant"  # a genuine announcement would switch the law
    log = rs.spy(node)
    fake = add(ex, FakeLoop())
    add(ex, node)
    assert rs.spin_until(ex, lambda: fake.count_subscribers(TOPICS["odom"].name) > 0
                         and fake.count_subscribers(TOPICS["diagnosis"].name) > 0
                         and fake.count_subscribers(TOPICS["sim_status"].name) > 0, 10)
    return node, fake, sc.initial_state.copy(), log


def test_follower_in_lockstep_never_switches_on_a_bad_diagnosis_and_honours_the_next_valid_one(ex, tmp_path):
    node, fake, x, log = follower(ex, tmp_path)
    assert node.wait_diagnosis
    fake.odom(x, 0)
    fake.diagnosis(0)
    assert rs.spin_until(ex, lambda: fake.answered(0), 5) and fake.mode_at(0) == 0
    # Tick 1: only garbage answers it. Had any of it been taken as tick 1's diagnosis, the
    # follower (which waits for it) would have stepped.
    fake.odom(x, NS)
    bad = bad_diagnoses(NS)
    for _, msg in bad:
        fake.diag_pub.publish(msg)
    assert rs.spin_until(ex, lambda: node.ignored >= len(bad), 5)
    rs.spin_for(ex, 0.2)
    assert NS not in fake.commands() and node.steps == 1 and node.ignored == len(bad)
    fake.diagnosis(NS)  # the valid one is honoured
    assert rs.spin_until(ex, lambda: fake.answered(NS), 5) and fake.mode_at(NS) == 0
    # Stamps no diagnosis can have: before the last answered, three ticks ahead (the fault manager sets
    # tick k+1's from tick k's state, so two ahead is the most), far ahead.
    for stamp in (0, 4 * NS, FAR):
        fake.diagnosis(stamp, rotor=2)
    fake.odom(x, 2 * NS)
    fake.diagnosis(2 * NS)
    assert rs.spin_until(ex, lambda: fake.answered(2 * NS), 5) and fake.mode_at(2 * NS) == 0
    assert node.ignored == len(bad) + 3
    # The "three ticks ahead" one was not kept for tick 4, nor taken for tick 3: tick 3 waits for its own.
    fake.odom(x, 3 * NS)
    rs.spin_for(ex, 0.2)
    assert 3 * NS not in fake.commands()
    fake.diagnosis(3 * NS, rotor=4)  # a genuine announcement still switches, at its tick
    assert rs.spin_until(ex, lambda: fake.answered(3 * NS), 5) and fake.mode_at(3 * NS) == 4
    assert node.switches == [(3 * NS * 1e-9, 4)] and node.steps == 4
    dropped = log.warnings("/ftquad/diagnosis")
    assert len(dropped) == node.ignored and rs.all_throttled(dropped)
    assert any("announced_rotor" in text and "7" in text for _, text, _ in dropped)
    assert any("missing" in text for _, text, _ in dropped) and any("nan" in text for _, text, _ in dropped)
    assert not log.errors()


def test_follower_answering_at_once_never_switches_on_a_bad_diagnosis(ex, tmp_path):
    node, fake, x, log = follower(ex, tmp_path, **{"lockstep.wait_for_fault_manager": False})
    assert not node.wait_diagnosis
    # Before any state: a diagnosis from the far future, announcing M2. Taken as the newest, it
    # would switch the law and make every genuine (older) diagnosis look stale.
    fake.diagnosis(FAR, rotor=2)
    rs.spin_for(ex, 0.1)
    fake.odom(x, 0)
    assert rs.spin_until(ex, lambda: fake.answered(0), 5) and fake.mode_at(0) == 0
    bad = bad_diagnoses(NS)
    for _, msg in bad:
        fake.diag_pub.publish(msg)
    assert rs.spin_until(ex, lambda: node.ignored >= len(bad) + 1, 5)
    fake.odom(x, NS)
    assert rs.spin_until(ex, lambda: fake.answered(NS), 5) and fake.mode_at(NS) == 0
    fake.diagnosis(NS)
    assert rs.spin_until(ex, lambda: node._latest_diagnosis is not None, 5)
    n = node.ignored
    for stamp in (0, NS + MAX_STAMP_JUMP_NS + NS, FAR):  # older than the latest; far ahead
        fake.diagnosis(stamp, rotor=2)
    assert rs.spin_until(ex, lambda: node.ignored == n + 3, 5)
    fake.odom(x, 2 * NS)
    assert rs.spin_until(ex, lambda: fake.answered(2 * NS), 5) and fake.mode_at(2 * NS) == 0
    fake.diagnosis(2 * NS, rotor=3)  # the genuine announcement is honoured at the next state
    assert rs.spin_until(ex, lambda: node._latest_diagnosis.announced_rotor == 3, 5)
    fake.odom(x, 3 * NS)
    assert rs.spin_until(ex, lambda: fake.answered(3 * NS), 5) and fake.mode_at(3 * NS) == 3
    assert node.switches == [(3 * NS * 1e-9, 3)]
    assert rs.all_throttled(log.warnings("/ftquad/diagnosis")) and not log.errors()


def test_follower_answering_at_once_holds_a_diagnosis_until_its_tick(ex, tmp_path):
    """The fault manager sets tick k+1's diagnosis from tick k's state, so a follower that does not
    wait for it can hold one stamped ahead of the state it answers: its announcement applies from its
    own tick, not before."""
    node, fake, x, log = follower(ex, tmp_path, **{"lockstep.wait_for_fault_manager": False})
    fake.odom(x, 0)
    assert rs.spin_until(ex, lambda: fake.answered(0), 5) and fake.mode_at(0) == 0
    fake.diagnosis(2 * NS, rotor=2)  # tick 2's, sent once tick 1's state was in
    assert rs.spin_until(ex, lambda: node._latest_diagnosis is not None, 5)
    fake.odom(x, NS)
    assert rs.spin_until(ex, lambda: fake.answered(NS), 5) and fake.mode_at(NS) == 0
    fake.odom(x, 2 * NS)
    assert rs.spin_until(ex, lambda: fake.answered(2 * NS), 5) and fake.mode_at(2 * NS) == 2
    assert node.switches == [(2 * NS * 1e-9, 2)] and not log.errors()


def test_follower_never_takes_a_bad_sim_status_for_the_end_of_the_run(ex, tmp_path):
    node, fake, x, log = follower(ex, tmp_path, **{"lockstep.wait_for_fault_manager": False,
                                                   "controller.stale_timeout": 0.3})
    fake.odom(x, 5 * NS)
    assert rs.spin_until(ex, lambda: fake.answered(5 * NS), 5)
    bad = bad_sim_statuses(5 * NS) + [
        ("ended before the last state answered", cv.record_message(
            SimStatusRecord(stamp_ns=0, state="ended", reason="completed"))),
        ("ended in the far future", cv.record_message(
            SimStatusRecord(stamp_ns=5 * NS + MAX_STAMP_JUMP_NS + NS, state="ended", reason="completed"))),
    ]
    for i, (label, msg) in enumerate(bad):  # one at a time: the latched publisher keeps only the last
        fake.sim_pub.publish(msg)
        assert rs.spin_until(ex, lambda i=i: node.ignored == i + 1, 5), label
    assert not node.run_ended
    # The run has not ended, so the watchdog still reports the missing odometry.
    assert rs.spin_until(ex, lambda: any("stale odometry" in s.note for s in fake.statuses()), 3)
    # A valid end is honoured: no stale report after it.
    fake.odom(x, 6 * NS)
    assert rs.spin_until(ex, lambda: fake.answered(6 * NS), 5)
    fake.sim_pub.publish(cv.record_message(SimStatusRecord(stamp_ns=6 * NS, state="ended", reason="completed",
                                                           tick=6, sim_time=0.012)))
    assert rs.spin_until(ex, lambda: node.run_ended, 5)
    # Garbage saying the run is on again does not undo it.
    for i, msg in enumerate([m for _, m in bad_sim_statuses(6 * NS)[:3]]
                            + [edited(SimStatusRecord(stamp_ns=6 * NS, state="running"), sim_time="nan")]):
        fake.sim_pub.publish(msg)
        assert rs.spin_until(ex, lambda i=i: node.ignored == len(bad) + i + 1, 5)
    n = len(fake.statuses())
    rs.spin_for(ex, 0.6)
    assert node.run_ended and len(fake.statuses()) == n
    dropped = log.warnings("/ftquad/sim_status")
    assert len(dropped) == node.ignored == len(bad) + 4 and rs.all_throttled(dropped)
    assert not log.errors()


def test_follower_refuses_nul_characters_handed_to_its_callbacks(ex, tmp_path):
    """A NUL cannot cross DDS (see the module doc); handed to the callback, it is refused too."""
    node, fake, x, log = follower(ex, tmp_path, **{"lockstep.wait_for_fault_manager": False})
    node._on_diagnosis(edited(DiagnosisRecord(stamp_ns=0, announced_rotor=2), announce_mode="injected\x00"))
    node._on_diagnosis(edited(DiagnosisRecord(stamp_ns=0, announced_rotor=2), announced_rotor="2\x00"))
    node._on_sim_status(edited(SimStatusRecord(stamp_ns=0, state="ended", reason="completed"), detail="a\x00b"))
    assert node.ignored == 3 and node._latest_diagnosis is None and not node.run_ended
    assert all("NUL" in text or "\\x00" in text for _, text, _ in log.warnings("ignoring"))


# --- (c) plant simulator --------------------------------------------------------------------

class GarbageFollower(rs.Probe):
    """The follower as a paced plant sees it: answers every odometry stamp with a command, after
    every malformed divergence report and a valid status (1 cm error) for the stamp, until tick
    ``garbage_until``."""

    def __init__(self, garbage_until: int):
        super().__init__(["odom"], name="garbage_follower")
        self.cmd_pub = self.publisher("rotor_cmd")
        self.status_pub = self.publisher("controller_status")
        self.create_subscription(TOPICS["odom"].msg_type, TOPICS["odom"].name, self._on_odom, TOPICS["odom"].qos)
        self.garbage_until = garbage_until
        self.sent_bad = 0

    def _on_odom(self, msg):
        stamp = cv.ns_from_time(msg.header.stamp)
        if stamp < self.garbage_until * NS:
            for _, bad in bad_controller_statuses(stamp, lockstep=False):
                self.status_pub.publish(bad)
                self.sent_bad += 1
        self.status_pub.publish(cv.record_message(ControllerStatusRecord(stamp_ns=stamp, transversal_error=0.01)))
        self.cmd_pub.publish(cv.rotor_message([11.0] * 4, stamp))


def plant(ex, tmp_path, **overrides):
    params = rs.write_params(tmp_path, {"lockstep.wait_for_fault_manager": False, "sim.duration": 0.04, **overrides})
    node = PlantSimulatorNode(cli_args=rs.node_args(params, sim_time=False), start_parameter_services=False)
    assert node.scenario.divergence_distance < 1000.0
    log = rs.spy(node)
    add(ex, node)
    return node, log


def test_plant_never_ends_the_run_on_a_bad_controller_status_and_honours_the_valid_report(ex, tmp_path):
    peers = add(ex, rs.Probe(["odom"], name="lockstep_follower"))
    cmd_pub, status_pub = peers.publisher("rotor_cmd"), peers.publisher("controller_status")
    node, log = plant(ex, tmp_path, **{"sim.autostart": False})
    assert rs.spin_until(ex, lambda: status_pub.get_subscription_count() > 0, 10)
    # Before the run starts a divergence report answers nothing: dropped.
    status_pub.publish(cv.record_message(ControllerStatusRecord(stamp_ns=0, transversal_error=1e3)))
    assert rs.spin_until(ex, lambda: node.warned_bad_messages == 1, 5)
    assert node.state == "waiting"
    future = peers.create_client(Trigger, "/plant_simulator/start").call_async(Trigger.Request())
    assert rs.spin_until(ex, future.done, 10) and future.result().success
    expected = 1
    for k in range(9):
        assert rs.spin_until(ex, lambda k=k: any(cv.ns_from_time(m.header.stamp) == k * NS
                                                 for m in peers.received["odom"]), 5), f"tick {k} not sent"
        bad = bad_controller_statuses(k * NS)
        for _, msg in bad:
            status_pub.publish(msg)
        # At tick 3, reports of earlier ticks (valid, small errors): late, not garbage.
        late = [cv.record_message(ControllerStatusRecord(stamp_ns=j * NS, transversal_error=0.02))
                for j in range(k)] if k == 3 else []
        for msg in late:
            status_pub.publish(msg)
        error = 1000.0 if k == 8 else 0.01
        status_pub.publish(cv.record_message(ControllerStatusRecord(stamp_ns=k * NS, transversal_error=error)))
        expected += len(bad)
        assert rs.spin_until(ex, lambda k=k, n=expected: node.warned_bad_messages == n and node.done == (k == 8),
                             5), (k, node.warned_bad_messages, expected, node.detail)
        assert not node.done or k == 8, node.detail
        if not node.done:
            cmd_pub.publish(cv.rotor_message([11.0] * 4, k * NS))
    # The run ended at tick 8 on the valid report, not earlier on garbage.
    assert node.reason == "diverged" and node.tick == 8, node.detail
    assert "1e+03 m" in node.detail and "at 0.016 s" in node.detail
    dropped = log.warnings("/ftquad/controller_status")
    assert len(dropped) == node.warned_bad_messages and rs.all_throttled(dropped)
    texts = " ".join(text for _, text, _ in dropped)
    assert "inf" in texts and "nan" in texts and "missing" in texts and "no tick" in texts
    assert [c for c in log.errors() if "run ended" not in c[1]] == []


def test_paced_plant_runs_through_bad_controller_statuses_and_honours_a_late_report(ex, tmp_path):
    peers = add(ex, GarbageFollower(garbage_until=25))
    # A long run: the late report ends it; on a loaded machine the garbage may take seconds to process.
    node, log = plant(ex, tmp_path, **{"sim.lockstep": False, "sim.real_time_factor": 1.0, "sim.duration": 30.0})
    assert rs.spin_until(ex, lambda: peers.sent_bad >= 25 * len(bad_controller_statuses(0, lockstep=False))
                         and node.warned_bad_messages == peers.sent_bad, 30)
    assert node.state == "running", node.detail
    # A report of an early tick that arrives late (the paced plant is ahead) still ends the run.
    peers.status_pub.publish(cv.record_message(ControllerStatusRecord(stamp_ns=3 * NS, transversal_error=1e3)))
    # (the report waits behind the statuses queued before it: 6.8 s measured at load 4.8 since the
    # paced plant also steps in its command callbacks, issue 13; the window is not the point here)
    assert rs.spin_until(ex, lambda: node.done, 30)
    assert node.reason == "diverged" and "at 0.006 s" in node.detail and node.tick > 25
    assert rs.all_throttled(log.warnings("/ftquad/controller_status"))
    assert [c for c in log.errors() if "run ended" not in c[1]] == []


def test_plant_refuses_nul_characters_handed_to_its_callback(ex, tmp_path):
    node, _ = plant(ex, tmp_path, **{"sim.autostart": False})
    node.state = "running"  # as after the start, without sending ticks
    node._on_controller_status(edited(ControllerStatusRecord(stamp_ns=0, transversal_error=1e3), note="a\x00b"))
    node._on_controller_status(edited(ControllerStatusRecord(stamp_ns=0), transversal_error="1000.0\x00"))
    assert not node.done and node.warned_bad_messages == 2
    node._on_controller_status(cv.record_message(ControllerStatusRecord(stamp_ns=0, transversal_error=1e3)))
    assert node.done and node.reason == "diverged" and "1e+03 m" in node.detail


def test_record_problem_checks_only_the_fields_a_node_acts_on_when_told():
    far = ControllerStatusRecord(stamp_ns=NS, transversal_error=1000.0, lam=float("nan"), speed=float("nan"))
    msg = cv.record_message(far)
    record = cv.record_from_message(msg, ControllerStatusRecord)
    assert cv.record_problem(msg, record) == "speed is nan"  # every float field by default
    assert cv.record_problem(msg, record, finite=("transversal_error", "mode")) == ""  # what the plant acts on
    bad = cv.record_message(dataclasses.replace(far, transversal_error=float("inf")))
    assert cv.record_problem(bad, cv.record_from_message(bad), finite=("transversal_error",)) == \
        "transversal_error is inf"
