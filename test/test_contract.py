"""The topic contract (ftquad_msgs_py): names, types, QoS, and converters that round-trip."""

from __future__ import annotations

import dataclasses
import math

import _ros_support  # noqa: F401  (ROS environment)
import numpy as np
import pytest
from ftquad_msgs_py.records import (
    RECORD_TYPES,
    ControllerStatusRecord,
    DiagnosisRecord,
    FaultStatusRecord,
    RotorHealthRecord,
    SimStatusRecord,
)
from ftquad_msgs_py.topics import BODY_FRAME, ROTOR_NAMES, SERVICES, TOPICS, WORLD_FRAME, markdown_table
from ftquad_sim.dynamics import rotation_matrix
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message

from ftquad_msgs_py import converters as cv

#: Message packages of Jazzy's common_interfaces, plus rosgraph_msgs and std_srvs.
ALLOWED_PACKAGES = {
    "actionlib_msgs", "common_interfaces", "diagnostic_msgs", "geometry_msgs", "nav_msgs", "sensor_msgs",
    "shape_msgs", "std_msgs", "std_srvs", "stereo_msgs", "trajectory_msgs", "visualization_msgs", "rosgraph_msgs",
}

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
angles = st.floats(min_value=-1.5, max_value=1.5)
any_float = st.floats(allow_nan=True, allow_infinity=True)


# --- the table --------------------------------------------------------------------------------

def test_every_topic_has_a_common_interfaces_type_qos_frame_and_units():
    required = {"clock", "odom", "ground_truth", "rotor_cmd", "rotor_thrust", "wrench_cmd", "rotor_health",
                "diagnosis", "fault_status", "controller_status", "path", "sim_status"}
    assert required <= set(TOPICS)
    for spec in TOPICS.values():
        assert spec.type_name.split("/")[0] in ALLOWED_PACKAGES, spec
        assert spec.msg_type.__name__ == spec.type_name.split("/")[-1]
        assert spec.name.startswith("/")
        assert spec.units and spec.rate and spec.publisher and spec.subscribers
        assert spec.qos.reliability == ReliabilityPolicy.RELIABLE
    for _, type_name, _ in SERVICES:
        assert type_name.split("/")[0] in ALLOWED_PACKAGES


def test_latched_topics_are_transient_local():
    for key in ("fault_status", "path", "sim_status"):
        assert TOPICS[key].qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
        assert TOPICS[key].qos.depth == 1
    for key in ("fault_status", "path", "sim_status", "clock"):
        assert TOPICS[key].live_qos == TOPICS[key].qos


def test_streams_keep_history_for_late_observers_but_the_loop_subscribes_live():
    for key in ("odom", "rotor_cmd", "diagnosis", "controller_status", "wrench_cmd", "ground_truth"):
        offered, live = TOPICS[key].qos, TOPICS[key].live_qos
        assert offered.durability == DurabilityPolicy.TRANSIENT_LOCAL
        assert live.durability == DurabilityPolicy.VOLATILE
        assert live.depth == offered.depth and live.reliability == offered.reliability


def test_markdown_table_lists_every_topic_and_service():
    table = markdown_table()
    for spec in TOPICS.values():
        assert f"`{spec.name}`" in table and spec.type_name in table
    for name, _, _ in SERVICES:
        assert name in table
    assert table.count("\n|") >= len(TOPICS) + len(SERVICES) + 3


# --- time ---------------------------------------------------------------------------------------

@given(st.integers(min_value=0, max_value=2**31 * 10**9 - 1))
def test_stamps_round_trip_exactly(ns):
    assert cv.ns_from_time(cv.time_from_ns(ns)) == ns
    assert cv.ns_from_time(cv.clock_message(ns).clock) == ns


def test_negative_stamp_is_refused():
    with pytest.raises(cv.ConversionError, match="stamp"):
        cv.time_from_ns(-1)


# --- attitude and odometry ------------------------------------------------------------------

@given(angles, angles, st.floats(min_value=-50.0, max_value=50.0))
def test_quaternion_is_the_seed_rotation_and_yaw_unwraps(phi, theta, psi):
    x, y, z, w = cv.quaternion_from_euler(phi, theta, psi)
    assert w >= 0 and math.isclose(x * x + y * y + z * z + w * w, 1.0, abs_tol=1e-14)
    R = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    assert np.allclose(R, rotation_matrix(phi, theta, psi), atol=1e-14)
    back = cv.euler_from_quaternion(x, y, z, w, yaw_reference=psi + 0.3)
    assert np.allclose(back, (phi, theta, psi), atol=1e-12)


