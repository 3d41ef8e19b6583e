"""Hostile messages into the contract's converters (property-based).

Every converter either raises ``ConversionError`` (a ValueError whose text names the field) or
returns a well-formed value. What "accepted" and "well-formed" mean is written here from the
messages themselves (reference predicates, rotation matrices, dicts by name, a reference decoder
of the documented key-value text), never with the converter's own helpers. Numbers are read with
Python's ``int``/``float`` on both sides, so their leniency (surrounding whitespace, ``1_0``,
non-ASCII digits) is not held against the converter: such text still means one number.

What the nodes rely on (path_follower_node ``_check_odometry``, fault_manager_node ``_on_odom``):
``state_from_odometry`` must refuse wrong frames and any quaternion that is not finite and unit;
positions and twists may be NaN/Inf on the way out, because the nodes test ``isfinite`` on the
returned state afterwards. So the odometry property is: refused exactly when the frames or the
quaternion are wrong, and every accepted state has finite angles that reproduce the quaternion's
rotation and carries the position and body rates as they were.

RuntimeWarnings are errors here: the converters run on every message, and a warning per
non-finite message is log spam at best and an exception under ``python -W error`` at worst.
"""

from __future__ import annotations

import dataclasses
import math

import _ros_support  # noqa: F401  (ROS environment)
import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from ftquad_msgs_py.records import RECORD_TYPES
from ftquad_msgs_py.topics import BODY_FRAME, ROTOR_NAMES, WORLD_FRAME
from ftquad_sim.dynamics import rotation_matrix
from geometry_msgs.msg import PoseStamped, WrenchStamped
from hypothesis import event, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry, Path
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from ftquad_msgs_py import converters as cv

pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")

NS = 1_000_000_000
RECORD_CLASSES = sorted(RECORD_TYPES.values(), key=lambda c: c.NAME)

# --- building blocks --------------------------------------------------------------------------

SPECIAL_FLOATS = [0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 1e-300, 1e300, 1.7976931348623157e308,
                  -1.7976931348623157e308, math.inf, -math.inf, math.nan, -math.nan]
#: Any float64: NaN, ±Inf, huge, subnormal, signed zeros.
floats = st.floats() | st.sampled_from(SPECIAL_FLOATS)
stamps = st.builds(Time, sec=st.integers(-(2**31), 2**31 - 1), nanosec=st.integers(0, 2**32 - 1))
frames = st.sampled_from(["", "odom", "map", "base_link", WORLD_FRAME + " ", WORLD_FRAME.upper(), "ödom_ned",
                          WORLD_FRAME + "\x00", BODY_FRAME, WORLD_FRAME]) | st.text(max_size=12)


def right_or(frame: str) -> st.SearchStrategy[str]:
    """Mostly the right frame (so the accepting branch is exercised), else any hostile one."""
    return st.one_of(st.just(frame), st.just(frame), frames)


