"""ftquad_msgs_py.cdr: the per-tick messages written and read as CDR bytes (issue 13) are the
messages the converters build, and read back to the same numbers, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from ftquad_msgs_py import cdr
from ftquad_msgs_py import converters as cv


def _states(n: int = 300):
    rng = np.random.default_rng(13)
    for _ in range(n):
        yield rng.normal(size=12) * rng.choice([1e-6, 1.0, 1e3]), int(rng.integers(0, 10**13))


def test_odometry_bytes_are_the_converters_message_and_read_back_bit_for_bit():
    for state, ns in _states():
        msg = cv.odometry_from_state(state, ns)
        assert deserialize_message(cdr.odometry_bytes(state, ns), Odometry) == msg
        view = cdr.odometry_view(serialize_message(msg))
        assert cv.ns_from_time(view.header.stamp) == ns
        for ref in (None, 0.3, 7.0):
            assert cv.state_from_odometry(view, ref).tobytes() == cv.state_from_odometry(msg, ref).tobytes()
        assert view.twist.twist.angular.x == msg.twist.twist.angular.x


def test_a_second_reader_of_the_same_odometry_bytes_gets_the_view_already_decoded():
    """In one process the follower and the fault manager decode each state's bytes: equal bytes
    (another object, as DDS hands each subscriber its own) give the same view, still equal to the
    message's fields; other bytes are decoded afresh, and bad ones still refused."""
    first, second = _states(2)
    data = cdr.odometry_bytes(first[0], first[1])
    view = cdr.odometry_view(data)
    assert cdr.odometry_view(bytes(bytearray(data))) is view
    other = cdr.odometry_view(cdr.odometry_bytes(second[0], second[1]))
    assert other is not view and cv.ns_from_time(other.header.stamp) == second[1]
    msg = cv.odometry_from_state(second[0], second[1])
    assert cv.state_from_odometry(other).tobytes() == cv.state_from_odometry(msg).tobytes()
    assert cv.state_from_odometry(cdr.odometry_view(data)).tobytes() == cv.state_from_odometry(view).tobytes()
    with pytest.raises(cv.ConversionError):
        cdr.odometry_view(data[:100])


def test_rotor_bytes_are_the_converters_message_and_any_joint_state_reads_back():
    for state, ns in _states():
        thrusts = state[:4]
        msg = cv.rotor_message(thrusts, ns)
        assert deserialize_message(cdr.rotor_bytes(thrusts, ns), JointState) == msg
        view = cdr.joint_state_view(serialize_message(msg))
        assert cv.rotors_from_message(view).tobytes() == cv.rotors_from_message(msg).tobytes()
    other = JointState(name=["m2", "m1", "m3", "m4", "extra"], position=[1.0, 2.0], effort=[1.0, 2.0, 3.0, 4.0, 5.0])
    other.header.frame_id = "frame"
    view = cdr.joint_state_view(serialize_message(other))
    assert view.name == list(other.name) and list(view.position) == [1.0, 2.0] and list(view.velocity) == []
    assert list(view.effort) == [1.0, 2.0, 3.0, 4.0, 5.0] and view.header.frame_id == "frame"
    with pytest.raises(cv.ConversionError, match="unexpected or repeated"):
        cv.rotors_from_message(view)  # the same checks as on a message


def test_rotor_command_reads_any_joint_state_as_the_converter_does():
    """cdr.rotor_command: the bytes rotor_bytes writes (read in one unpack) and any other JointState
    (rclpy's serialization, another frame, the names in another order) give the stamp and the thrusts
    that rclpy's deserializer + converters.rotors_from_message give, bit for bit; what breaks the
    contract raises the converter's error."""
    for state, ns in _states(100):
        thrusts = state[:4]
        for data in (cdr.rotor_bytes(thrusts, ns), cdr.rotor_bytes(thrusts, ns, frame_id="other"),
                     serialize_message(cv.rotor_message(thrusts, ns))):
            msg = deserialize_message(data, JointState)
            stamp, got = cdr.rotor_command(data)
            assert stamp == cv.ns_from_time(msg.header.stamp) == ns
            assert got.tobytes() == cv.rotors_from_message(msg).tobytes()
    shuffled = JointState(name=["m3", "m1", "m4", "m2"], effort=[3.0, 1.0, 4.0, 2.0])
    shuffled.header.stamp.sec, shuffled.header.stamp.nanosec = 7, 2_000_000
    assert cdr.rotor_command(serialize_message(shuffled))[0] == 7_002_000_000
    assert cdr.rotor_command(serialize_message(shuffled))[1].tolist() == [1.0, 2.0, 3.0, 4.0]
    assert cdr.rotor_command(shuffled)[1].tolist() == [1.0, 2.0, 3.0, 4.0]  # a message object too
    bad = JointState(name=["m1", "m2", "m3"], effort=[1.0, 2.0, 3.0])
    with pytest.raises(cv.ConversionError, match="missing entries"):
        cdr.rotor_command(serialize_message(bad))
    with pytest.raises(cv.ConversionError):
        cdr.rotor_command(cdr.rotor_bytes(np.ones(4), 0)[:-9])  # cut short