@settings(max_examples=200)
@given(st.lists(finite, min_size=12, max_size=12), angles, angles, st.floats(min_value=-40.0, max_value=40.0),
       st.integers(min_value=0, max_value=10**12))
def test_odometry_round_trips_to_a_few_ulp(values, phi, theta, psi, stamp):
    x = np.array(values)
    x[0:3] = phi, theta, psi
    msg = deserialize_message(serialize_message(cv.odometry_from_state(x, stamp)), TOPICS["odom"].msg_type)
    assert msg.header.frame_id == WORLD_FRAME and msg.child_frame_id == BODY_FRAME
    assert cv.ns_from_time(msg.header.stamp) == stamp
    back = cv.state_from_odometry(msg, yaw_reference=psi)
    assert np.array_equal(back[6:9], x[6:9])  # position and body rates are carried as they are
    assert np.array_equal(back[3:6], x[3:6])
    scale = max(1.0, float(np.max(np.abs(x[9:12]))))
    assert np.allclose(back[0:3], x[0:3], rtol=0, atol=1e-13)
    assert np.allclose(back[9:12], x[9:12], rtol=0, atol=1e-13 * scale)


def test_odometry_twist_is_in_the_body_frame():
    x = np.zeros(12)
    x[2] = math.pi / 2  # facing east
    x[9:12] = (0.0, 1.0, 0.0)  # moving east in NED
    msg = cv.odometry_from_state(x, 0)
    t = msg.twist.twist.linear
    assert math.isclose(t.x, 1.0, abs_tol=1e-15) and abs(t.y) < 1e-15  # forward in FRD


def test_odometry_with_wrong_frames_or_quaternion_is_refused():
    msg = cv.odometry_from_state(np.zeros(12), 0)
    msg.header.frame_id = "odom"
    with pytest.raises(cv.ConversionError, match="frames"):
        cv.state_from_odometry(msg)
    msg = cv.odometry_from_state(np.zeros(12), 0)
    msg.pose.pose.orientation.w = 2.0
    with pytest.raises(cv.ConversionError, match="unit quaternion"):
        cv.state_from_odometry(msg)
    with pytest.raises(cv.ConversionError, match="12-state"):
        cv.odometry_from_state(np.zeros(11), 0)


# --- rotors, wrench, path ---------------------------------------------------------------------

@given(st.lists(st.floats(allow_nan=False), min_size=4, max_size=4), st.integers(min_value=0, max_value=10**15))
def test_rotor_thrusts_round_trip_exactly(thrusts, stamp):
    msg = cv.rotor_message(thrusts, stamp)
    assert list(msg.name) == list(ROTOR_NAMES) and msg.header.frame_id == BODY_FRAME
    msg = deserialize_message(serialize_message(msg), TOPICS["rotor_cmd"].msg_type)
    assert np.array_equal(cv.rotors_from_message(msg), np.array(thrusts))


def test_rotor_thrusts_are_read_by_name():
    msg = cv.rotor_message([1.0, 2.0, 3.0, 4.0], 0)
    msg.name = ["m3", "m1", "m4", "m2"]
    assert cv.rotors_from_message(msg).tolist() == [2.0, 4.0, 1.0, 3.0]
    msg.name = ["m1", "m2", "m3", "x"]
    with pytest.raises(cv.ConversionError, match="missing"):
        cv.rotors_from_message(msg)
    with pytest.raises(cv.ConversionError, match="4 values"):
        cv.rotor_message([1.0, 2.0], 0)


@given(st.lists(st.floats(allow_nan=False), min_size=4, max_size=4))
def test_wrench_round_trips_exactly(wrench):
    msg = deserialize_message(serialize_message(cv.wrench_message(wrench, 5)), TOPICS["wrench_cmd"].msg_type)
    assert msg.header.frame_id == BODY_FRAME
    assert msg.wrench.force.z == -wrench[0] or (wrench[0] == 0)
    assert np.array_equal(cv.wrench_from_message(msg), np.array(wrench) + 0.0)


def test_path_message_round_trips():
    pts = np.random.default_rng(1).normal(size=(50, 3))
    msg = cv.path_message(pts, 0)
    assert msg.header.frame_id == WORLD_FRAME and len(msg.poses) == 50
    assert np.array_equal(cv.points_from_path(msg), pts)
    with pytest.raises(cv.ConversionError):
        cv.path_message(np.array([[0.0, np.nan, 0.0]]), 0)