def same_floats(a, b) -> bool:
    """Equal element-wise, NaN equal to NaN, and signed zeros told apart."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape or not np.array_equal(a, b, equal_nan=True):
        return False
    both = ~np.isnan(a)
    return bool(np.array_equal(np.signbit(a[both]), np.signbit(b[both])))


def conversion_error(call):
    """Run ``call``; return (result, None) or (None, the ConversionError). Anything else propagates."""
    try:
        result = call()
    except cv.ConversionError as exc:
        assert isinstance(exc, ValueError) and str(exc)
        event("refused")  # (--hypothesis-show-statistics: both branches must be exercised)
        return None, exc
    event("accepted")
    return result, None


# --- odometry ---------------------------------------------------------------------------------

def _normalized(q):
    n = math.sqrt(sum(c * c for c in q))
    return tuple(c / n for c in q)


_H = math.sqrt(0.5)
unit_quaternions = st.one_of(
    st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda q: sum(c * c for c in q) > 1e-6).map(_normalized),
    # axis-aligned and gimbal-lock attitudes (θ = ±π/2), where the Euler extraction is delicate
    st.sampled_from([(0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0, -1.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0),
                     (0.0, _H, 0.0, _H), (0.0, -_H, 0.0, _H), (_H, 0.0, 0.0, _H), (0.0, 0.0, _H, _H),
                     (0.5, 0.5, 0.5, 0.5), (0.5, -0.5, 0.5, 0.5), (-0.5, 0.5, 0.5, 0.5)]),
)
quaternions = st.one_of(
    unit_quaternions,
    # norm² = 1 + ε straddling the converter's 1e-6 tolerance
    st.tuples(unit_quaternions, st.floats(-3e-6, 3e-6)).map(lambda a: tuple(c * math.sqrt(1 + a[1]) for c in a[0])),
    # a unit quaternion with one component replaced by anything
    st.tuples(unit_quaternions, st.integers(0, 3), floats).map(lambda a: a[0][:a[1]] + (a[2],) + a[0][a[1] + 1:]),
    st.tuples(floats, floats, floats, floats),
)


@st.composite
def odometries(draw) -> Odometry:
    msg = Odometry()
    msg.header.frame_id = draw(right_or(WORLD_FRAME))
    msg.child_frame_id = draw(right_or(BODY_FRAME))
    msg.header.stamp = draw(stamps)
    p, o, t = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    p.x, p.y, p.z = draw(st.tuples(floats, floats, floats))
    o.x, o.y, o.z, o.w = draw(quaternions)
    small = st.floats(-1e3, 1e3)
    t.linear.x, t.linear.y, t.linear.z = draw(st.tuples(small, small, small) | st.tuples(floats, floats, floats))
    t.angular.x, t.angular.y, t.angular.z = draw(st.tuples(floats, floats, floats))
    return msg


def _quaternion_matrix(x, y, z, w) -> np.ndarray:
    """Rotation of the (normalized) quaternion, written from its definition."""
    x, y, z, w = _normalized((x, y, z, w))
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


@settings(max_examples=400, deadline=None)
@given(odometries(), st.none() | floats | st.floats(-1e3, 1e3))
def test_hostile_odometry_is_refused_or_gives_a_well_formed_state(msg, yaw_reference):
    state, exc = conversion_error(lambda: cv.state_from_odometry(msg, yaw_reference))
    o, t, p = msg.pose.pose.orientation, msg.twist.twist, msg.pose.pose.position
    frames_right = msg.header.frame_id == WORLD_FRAME and msg.child_frame_id == BODY_FRAME
    n2 = math.fsum(c * c for c in (o.x, o.y, o.z, o.w)) if all(map(math.isfinite, (o.x, o.y, o.z, o.w))) else math.nan
    clearly_unit = abs(n2 - 1) < 1e-6 - 1e-12
    clearly_not_unit = not abs(n2 - 1) <= 1e-6 + 1e-12  # NaN included
    if not frames_right:
        assert exc is not None and "frames" in str(exc), (msg.header.frame_id, msg.child_frame_id)
        return
    if clearly_not_unit:
        assert exc is not None and "orientation" in str(exc) and "quaternion" in str(exc), n2
        return
    if clearly_unit:
        assert exc is None, f"a unit quaternion (norm² {n2!r}) with the right frames was refused: {exc}"
    if exc is not None:
        return  # on the tolerance's edge: either answer is right
    assert isinstance(state, np.ndarray) and state.dtype == np.float64 and state.shape == (12,)
    phi, theta, psi = state[0:3]
    assert np.all(np.isfinite(state[0:3])), "an accepted finite unit quaternion gave non-finite angles"
    assert abs(phi) <= math.pi and abs(theta) <= math.pi / 2
    if yaw_reference is None or not math.isfinite(yaw_reference):
        assert abs(psi) <= math.pi
    else:  # unwrapped next to the reference (to the reference's own ulp)
        assert abs(psi - yaw_reference) <= math.pi + math.ulp(yaw_reference) + 1e-12
    # position and body rates carried as they are, NaN and Inf included (the nodes check isfinite)
    assert same_floats(state[3:6], [t.angular.x, t.angular.y, t.angular.z])
    assert same_floats(state[6:9], [p.x, p.y, p.z])
    # the angles reproduce the quaternion's rotation; the velocity is that rotation of the body twist
    R = _quaternion_matrix(o.x, o.y, o.z, o.w)
    v_body = np.array([t.linear.x, t.linear.y, t.linear.z])
    wrapped = math.remainder(psi, 2 * math.pi) if abs(psi) < 1e6 else None
    if wrapped is not None:
        assert np.allclose(rotation_matrix(phi, theta, wrapped), R, rtol=0, atol=1e-9)
        if np.all(np.isfinite(v_body)) and np.max(np.abs(v_body)) < 1e100:
            scale = max(1.0, float(np.max(np.abs(v_body))))
            assert np.allclose(state[9:12], R @ v_body, rtol=0, atol=1e-9 * scale)
    if np.all(np.isfinite(v_body)) and np.max(np.abs(v_body)) < 1e300:
        assert np.all(np.isfinite(state[9:12]))


@settings(max_examples=400, deadline=None)
@given(odometries())
def test_check_odometry_refuses_exactly_what_gives_no_finite_state(msg):
    """The fault manager's check (it reads only the body rates): refused with the converter's own
    reason when the frames or the quaternion are wrong, else exactly when a position or twist value
    is not finite. The reference: any of those fields non-finite, read from the message itself,
    and the conversion's refusal (the tolerance's edge is the same predicate in both)."""
    _, exc = conversion_error(lambda: cv.check_odometry(msg))
    state, refused = conversion_error(lambda: cv.state_from_odometry(msg))
    if refused is not None:  # frames or quaternion: the same refusal, the same words
        assert exc is not None and str(exc) == str(refused)
        return
    p, t = msg.pose.pose.position, msg.twist.twist
    fields = (p.x, p.y, p.z, t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z)
    finite_fields = all(math.isfinite(v) for v in fields)
    assert (exc is None) == finite_fields, (fields, exc)
    if exc is not None:
        assert "non-finite" in str(exc)
    elif max(abs(v) for v in fields[3:6]) < 1e300:  # no overflow in the rotation to the world frame
        assert np.all(np.isfinite(state))


@settings(max_examples=200, deadline=None)
@given(st.floats(-math.pi, math.pi), st.sampled_from([-1.0, 1.0]), st.sampled_from([0.0, 1e-12, 1e-9, 1e-6, 1e-3]),
       st.floats(-math.pi, math.pi), st.lists(st.floats(-10, 10), min_size=3, max_size=3))
def test_attitudes_at_and_near_gimbal_lock_read_back_to_the_same_rotation(phi, sign, gap, psi, velocity):
    """θ = ±(π/2 − gap): only φ ∓ ψ is defined at the lock, but the rotation and velocity must survive."""
    x = np.zeros(12)
    x[0:3] = phi, sign * (math.pi / 2 - gap), psi
    x[9:12] = velocity
    back = cv.state_from_odometry(cv.odometry_from_state(x, 0))
    assert abs(back[1] - x[1]) < 1e-12
    assert np.allclose(rotation_matrix(*back[0:3]), rotation_matrix(*x[0:3]), rtol=0, atol=1e-12)
    assert np.allclose(back[9:12], x[9:12], rtol=0, atol=1e-11)


# --- rotors, wrench, path ---------------------------------------------------------------------

rotor_names = st.permutations(ROTOR_NAMES).map(list) | st.lists(
    st.sampled_from(["m1", "m2", "m3", "m4", "m5", "", "M1", "m1 "]), max_size=6)


@st.composite
def joint_states(draw) -> JointState:
    msg = JointState()
    msg.header.stamp = draw(stamps)
    msg.header.frame_id = draw(right_or(BODY_FRAME))
    msg.name = draw(rotor_names)
    n = len(msg.name)
    msg.effort = draw(st.lists(floats, min_size=n, max_size=n) | st.lists(floats, max_size=6))
    msg.position = draw(st.lists(floats, max_size=6))
    msg.velocity = draw(st.lists(floats, max_size=6))
    return msg


@settings(max_examples=400, deadline=None)
@given(joint_states())
def test_hostile_rotor_message_is_refused_or_read_by_name(msg):
    names, effort = list(msg.name), list(msg.effort)
    effort_before = bytes(msg.effort)
    thrusts, exc = conversion_error(lambda: cv.rotors_from_message(msg))
    well_named = sorted(names) == sorted(ROTOR_NAMES) and len(effort) == len(names)
    if not well_named:
        assert exc is not None and "rotor thrusts" in str(exc), (names, len(effort))
        return
    assert exc is None, f"{names} with {len(effort)} efforts was refused: {exc}"
    by_name = dict(zip(names, effort, strict=True))
    assert isinstance(thrusts, np.ndarray) and thrusts.dtype == np.float64 and thrusts.shape == (4,)
    assert same_floats(thrusts, [by_name[f"m{i + 1}"] for i in range(4)])
    thrusts[:] = 7.0  # the result is the caller's own array, not a view of the message
    assert bytes(msg.effort) == effort_before


@st.composite
def wrenches(draw) -> WrenchStamped:
    msg = WrenchStamped()
    msg.header.stamp = draw(stamps)
    msg.header.frame_id = draw(right_or(BODY_FRAME))
    f, t = msg.wrench.force, msg.wrench.torque
    zero = st.sampled_from([0.0, -0.0])
    f.x, f.y = draw(st.tuples(zero, zero) | st.tuples(floats, floats))
    f.z, t.x, t.y, t.z = draw(st.tuples(floats, floats, floats, floats))
    return msg


@settings(max_examples=300, deadline=None)
@given(wrenches())
def test_hostile_wrench_is_refused_or_read_exactly(msg):
    f, t = msg.wrench.force, msg.wrench.torque
    wrench, exc = conversion_error(lambda: cv.wrench_from_message(msg))
    if not (f.x == 0.0 and f.y == 0.0):
        assert exc is not None and "force" in str(exc), (f.x, f.y)
        return
    assert exc is None
    assert isinstance(wrench, np.ndarray) and wrench.dtype == np.float64 and wrench.shape == (4,)
    assert same_floats(wrench, [-f.z, t.x, t.y, t.z])


@st.composite
def paths(draw) -> Path:
    msg = Path()
    msg.header.stamp = draw(stamps)
    msg.header.frame_id = draw(right_or(WORLD_FRAME))
    for xyz, quat, frame in draw(st.lists(st.tuples(st.tuples(floats, floats, floats), quaternions, frames),
                                          max_size=8)):
        pose = PoseStamped()
        pose.header.frame_id = frame
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = xyz
        o = pose.pose.orientation
        o.x, o.y, o.z, o.w = quat
        msg.poses.append(pose)
    return msg


@settings(max_examples=200, deadline=None)
@given(paths())
def test_hostile_path_gives_its_points(msg):
    points, exc = conversion_error(lambda: cv.points_from_path(msg))
    if exc is not None:
        assert "path" in str(exc)
        return
    assert isinstance(points, np.ndarray) and points.dtype == np.float64 and points.shape == (len(msg.poses), 3)
    expected = [[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in msg.poses]
    assert same_floats(points, np.array(expected, dtype=float).reshape(-1, 3))


# --- records ----------------------------------------------------------------------------------

def _kind(field: dataclasses.Field) -> str:
    return str(field.type).replace(" ", "")


def _fields(cls) -> dict[str, str]:
    """Field name → type text, without stamp_ns (carried by the header)."""
    return {f.name: _kind(f) for f in dataclasses.fields(cls) if f.name != "stamp_ns"}


#: What a ROS string holds: UTF-8 text without NUL.
_ROS_CHARACTERS = st.characters(codec="utf-8", exclude_characters="\x00")
_VALID_VALUE = {
    "int": st.integers(-(2**63), 2**63),
    "float": floats,
    "float|None": st.none() | floats,
    "bool": st.booleans(),
    "str": st.text(_ROS_CHARACTERS, max_size=24),
    "tuple[float,...]": st.lists(floats, max_size=5).map(tuple),
    "tuple[bool,...]": st.lists(st.booleans(), max_size=5).map(tuple),
}


def records(cls) -> st.SearchStrategy:
    """Valid records of ``cls``: every field of its declared type, stamp ≥ 0."""
    kinds = {name: _VALID_VALUE[kind] for name, kind in _fields(cls).items()}
    return st.builds(cls, stamp_ns=st.integers(0, (2**31 - 1) * NS), **kinds)


def _text_of(value) -> str:
    """The contract's text for a value (floats with repr, none, true/false, comma-separated tuples)."""
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, tuple):
        return ",".join(_text_of(v) for v in value)
    return str(value)


