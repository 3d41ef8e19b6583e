"""Converters between the math core's arrays and the contract's messages.

Exactness: every converter here round-trips bit-exactly (array → message → array gives the same
float64 values) except the odometry orientation and body-frame velocity, which go through a unit
quaternion and a rotation: a few ulp (~1e-16 rad, ~1e-15 m/s), with yaw unwrapped against a
reference so a spinning vehicle's ψ stays continuous. Through a closed loop this stays at the
1e-15 m level (see ftquad_msgs_py.topics).

Stamps: sim time is an integer number of nanoseconds (``builtin_interfaces/Time`` sec + nanosec);
the plant computes tick k's stamp as ``k * period_ns``, and lockstep pairs messages by equal stamps.
"""

from __future__ import annotations

import array
import dataclasses
import math
import struct
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry, Path
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from .records import RECORD_TYPES
from .topics import BODY_FRAME, ROTOR_NAMES, WORLD_FRAME

__all__ = [
    "ConversionError",
    "time_from_ns",
    "ns_from_time",
    "all_finite",
    "finite_or_zero",
    "stamp_from_cdr",
    "clock_message",
    "quaternion_from_euler",
    "euler_from_quaternion",
    "odometry_from_state",
    "state_from_odometry",
    "check_odometry",
    "rotor_message",
    "rotors_from_message",
    "wrench_message",
    "wrench_from_message",
    "path_message",
    "points_from_path",
    "record_message",
    "record_from_message",
    "record_problem",
    "float_problem",
    "diagnostic_record",
]

_NS = 1_000_000_000


class ConversionError(ValueError):
    """A message that does not fit the contract; the message says which field and why."""


# --- numbers ---------------------------------------------------------------------------------

def all_finite(values) -> bool:
    """Whether every value of an array or sequence is finite: np.all(np.isfinite(values)) for the
    few values a message holds, in Python floats (a fifth of the numpy call's time: a lockstep tick
    checks several)."""
    values = values.ravel().tolist() if isinstance(values, np.ndarray) else values
    return all(map(math.isfinite, values))


def finite_or_zero(values) -> list[float]:
    """The values as floats, non-finite ones replaced by 0.0 (np.nan_to_num(..., 0, 0, 0) for a
    few values; never Inf or NaN on the wire)."""
    values = values.ravel().tolist() if isinstance(values, np.ndarray) else values
    return [float(v) if math.isfinite(v) else 0.0 for v in values]


# --- time ------------------------------------------------------------------------------------