# --- records ----------------------------------------------------------------------------------

def _record_strategy(cls):
    kinds = {}
    for f in dataclasses.fields(cls):
        t = str(f.type).replace(" ", "")
        if f.name == "stamp_ns":
            kinds[f.name] = st.integers(min_value=0, max_value=10**15)
        elif t == "int":
            kinds[f.name] = st.integers(min_value=-(2**40), max_value=2**40)
        elif t == "float":
            kinds[f.name] = any_float
        elif t == "float|None":
            kinds[f.name] = st.none() | any_float
        elif t == "bool":
            kinds[f.name] = st.booleans()
        elif t == "str":  # ROS strings are C strings: no NUL
            kinds[f.name] = st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=40)
        elif t == "tuple[float,...]":
            kinds[f.name] = st.lists(any_float, max_size=4).map(tuple)
        elif t == "tuple[bool,...]":
            kinds[f.name] = st.lists(st.booleans(), min_size=4, max_size=4).map(tuple)
        else:  # pragma: no cover - a new field type needs a strategy here
            raise AssertionError(f"{cls.__name__}.{f.name}: no strategy for {t}")
    return st.builds(cls, **kinds)


def _same(a, b) -> bool:
    """Field-wise equality with NaN equal to NaN (bit-exact floats otherwise)."""
    for f in dataclasses.fields(a):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if isinstance(va, tuple):
            if len(va) != len(vb) or not all(_same_value(x, y) for x, y in zip(va, vb, strict=True)):
                return False
        elif not _same_value(va, vb):
            return False
    return True


def _same_value(x, y) -> bool:
    if isinstance(x, float) and isinstance(y, float):
        return (math.isnan(x) and math.isnan(y)) or (x == y and math.copysign(1, x) == math.copysign(1, y))
    return x == y and type(x) is type(y)


@pytest.mark.parametrize("cls", sorted(RECORD_TYPES.values(), key=lambda c: c.NAME), ids=lambda c: c.__name__)
def test_records_round_trip_exactly_through_serialization(cls):
    @settings(max_examples=60, deadline=None)
    @given(_record_strategy(cls))
    def check(record):
        msg = cv.record_message(record)
        assert msg.status[0].name == cls.NAME and msg.status[0].message == record.summary()
        back = cv.record_from_message(deserialize_message(serialize_message(msg), TOPICS["fault_status"].msg_type))
        assert type(back) is cls and _same(back, record)

    check()


def test_record_decoding_names_the_bad_key_and_tolerates_new_keys():
    msg = cv.record_message(ControllerStatusRecord(stamp_ns=2_000_000, mode=2, transversal_error=0.5))
    msg.status[0].values[0].value = "two"
    with pytest.raises(cv.ConversionError, match="'mode'.*'two'"):
        cv.record_from_message(msg)
    msg = cv.record_message(DiagnosisRecord(stamp_ns=0, announced_rotor=2, announced_time=1.5))
    extra = type(msg.status[0].values[0])(key="from_the_future", value="1")
    msg.status[0].values.append(extra)
    assert cv.record_from_message(msg).announced_rotor == 2
    with pytest.raises(cv.ConversionError, match="expected 'ftquad/fault_status'"):
        cv.record_from_message(msg, FaultStatusRecord)
    msg.status[0].name = "someone/else"
    with pytest.raises(cv.ConversionError, match="unknown status name"):
        cv.record_from_message(msg)


def test_a_nul_character_is_refused():
    with pytest.raises(cv.ConversionError, match="NUL"):
        cv.record_message(ControllerStatusRecord(stamp_ns=0, note="a\x00b"))


def test_record_levels_and_summaries_say_what_happened():
    fs = FaultStatusRecord(stamp_ns=0, injected_rotor=2, injected_health=0.0, injected_time=10.0, detected_rotor=2,
                           detected_time=10.014, detection_latency=0.014, announced_rotor=2, announced_time=10.014)
    assert "injected M2" in fs.summary() and "latency 0.014 s" in fs.summary() and fs.level() == 1
    assert RotorHealthRecord(stamp_ns=0, health=(1.0, 0.0, 1.0, 1.0)).level() == 2
    assert RotorHealthRecord(stamp_ns=0).summary() == "all rotors healthy"
    assert SimStatusRecord(stamp_ns=0, state="ended", reason="lockstep_timeout").level() == 2
    assert ControllerStatusRecord(stamp_ns=0, mode=2).summary().startswith("three-rotor law (M2 failed)")