#: Values that are no value of the type (``#`` is in no number, bool or none).
_GARBAGE = {
    "int": ["", "two", "1.0", "nan", "inf", "true", "none", "0x10", "1e3", "9" * 5000, "1\x00", "\x00"],
    "float": ["", "two", "none", "None", "true", "1,2", "0x1p3", "1.5.2", "--1", "1\x00", "\x00nan"],
    "float|None": ["", "two", "None", "null", "true", "1,2", "0x1p3", "1.5.2", "1\x00", "none\x00"],
    "bool": ["", "True", "FALSE", "1", "0", "yes", "none", "true ", " false", "true\x00"],
    "tuple[float,...]": [",", "1,", ",1", "1,,2", "a", "none", "1;2", "1, 2,", "nan,\x00"],
    "tuple[bool,...]": [",", "true,", "True", "1,0", "true,maybe", "none", "false,,true", "true\x00"],
}


def garbage(kind: str) -> st.SearchStrategy[str]:
    # any text is a Python str, but a ROS string (UTF-8, C string) holds neither NUL nor a lone surrogate
    unsendable = st.tuples(st.text(max_size=6), st.sampled_from(["\x00", "\ud800", "\udfff"]),
                           st.text(max_size=6)).map("".join)
    if kind == "str":
        return unsendable
    return st.one_of(st.sampled_from(_GARBAGE[kind]), st.text(max_size=10).map(lambda s: s + "#"),
                     st.text(max_size=10).map(lambda s: "#" + s), unsendable)