def time_from_ns(ns: int) -> Time:
    """builtin_interfaces/Time from integer nanoseconds (≥ 0)."""
    ns = int(ns)
    if ns < 0:
        raise ConversionError(f"stamp: sim time must be ≥ 0 ns, got {ns}")
    return Time(sec=ns // _NS, nanosec=ns % _NS)


def ns_from_time(stamp: Time) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return int(stamp.sec) * _NS + int(stamp.nanosec)


def stamp_from_cdr(data: bytes) -> int:
    """Integer nanoseconds of the header stamp of a serialized (CDR) message that begins with a
    ``std_msgs/Header`` (Odometry, JointState, WrenchStamped, DiagnosticArray...), read without
    deserializing: after the 4-byte encapsulation header come int32 sec and uint32 nanosec.
    -1 for bytes too short to hold one."""
    if len(data) < 12:
        return -1
    sec, nanosec = struct.unpack_from("<iI" if data[1] else ">iI", data, 4)
    return sec * _NS + nanosec


def clock_message(ns: int) -> Clock:
    return Clock(clock=time_from_ns(ns))


# --- attitude --------------------------------------------------------------------------------

def quaternion_from_euler(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of R = Rz(ψ) Ry(θ) Rx(φ) (body FRD → world NED), w ≥ 0."""
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    w = cr * cp * cy + sr * sp * sy
    x = sr * cp * cy - cr * sp * sy
    y = cr * sp * cy + sr * cp * sy
    z = cr * cp * sy - sr * sp * cy
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    return x, y, z, w


def _wrap_near(angle: float, reference: float) -> float:
    """The angle ≡ ``angle`` (mod 2π) closest to ``reference``."""
    return reference + math.remainder(angle - reference, 2 * math.pi)


def _unit_norm2(x: float, y: float, z: float, w: float) -> float:
    """|q|² of a quaternion that is finite and of unit norm to 1e-6; ConversionError otherwise."""
    n2 = x * x + y * y + z * z + w * w
    if not math.isfinite(n2) or abs(n2 - 1.0) > 1e-6:
        raise ConversionError(f"orientation: expected a unit quaternion, got norm² {n2!r}")
    return n2


def euler_from_quaternion(x: float, y: float, z: float, w: float,
                          yaw_reference: float | None = None) -> tuple[float, float, float]:
    """ZYX Euler angles (φ, θ, ψ) of a unit quaternion; ψ unwrapped next to ``yaw_reference``.

    Raises ConversionError for a quaternion that is not finite or far from unit norm.
    """
    s = 1.0 / math.sqrt(_unit_norm2(x, y, z, w))
    x, y, z, w = x * s, y * s, z * s, w * s
    sin_theta = 2 * (w * y - z * x)
    if abs(sin_theta) < 1 - 1e-6:
        phi = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        theta = math.asin(sin_theta)
        psi = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    else:
        # |θ| within 1.4e-3 rad of π/2, gimbal lock at the end: the atan2 above see cos θ·(…) → 0 and
        # lose φ and ψ, asin loses θ; φ − ψ and φ + ψ stay well defined in the half-angle form of
        # q = qz(ψ) qy(θ) qx(φ): w + y, x − z ∝ cos, sin((φ − ψ)/2); w − y, x + z ∝ cos, sin((φ + ψ)/2).
        diff = 2 * math.atan2(x - z, w + y)
        total = 2 * math.atan2(x + z, w - y)
        theta = 2 * math.atan2(math.hypot(w + y, x - z), math.hypot(w - y, x + z)) - math.pi / 2
        phi = math.remainder((total + diff) / 2, 2 * math.pi)
        psi = math.remainder((total - diff) / 2, 2 * math.pi)
    if yaw_reference is not None and math.isfinite(yaw_reference):
        psi = _wrap_near(psi, yaw_reference)
    return phi, theta, psi


def _rotation_rows(phi: float, theta: float, psi: float) -> list[list[float]]:
    """R = Rz(ψ) Ry(θ) Rx(φ) as rows of Python floats."""
    c1, s1 = math.cos(phi), math.sin(phi)
    c2, s2 = math.cos(theta), math.sin(theta)
    c3, s3 = math.cos(psi), math.sin(psi)
    return [
        [c2 * c3, s1 * s2 * c3 - c1 * s3, c1 * s2 * c3 + s1 * s3],
        [c2 * s3, s1 * s2 * s3 + c1 * c3, c1 * s2 * s3 - s1 * c3],
        [-s2, s1 * c2, c1 * c2],
    ]


def _rotate(phi: float, theta: float, psi: float, v0: float, v1: float, v2: float,
            transpose: bool) -> tuple[float, float, float]:
    """R v (world from body) or, ``transpose``, Rᵀ v (body from world), R = Rz(ψ) Ry(θ) Rx(φ).

    Scalar operations in a fixed order (no BLAS), so the compiled closed loop
    (``ftquad_control.compiled.odometry_kernel``) repeats them bit for bit: with the recovery phase the
    headless runner passes each state through the odometry message as the path follower node reads it.
    """
    r = _rotation_rows(phi, theta, psi)
    if transpose:
        r = [[r[0][0], r[1][0], r[2][0]], [r[0][1], r[1][1], r[2][1]], [r[0][2], r[1][2], r[2][2]]]
    v0, v1, v2 = float(v0), float(v1), float(v2)
    return tuple(row[0] * v0 + row[1] * v1 + row[2] * v2 for row in r)


def _state_vector(state: Sequence[float], what: str) -> np.ndarray:
    x = np.asarray(state, dtype=float).reshape(-1)
    if x.shape != (12,):
        raise ConversionError(
            f"{what}: expected the 12-state (φ, θ, ψ, p, q, r, x, y, z, ẋ, ẏ, ż), got shape {x.shape}")
    return x


# --- odometry (users, tools) ------------------------------------------------------------------

def odometry_from_state(state: Sequence[float], stamp_ns: int, frame_id: str = WORLD_FRAME,
                        child_frame_id: str = BODY_FRAME) -> Odometry:
    """nav_msgs/Odometry of a 12-state: pose in the world frame, twist in the body frame.

    twist.linear = Rᵀ v (world velocity expressed in body FRD), twist.angular = (p, q, r).
    Covariances are left zero (unknown).
    """
    x = _state_vector(state, "state")
    msg = Odometry()
    msg.header.stamp = time_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    p = msg.pose.pose.position
    p.x, p.y, p.z = float(x[6]), float(x[7]), float(x[8])
    q = msg.pose.pose.orientation
    q.x, q.y, q.z, q.w = quaternion_from_euler(x[0], x[1], x[2])
    v_body = _rotate(x[0], x[1], x[2], x[9], x[10], x[11], transpose=True)
    t = msg.twist.twist
    t.linear.x, t.linear.y, t.linear.z = (float(v) for v in v_body)
    t.angular.x, t.angular.y, t.angular.z = float(x[3]), float(x[4]), float(x[5])
    return msg


def _check_frames(msg: Odometry) -> None:
    if msg.header.frame_id != WORLD_FRAME or msg.child_frame_id != BODY_FRAME:
        raise ConversionError(
            f"odometry frames: expected {WORLD_FRAME!r} → {BODY_FRAME!r}, got "
            f"{msg.header.frame_id!r} → {msg.child_frame_id!r}"
        )


def check_odometry(msg: Odometry) -> None:
    """Raise ConversionError for an Odometry whose state a node may not act on: what
    :func:`state_from_odometry` refuses (wrong frames, a quaternion not finite or not of unit norm),
    or a position or twist that is not finite ("non-finite odometry"). For a reader that needs only
    some fields (the fault manager's body rates) without the Euler angles and the rotation into the
    world frame (a third of the conversion's time). The one state it passes that
    :func:`state_from_odometry` would make non-finite: a linear velocity so large (a component
    beyond about 6e307 m/s) that rotating it overflows."""
    _check_frames(msg)
    o = msg.pose.pose.orientation
    _unit_norm2(o.x, o.y, o.z, o.w)
    p, t = msg.pose.pose.position, msg.twist.twist
    v, w = t.linear, t.angular
    if not all(map(math.isfinite, (p.x, p.y, p.z, v.x, v.y, v.z, w.x, w.y, w.z))):
        raise ConversionError("non-finite odometry")


def state_from_odometry(msg: Odometry, yaw_reference: float | None = None) -> np.ndarray:
    """The 12-state of an Odometry message (inverse of :func:`odometry_from_state`, to a few ulp).

    Args:
        yaw_reference: ψ is unwrapped to the value closest to it (the previous yaw), rad.
    Raises ConversionError for wrong frames or a non-unit quaternion. Positions and twists are not
    checked: NaN/Inf come out as NaN/Inf (without a RuntimeWarning), for the caller's isfinite test.
    """
    _check_frames(msg)
    o = msg.pose.pose.orientation
    phi, theta, psi = euler_from_quaternion(o.x, o.y, o.z, o.w, yaw_reference)
    t = msg.twist.twist
    # a non-finite twist gives a non-finite state, quietly (float arithmetic does not warn)
    v_world = _rotate(phi, theta, psi, t.linear.x, t.linear.y, t.linear.z, transpose=False)
    p = msg.pose.pose.position
    return np.array([phi, theta, psi, t.angular.x, t.angular.y, t.angular.z, p.x, p.y, p.z, *v_world])


# --- rotors and wrench ------------------------------------------------------------------------

def _doubles(values: np.ndarray) -> array.array:
    return array.array("d", np.ascontiguousarray(values, dtype=np.float64).tobytes())


def _named(msg: JointState, names: Sequence[str], values, what: str, field: str) -> np.ndarray:
    got = list(msg.name)
    vals = np.frombuffer(values, dtype=np.float64) if isinstance(values, array.array) else np.asarray(values, float)
    if len(vals) != len(got):
        raise ConversionError(f"{what}: {len(got)} names but {len(vals)} {field} values")
    if got == list(names):
        return vals.copy()
    missing = [n for n in names if n not in got]
    if missing:
        raise ConversionError(f"{what}: missing entries {missing}; expected names {list(names)}")
    if len(got) != len(names) or len(set(got)) != len(got):
        extra = [n for n in got if n not in names or got.count(n) > 1]
        raise ConversionError(f"{what}: unexpected or repeated entries {sorted(set(extra))}; "
                              f"expected exactly the names {list(names)}")
    order = [got.index(n) for n in names]
    return vals[order].copy()


def rotor_message(thrusts: Sequence[float], stamp_ns: int, frame_id: str = BODY_FRAME) -> JointState:
    """sensor_msgs/JointState with name = m1..m4 and effort = thrusts, N (bit-exact)."""
    f = np.asarray(thrusts, dtype=float).reshape(-1)
    if f.shape != (4,):
        raise ConversionError(f"rotor thrusts: expected 4 values (m1..m4), got shape {f.shape}")
    msg = JointState()
    msg.header.stamp = time_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    msg.name = list(ROTOR_NAMES)
    msg.effort = _doubles(f)
    return msg


def rotors_from_message(msg: JointState) -> np.ndarray:
    """(m1, m2, m3, m4) thrusts of a rotor JointState, N (by name)."""
    return _named(msg, ROTOR_NAMES, msg.effort, "rotor thrusts", "effort")


def wrench_message(wrench: Sequence[float], stamp_ns: int, frame_id: str = BODY_FRAME) -> WrenchStamped:
    """WrenchStamped of (τf, τp, τq, τr): force (0, 0, −τf) N, torque (τp, τq, τr) N·m, body FRD."""
    w = np.asarray(wrench, dtype=float).reshape(-1)
    if w.shape != (4,):
        raise ConversionError(f"wrench: expected (τf, τp, τq, τr), got shape {w.shape}")
    msg = WrenchStamped()
    msg.header.stamp = time_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    msg.wrench.force.z = -float(w[0])
    msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = float(w[1]), float(w[2]), float(w[3])
    return msg


def wrench_from_message(msg: WrenchStamped) -> np.ndarray:
    """(τf, τp, τq, τr) of a :func:`wrench_message` (bit-exact)."""
    f, t = msg.wrench.force, msg.wrench.torque
    if f.x != 0.0 or f.y != 0.0:
        raise ConversionError(f"wrench: a quadrotor's force is along z_body only, got force ({f.x}, {f.y}, {f.z})")
    return np.array([-f.z, t.x, t.y, t.z])


# --- path -------------------------------------------------------------------------------------

def path_message(points: np.ndarray, stamp_ns: int, frame_id: str = WORLD_FRAME) -> Path:
    """nav_msgs/Path through ``points`` (n, 3), m; identity orientations."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise ConversionError(f"path: expected finite points of shape (n, 3), got shape {pts.shape}")
    msg = Path()
    msg.header.stamp = time_from_ns(stamp_ns)
    msg.header.frame_id = frame_id
    for x, y, z in pts:
        pose = PoseStamped()
        pose.header = msg.header
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = float(x), float(y), float(z)
        pose.pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


def points_from_path(msg: Path) -> np.ndarray:
    """(n, 3) positions of a Path, m."""
    return np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in msg.poses]).reshape(-1, 3)


# --- records as DiagnosticArray -------------------------------------------------------------

def _ros_string_problem(text: str) -> str:
    """Why ``text`` cannot travel as a ROS string ("" if it can)."""
    if "\x00" in text:
        return "ROS strings cannot hold NUL characters"
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return "ROS strings are UTF-8 and cannot hold unpaired surrogates"
    return ""


def _encode(value) -> str:
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, str):
        problem = _ros_string_problem(value)
        if problem:
            raise ConversionError(f"{value!r}: {problem}")
        return value
    if isinstance(value, (tuple, list)):
        return ",".join(_encode(v) for v in value)
    raise ConversionError(f"cannot encode {value!r} as a diagnostic value")


def _field_type_parts(type_text: str) -> tuple[str, str | None, bool]:
    """(kind, item kind, optional) of a record field's annotation: ``float | None`` gives
    ("float", None, True), ``tuple[bool, ...]`` ("tuple", "bool", False)."""
    t = type_text.replace(" ", "")
    optional = t.endswith("|None")
    base = t[: -len("|None")] if optional else t
    if base.startswith("tuple["):
        return "tuple", base[len("tuple["):].split(",")[0], optional
    return base, None, optional


def _decoder(type_text: str):
    base, item_kind, optional = _field_type_parts(type_text)

    def scalar(kind: str):
        if kind == "float":
            return float
        if kind == "int":
            return int
        if kind == "str":
            return str
        if kind == "bool":
            def parse_bool(text: str) -> bool:
                if text not in ("true", "false"):
                    raise ValueError(f"expected true or false, got {text!r}")
                return text == "true"
            return parse_bool
        raise ConversionError(f"unsupported record field type {type_text!r}")

    if base == "tuple":
        item = scalar(item_kind)

        def parse_tuple(text: str):
            return tuple(item(v) for v in text.split(",")) if text else ()
        parse = parse_tuple
    else:
        parse = scalar(base)
    if optional:
        return lambda text: None if text == "none" else parse(text)
    return parse


_DECODERS: dict[type, dict[str, object]] = {}


def _decoders(cls) -> dict[str, object]:
    if cls not in _DECODERS:
        _DECODERS[cls] = {f.name: _decoder(str(f.type)) for f in dataclasses.fields(cls) if f.name != "stamp_ns"}
    return _DECODERS[cls]


def record_message(record, hardware_id: str = "ftquad") -> DiagnosticArray:
    """A DiagnosticArray with one DiagnosticStatus holding the record's fields as key-values."""
    status = DiagnosticStatus()
    status.level = bytes([record.level()])
    status.name = record.NAME
    status.message = record.summary()
    status.hardware_id = hardware_id
    status.values = [
        KeyValue(key=f.name, value=_encode(getattr(record, f.name)))
        for f in dataclasses.fields(record) if f.name != "stamp_ns"
    ]
    msg = DiagnosticArray()
    msg.header.stamp = time_from_ns(record.stamp_ns)
    msg.status = [status]
    return msg


def record_from_message(msg: DiagnosticArray, expected: type | None = None):
    """The record of a :func:`record_message` (its class chosen by the status name).

    Raises ConversionError naming the status, key and value that do not parse (or that no ROS string
    holds: NUL, unpaired surrogates), or for a stamp that is no sim time (sec < 0, nanosec ≥ 1e9).
    """
    if len(msg.status) != 1:
        raise ConversionError(f"diagnostic record: expected exactly one DiagnosticStatus, got {len(msg.status)}")
    status = msg.status[0]
    cls = RECORD_TYPES.get(status.name)
    if cls is None:
        raise ConversionError(f"diagnostic record: unknown status name {status.name!r}; known: {sorted(RECORD_TYPES)}")
    if expected is not None and cls is not expected:
        raise ConversionError(f"diagnostic record: expected {expected.NAME!r}, got {status.name!r}")
    stamp = msg.header.stamp
    if stamp.sec < 0 or not 0 <= stamp.nanosec < _NS:
        raise ConversionError(f"{status.name}: stamp (sec {stamp.sec}, nanosec {stamp.nanosec}) is no sim time "
                              f"(sec ≥ 0, 0 ≤ nanosec < 1e9)")
    decoders = _decoders(cls)
    kwargs = {}
    for kv in status.values:
        parse = decoders.get(kv.key)
        if parse is None:
            continue  # unknown keys are tolerated (newer publishers)
        try:
            problem = _ros_string_problem(kv.value)
            if problem:
                raise ValueError(problem)
            kwargs[kv.key] = parse(kv.value)
        except ValueError as exc:
            raise ConversionError(f"{status.name}: key {kv.key!r} has value {kv.value!r}: {exc}") from None
    return cls(stamp_ns=ns_from_time(stamp), **kwargs)


def record_problem(msg: DiagnosticArray, record, finite: Sequence[str] | None = None) -> str:
    """Why a record decoded from ``msg`` must not be acted on ("" if it may).

    :func:`record_from_message` is lenient, so that newer and older publishers interoperate: it
    fills a missing key with its default (a missing ``announced_rotor`` reads as 0, a recovery),
    keeps the last of repeated keys and parses "nan" and "inf". A node about to act on a record
    asks this instead: every field of the record present exactly once (a field the record class lists
    in ``ADDED_KEYS``, added in a later release, may be missing), and the ``finite`` fields
    (default: every float field) finite numbers. A node names the fields it acts on where others
    may be NaN by contract (a controller status's λ* when the projection failed).
    """
    keys = [kv.key for kv in msg.status[0].values]
    added = getattr(type(record), "ADDED_KEYS", frozenset())
    for f in dataclasses.fields(record):
        if f.name == "stamp_ns":
            continue
        count = keys.count(f.name)
        if count == 0 and f.name in added:
            continue  # an older publisher's message: the field keeps its default
        if count != 1:
            return f"key {f.name!r} is {'missing' if count == 0 else 'repeated'}"
    return float_problem(record, finite)


def float_problem(record, finite: Sequence[str] | None = None) -> str:
    """The part of :func:`record_problem` that looks at values: the ``finite`` fields (default every
    float field) must be finite numbers ("" if they are)."""
    for f in dataclasses.fields(record):
        if f.name == "stamp_ns" or (finite is not None and f.name not in finite):
            continue
        value = getattr(record, f.name)
        values = value if isinstance(value, tuple) else (value,)
        if any(isinstance(v, float) and not math.isfinite(v) for v in values):
            return f"{f.name} is {value!r}"
    return ""


def diagnostic_record(msg: DiagnosticArray, cls: type, finite: Sequence[str] | None = None):
    """(record, problem): :func:`record_from_message` expecting ``cls``, then :func:`record_problem`
    (raises ConversionError as record_from_message)."""
    record = record_from_message(msg, cls)
    return record, record_problem(msg, record, finite)