def test_clock_bytes_are_the_converters_clock_message():
    for ns in (0, 1, 999_999_999, 1_000_000_000, 2_000_000, 10**13 + 7):
        assert cdr.clock_bytes(ns) == serialize_message(cv.clock_message(ns))
        assert deserialize_message(cdr.clock_bytes(ns), Clock) == cv.clock_message(ns)


def test_a_wrong_frame_or_quaternion_is_refused_as_on_the_message():
    msg = cv.odometry_from_state(np.zeros(12), 0)
    msg.header.frame_id = "map"
    with pytest.raises(cv.ConversionError, match="frames"):
        cv.state_from_odometry(cdr.odometry_view(serialize_message(msg)))
    msg = cv.odometry_from_state(np.zeros(12), 0)
    msg.pose.pose.orientation.w = 3.0
    with pytest.raises(cv.ConversionError):
        cv.state_from_odometry(cdr.odometry_view(serialize_message(msg)))


@pytest.mark.parametrize("data", [b"", b"\x00\x01\x00\x00", b"\x07\x07\x00\x00" + bytes(100),
                                  b"\x00\x01\x00\x00" + b"\xff" * 40])
def test_malformed_bytes_raise_conversion_error(data):
    for view in (cdr.odometry_view, cdr.joint_state_view):
        with pytest.raises(cv.ConversionError):
            view(data)
    truncated = serialize_message(cv.odometry_from_state(np.zeros(12), 0))[:200]
    with pytest.raises(cv.ConversionError):
        cdr.odometry_view(truncated)


def test_stamp_from_cdr_reads_the_header_stamp_of_any_stamped_message():
    ns = 1_234_567_890_123
    for msg in (cv.odometry_from_state(np.zeros(12), ns), cv.rotor_message([1.0] * 4, ns),
                cv.wrench_message([1.0] * 4, ns)):
        assert cv.stamp_from_cdr(serialize_message(msg)) == ns
    assert cv.stamp_from_cdr(b"\x00\x01") == -1


def test_a_restamped_message_is_the_one_written_with_that_stamp():
    import dataclasses

    from ftquad_msgs_py.records import ControllerStatusRecord, RotorHealthRecord
    from ftquad_sim.nodes.fault_manager_node import _health_bytes

    rng = np.random.default_rng(14)
    status = ControllerStatusRecord(stamp_ns=0, mode=2, transversal_error=0.25, saturated=(True, False, False, True))
    for _ in range(200):
        stamp = int(rng.integers(0, 10**13))
        state = rng.normal(size=12)
        thrusts = rng.uniform(0, 14, 4)
        assert cdr.restamped(cdr.odometry_bytes(state, 0), stamp) == cdr.odometry_bytes(state, stamp)
        assert cdr.restamped(cdr.rotor_bytes(thrusts, 0), stamp) == cdr.rotor_bytes(thrusts, stamp)
        assert cdr.restamped(cdr.record_bytes(status), stamp) == \
            cdr.record_bytes(dataclasses.replace(status, stamp_ns=stamp))
        # the fault manager's health messages, cached per health value (-0.0 apart from 0.0)
        health = tuple(float(h) for h in rng.choice([0.0, -0.0, 0.3, 1.0], 4))
        assert _health_bytes(stamp, health) == cdr.record_bytes(RotorHealthRecord(stamp_ns=stamp, health=health))