def _reference_parse(kind: str, text: str):
    """The value the contract's text stands for; ValueError if it stands for none."""
    if "\x00" in text or any(0xD800 <= ord(c) <= 0xDFFF for c in text):
        raise ValueError("no ROS string")
    if kind.endswith("|None"):
        return None if text == "none" else _reference_parse(kind[:-len("|None")], text)
    if kind.startswith("tuple["):
        item = kind[len("tuple["):-len(",...]")]
        return tuple(_reference_parse(item, v) for v in text.split(",")) if text else ()
    if kind == "bool":
        if text not in ("true", "false"):
            raise ValueError("not a bool")
        return text == "true"
    return {"int": int, "float": float, "str": str}[kind](text)


def _same_value(x, y) -> bool:
    if isinstance(x, tuple) and isinstance(y, tuple):
        return len(x) == len(y) and all(_same_value(a, b) for a, b in zip(x, y, strict=True))
    if isinstance(x, float) and isinstance(y, float):
        return same_floats(x, y)
    return type(x) is type(y) and x == y


def _has_type(kind: str, value) -> bool:
    if kind.endswith("|None"):
        return value is None or _has_type(kind[:-len("|None")], value)
    if kind.startswith("tuple["):
        item = kind[len("tuple["):-len(",...]")]
        return isinstance(value, tuple) and all(_has_type(item, v) for v in value)
    if kind == "str":
        return isinstance(value, str) and "\x00" not in value and not any(0xD800 <= ord(c) <= 0xDFFF for c in value)
    return type(value) is {"int": int, "float": float, "bool": bool}[kind]


@st.composite
def diagnostic_arrays(draw, cls) -> DiagnosticArray:
    fields = _fields(cls)
    names = [c.NAME for c in RECORD_CLASSES]

    def key_value(clean: bool):
        key = draw(st.sampled_from([*fields, "stamp_ns"]) | st.text(max_size=8))
        kind = fields.get(key)
        if kind is None:
            value = draw(st.text(max_size=8))
        elif clean:  # a valid value (keys may still repeat, be unknown or missing)
            value = draw(_VALID_VALUE[kind].map(_text_of))
        else:
            value = draw(st.one_of(_VALID_VALUE[kind].map(_text_of), garbage(kind),
                                   st.sampled_from(["nan", "inf", "-inf", "1e999", "none", str(10**400)])))
        return KeyValue(key=key, value=value)

    statuses = []
    for _ in range(draw(st.one_of(st.just(1), st.just(1), st.just(1), st.sampled_from([0, 2])))):
        status = DiagnosticStatus()
        status.level = bytes([draw(st.integers(0, 3))])
        status.name = draw(st.one_of(st.just(cls.NAME), st.just(cls.NAME), st.just(cls.NAME),
                                     st.sampled_from([*names, "", cls.NAME + " ", "ftquad/other"])))
        status.message = draw(st.text(max_size=8))
        clean = draw(st.booleans())
        status.values = [key_value(clean) for _ in range(draw(st.integers(0, 2 * len(fields) + 2)))]
        statuses.append(status)
    msg = DiagnosticArray()
    sim_time = st.builds(Time, sec=st.integers(0, 2**31 - 1), nanosec=st.integers(0, NS - 1))
    msg.header.stamp = draw(st.one_of(sim_time, sim_time, stamps))
    msg.status = statuses
    return msg


def _expected_record(msg: DiagnosticArray, expected: type | None):
    """(class, field values) the message stands for, or (None, why) if it stands for no record."""
    if len(msg.status) != 1:
        return None, "status"
    status = msg.status[0]
    cls = RECORD_TYPES.get(status.name)
    if cls is None or (expected is not None and cls is not expected):
        return None, "name"
    stamp = msg.header.stamp
    if stamp.sec < 0 or stamp.nanosec >= NS:
        return None, "stamp"
    fields = _fields(cls)
    values = {f.name: f.default for f in dataclasses.fields(cls) if f.name != "stamp_ns"}
    for kv in status.values:  # a repeated key: the last one counts
        if kv.key in fields:
            try:
                values[kv.key] = _reference_parse(fields[kv.key], kv.value)
            except ValueError:
                return None, kv.key
    return cls, values


@pytest.mark.parametrize("cls", RECORD_CLASSES, ids=lambda c: c.__name__)
def test_hostile_diagnostic_array_is_refused_or_gives_a_well_formed_record(cls):
    @settings(max_examples=100, deadline=None)
    @given(diagnostic_arrays(cls), st.sampled_from([cls, None]))
    def check(msg, expected):
        record, exc = conversion_error(lambda: cv.record_from_message(msg, expected))
        want, values = _expected_record(msg, expected)
        if want is None:
            assert exc is not None, f"accepted a message that stands for no record ({values}): {record!r}"
            if values not in ("status", "name", "stamp"):
                assert repr(values) in str(exc), (values, str(exc))
            return
        assert exc is None, f"refused a well-formed message: {exc}"
        assert type(record) is want
        stamp = msg.header.stamp
        assert record.stamp_ns == stamp.sec * NS + stamp.nanosec >= 0
        for name, kind in _fields(want).items():
            got = getattr(record, name)
            assert _has_type(kind, got), (name, got)
            assert _same_value(got, values[name]), (name, got, values[name])
        # whatever is accepted fits the contract: it is written, sent and read back unchanged
        sent = deserialize_message(serialize_message(cv.record_message(record)), DiagnosticArray)
        again = cv.record_from_message(sent, want)
        assert all(_same_value(getattr(again, f.name), getattr(record, f.name)) for f in dataclasses.fields(want))

    check()


@pytest.mark.parametrize("cls", RECORD_CLASSES, ids=lambda c: c.__name__)
def test_one_garbage_value_is_refused_naming_its_key(cls):
    keys = list(_fields(cls))

    @settings(max_examples=80, deadline=None)
    @given(records(cls), st.data())
    def check(record, data):
        msg = cv.record_message(record)
        values = msg.status[0].values
        assert [kv.key for kv in values] == keys
        back = cv.record_from_message(msg, cls)  # the untouched message reads back (NaN equal to NaN)
        assert all(_same_value(getattr(back, f.name), getattr(record, f.name)) for f in dataclasses.fields(cls))
        i = data.draw(st.integers(0, len(values) - 1), label="field")
        key = values[i].key
        values[i].value = data.draw(garbage(_fields(cls)[key]), label="garbage")
        with pytest.raises(cv.ConversionError) as caught:
            cv.record_from_message(msg, cls)
        assert repr(key) in str(caught.value) and cls.NAME in str(caught.value)

    check()


# --- the fast record decoder (cdr.decode_record) against the general path -----------------------

def _general(data: bytes, cls, finite=None, reader: str = "rclpy"):
    """What the general path makes of raw bytes: rclpy's deserializer (``reader`` "rclpy") or the
    nodes' own raw reader before the fast path (cdr.diagnostic_view, "view"), then record_from_message
    and record_problem; ("error", text) for a ConversionError, ("bad bytes",) when rclpy cannot read them."""
    from ftquad_msgs_py import cdr

    try:
        msg = deserialize_message(data, DiagnosticArray) if reader == "rclpy" else cdr.diagnostic_view(data)
    except cv.ConversionError as exc:
        return ("error", str(exc))
    except Exception:  # noqa: BLE001 - rclpy raises its own errors for bytes that are no message
        return ("bad bytes",)
    try:
        record = cv.record_from_message(msg, cls)
    except cv.ConversionError as exc:
        return ("error", str(exc))
    return ("ok", record, cv.record_problem(msg, record, finite))


def _fast(data: bytes, cls, finite=None):
    from ftquad_msgs_py import cdr

    try:
        record, problem = cdr.decode_record(data, cls, finite)
    except cv.ConversionError as exc:
        return ("error", str(exc))
    return ("ok", record, problem)


def _same_outcome(fast, general) -> bool:
    if general[0] == "bad bytes":  # rclpy refuses the bytes: the fast decoder must refuse them too
        return fast[0] == "error"
    if fast[0] != general[0]:
        return False
    if fast[0] == "error":
        return fast[1] == general[1]
    return fast[2] == general[2] and all(_same_value(getattr(fast[1], f.name), getattr(general[1], f.name))
                                         for f in dataclasses.fields(type(general[1])))


@pytest.mark.parametrize("cls", RECORD_CLASSES, ids=lambda c: c.__name__)
def test_fast_record_decoder_equals_the_general_path(cls):
    """Records as this project writes them (cdr.record_bytes: rclpy reads them as converters.record_message's
    message) and with a garbage value in one field:
    cdr.decode_record gives the record and the problem, or the error, that rclpy's deserializer +
    record_from_message + record_problem give. With a byte changed or the bytes cut short: what the
    nodes' raw reader gave before (cdr.diagnostic_view, which, unlike rclpy, keeps a string's bytes
    after a NUL and so names them in its error)."""
    from ftquad_msgs_py import cdr

    keys = list(_fields(cls))
    finite = [keys[0]] if keys else None

    @settings(max_examples=60, deadline=None)
    @given(records(cls), st.data())
    def check(record, data):
        raw = cdr.record_bytes(record)
        assert deserialize_message(raw, DiagnosticArray) == cv.record_message(record)  # that message, on the wire
        fast, general = _fast(raw, cls), _general(raw, cls)
        assert fast[0] == "ok" and _same_outcome(fast, general), (fast, general)
        assert cdr.record_from_cdr(raw, cls) is not None  # this project's bytes take the fast path
        assert _same_outcome(_fast(raw, cls, finite), _general(raw, cls, finite))
        # one garbage value (serialized by rclpy: the same layout, the general path names the key)
        msg = cv.record_message(record)
        i = data.draw(st.integers(0, len(keys) - 1), label="field")
        msg.status[0].values[i].value = data.draw(garbage(_fields(cls)[keys[i]]), label="garbage")
        try:
            bad = serialize_message(msg)
        except Exception:  # noqa: BLE001 - a value rclpy cannot even serialize (NUL, surrogate)
            bad = None
        if bad is not None:
            assert _same_outcome(_fast(bad, cls), _general(bad, cls))
        # a byte changed, or the bytes cut short
        at = data.draw(st.integers(0, len(raw) - 1), label="byte")
        flipped = raw[:at] + bytes([data.draw(st.integers(0, 255), label="value")]) + raw[at + 1:]
        for hostile in (flipped, raw[:at]):
            assert _same_outcome(_fast(hostile, cls), _general(hostile, cls, reader="view")), hostile

    check()


@pytest.mark.parametrize("cls", RECORD_CLASSES, ids=lambda c: c.__name__)
def test_a_repeated_record_decodes_as_a_fresh_one(cls):
    """decode_record and read_record keep the last record of a class and take a message that
    repeats it but for the stamp from it: the result must be the fresh decoding's (record_from_cdr
    + float_problem), for any stamp, finite fields and interleaving with other records."""
    from ftquad_msgs_py import cdr

    keys = list(_fields(cls))

    @settings(max_examples=40, deadline=None)
    @given(st.lists(records(cls), min_size=1, max_size=3), st.data())
    def check(values, data):
        for _ in range(6):
            record = data.draw(st.sampled_from(values), label="record")
            stamp = data.draw(st.integers(0, 2**31 * 10**9 - 1), label="stamp")
            raw = cdr.restamped(cdr.record_bytes(record), stamp)
            finite = data.draw(st.sampled_from([None, tuple(keys[:1]), tuple(keys[-1:])]), label="finite")
            fresh = cdr.record_from_cdr(raw, cls)
            assert fresh is not None and fresh.stamp_ns == stamp
            got, problem = cdr.decode_record(raw, cls, finite)
            assert problem == cv.float_problem(fresh, finite)
            for decoded in (got, cdr.read_record(raw, cls)):
                assert type(decoded) is cls and decoded.stamp_ns == stamp
                assert all(_same_value(getattr(decoded, f.name), getattr(fresh, f.name))
                           for f in dataclasses.fields(cls))
        # a stamp that is no sim time is not taken from the cache
        bad = bytearray(cdr.record_bytes(values[-1]))
        bad[4:8] = (-1).to_bytes(4, "little", signed=True)
        assert cdr.record_from_cdr(bytes(bad), cls) is None
        with pytest.raises(cv.ConversionError):
            cdr.decode_record(bytes(bad), cls)
    check()


def _decodes_to_itself(record) -> bool:
    """Every field holds exactly the class its text decodes to (no None, no int in a float field)."""
    return all(value is not None and _has_type(kind.removesuffix("|None"), value)
               for kind, value in ((k, getattr(record, n)) for n, k in _fields(type(record)).items()))


@pytest.mark.parametrize("cls", RECORD_CLASSES, ids=lambda c: c.__name__)
def test_a_record_read_back_in_the_process_that_wrote_it_is_what_decoding_gives(cls):
    """In one process (``ftquad_run --in-process``, ``ftquad_nodes``) a reader that takes the very
    bytes record_bytes just wrote gets the record itself instead of a decoding (cdr._ENCODED). It
    must be what decoding the bytes gives, field by field and type by type; a record whose values
    decode to other classes (None, an int in a float field, a numpy scalar) is decoded as before,
    and so are other bytes."""
    from ftquad_msgs_py import cdr

    float_fields = [n for n, k in _fields(cls).items() if k in ("float", "float|None")]

    @settings(max_examples=60, deadline=None)
    @given(records(cls), st.booleans(), st.data())
    def check(record, spoil, data):
        if spoil and float_fields:  # a value that encodes to the same text but decodes to a float
            name = data.draw(st.sampled_from(float_fields), label="field")
            value = data.draw(st.sampled_from([1, np.float64(0.5), np.int64(2)]), label="value")
            record = dataclasses.replace(record, **{name: value})
        raw = cdr.record_bytes(record)
        handed = cdr.record_from_cdr(raw, cls)
        assert (handed is record) == _decodes_to_itself(record)
        cdr._ENCODED.pop(cls, None)
        decoded = cdr.record_from_cdr(raw, cls)
        assert decoded is not None and decoded is not record
        assert all(_same_value(getattr(handed, f.name), getattr(decoded, f.name)) for f in dataclasses.fields(cls))
        cdr.record_bytes(record)
        assert cdr.record_from_cdr(cdr.restamped(raw, record.stamp_ns + 1), cls) is not record

    check()


#: Values that compare equal but are written differently (0.0 and -0.0, 1 and True and 1.0), or never
#: equal themselves (NaN), and numpy scalars: what a cache of the last value written must not mix up.
_LOOKALIKES = [0.0, -0.0, 1.0, 1, True, False, 0, math.nan, math.inf, np.float64(0.5), 0.5, np.int64(2), 2]


@pytest.mark.parametrize("cls", RECORD_CLASSES, ids=lambda c: c.__name__)
def test_records_written_one_after_another_are_each_the_converters_message(cls):
    """record_bytes keeps each field's last value and its bytes, so a value that repeats (a mode, a
    flag) is not formatted again. Over runs of records whose fields take look-alike values in turn,
    every record's bytes must still be record_message's message (and be handed over in the process
    exactly when its values are what decoding gives)."""
    from ftquad_msgs_py import cdr

    names = [n for n, kind in _fields(cls).items() if not kind.startswith("tuple")]  # scalars only

    @settings(max_examples=40, deadline=None)
    @given(records(cls), st.data())
    def check(base, data):
        if not names:
            return
        for _ in range(8):
            changes = {n: data.draw(st.sampled_from(_LOOKALIKES), label=n)
                       for n in data.draw(st.lists(st.sampled_from(names), max_size=4, unique=True), label="fields")}
            record = dataclasses.replace(base, **changes)
            try:
                message = cv.record_message(record)
            except cv.ConversionError:  # e.g. a number in a str field: refused by both
                with pytest.raises(cv.ConversionError):
                    cdr.record_bytes(record)
                continue
            raw = cdr.record_bytes(record)
            assert deserialize_message(raw, DiagnosticArray) == message
            assert (cdr.record_from_cdr(raw, cls) is record) == _decodes_to_itself(record)

    check()
