"""The per-tick messages as CDR bytes, without building ROS Python messages (issue 13).

A lockstep tick is mostly message handling, and most of that is Python-object churn: an
``nav_msgs/Odometry`` built by :func:`ftquad_msgs_py.converters.odometry_from_state` and then
serialized is a dozen nested message objects and two 36-element covariance arrays (≈ 60 µs), and
deserializing one on the other side builds them all again (≈ 55 µs). The hot path of the loop
(odometry out of the plant into the follower and the fault manager, rotor commands back, applied
thrusts out) instead writes and reads the CDR bytes directly:

* :func:`odometry_bytes`, :func:`rotor_bytes`, :func:`wrench_bytes`, :func:`clock_bytes`,
  :func:`record_bytes` (the status records' ``diagnostic_msgs/DiagnosticArray``): the message the
  converters build, as CDR bytes
  (deserialized, it is that message: tested; padding bytes are zero), published raw
  (``Publisher.publish(bytes)``): the wire format, and every subscriber, are unchanged.
* :func:`odometry_view`, :func:`joint_state_view`, :func:`diagnostic_view`: read a raw
  subscription's bytes into a light object with the message's attribute paths
  (``msg.header.stamp.sec``, ``msg.pose.pose.orientation.w``, ``msg.effort``,
  ``msg.status[0].values``...), which the converters and the nodes' checks take as they take the
  message itself. Malformed bytes raise ``ConversionError``.
* :func:`read_record`, :func:`decode_record`: a status record straight from its bytes in one pass
  (:func:`record_from_cdr`) when they are laid out as :func:`record_bytes` writes them, else through
  :func:`diagnostic_view` and the converters, which name what they refuse.

Little-endian plain CDR (XCDR1, what rmw_fastrtps writes); big-endian input is read too.
"""

from __future__ import annotations

import array
import struct
from collections.abc import Sequence
from types import SimpleNamespace
from typing import Any

import numpy as np

from .converters import (
    ConversionError,
    _decoders,
    _encode,
    _field_type_parts,
    _rotate,
    diagnostic_record,
    float_problem,
    ns_from_time,
    quaternion_from_euler,
    record_from_message,
    rotors_from_message,
)
from .topics import BODY_FRAME, ROTOR_NAMES, WORLD_FRAME

__all__ = ["clock_bytes", "odometry_bytes", "rotor_bytes", "wrench_bytes", "record_bytes", "restamped", "odometry_view",
           "joint_state_view", "rotor_command", "diagnostic_view", "record_from_cdr", "read_record",
           "decode_record"]

_NS = 1_000_000_000
_HEADER_LE = b"\x00\x01\x00\x00"  # encapsulation: CDR little endian, no options
_STAMP = struct.Struct("<iI")  # builtin_interfaces/Time: sec, nanosec
_U32 = struct.Struct("<I")
_PACK_U32, _UNPACK_U32 = _U32.pack, _U32.unpack_from


def _pad(buf: bytearray, align: int) -> None:
    """Pad to ``align`` relative to the payload start (after the 4-byte encapsulation)."""
    buf.extend(bytes(-(len(buf) - 4) % align))


def _string(buf: bytearray, s: str) -> None:
    raw = s.encode()
    _pad(buf, 4)
    buf.extend(_PACK_U32(len(raw) + 1))
    buf.extend(raw)
    buf.append(0)


def _stamp_bytes(stamp_ns: int) -> bytes:
    """A builtin_interfaces/Time of integer nanoseconds as CDR bytes."""
    sec, nanosec = divmod(int(stamp_ns), _NS)
    return _STAMP.pack(sec, nanosec)


def _stamp(buf: bytearray, stamp_ns: int, frame_id: str) -> None:
    buf.extend(_stamp_bytes(stamp_ns))
    _string(buf, frame_id)


def clock_bytes(stamp_ns: int) -> bytes:
    """The CDR bytes of :func:`~ftquad_msgs_py.converters.clock_message` (a ``rosgraph_msgs/Clock``)."""
    return _HEADER_LE + _stamp_bytes(stamp_ns)


#: Odometry after the frames: pose (position, orientation), its 36 zero covariances, twist, 36 zeros.
_POSE_TWIST = struct.Struct("<7d288x6d288x")
_AFTER_STAMP: dict[tuple[str, str], bytes] = {}


def _after_stamp(key, build) -> bytes:
    """The bytes of a message between its stamp and its numbers (frames, names, their padding):
    constant for given frames, built once by ``build(buf)`` after a header and a zero stamp."""
    part = _AFTER_STAMP.get(key)
    if part is None:
        buf = bytearray(_HEADER_LE)
        buf.extend(_stamp_bytes(0))
        build(buf)
        part = _AFTER_STAMP[key] = bytes(buf[4 + _STAMP.size:])
    return part


def odometry_bytes(state: Sequence[float], stamp_ns: int, frame_id: str = WORLD_FRAME,
                   child_frame_id: str = BODY_FRAME) -> bytes:
    """The CDR bytes of :func:`~ftquad_msgs_py.converters.odometry_from_state` (same arguments)."""
    x = np.asarray(state, dtype=float).reshape(-1)
    if x.shape != (12,):
        raise ConversionError(
            f"state: expected the 12-state (φ, θ, ψ, p, q, r, x, y, z, ẋ, ẏ, ż), got shape {x.shape}")
    v = x.tolist()
    q = quaternion_from_euler(v[0], v[1], v[2])
    v_body = _rotate(v[0], v[1], v[2], v[9], v[10], v[11], transpose=True)

    def frames(buf: bytearray) -> None:
        _string(buf, frame_id)
        _string(buf, child_frame_id)
        _pad(buf, 8)

    return b"".join((_HEADER_LE, _stamp_bytes(stamp_ns), _after_stamp(("odom", frame_id, child_frame_id), frames),
                     _POSE_TWIST.pack(v[6], v[7], v[8], *q, *v_body, v[3], v[4], v[5])))


def _four(values: Sequence[float], expected: str) -> np.ndarray:
    """``values`` as 4 floats, or ConversionError "<expected>, got shape ..."."""
    v = np.asarray(values, dtype=float).reshape(-1)
    if v.shape != (4,):
        raise ConversionError(f"{expected}, got shape {v.shape}")
    return v


_EFFORT = struct.Struct("<4d")


def _rotor_prefix(frame_id: str) -> bytes:
    """A rotor JointState's bytes between its stamp and its efforts (frame, joint names m1..m4, empty
    positions and velocities, the effort count, their padding)."""

    def names(buf: bytearray) -> None:
        _string(buf, frame_id)
        _pad(buf, 4)
        buf.extend(_PACK_U32(len(ROTOR_NAMES)))
        for name in ROTOR_NAMES:
            _string(buf, name)
        _pad(buf, 4)
        buf.extend(struct.pack("<II", 0, 0))  # position[], velocity[]: empty
        buf.extend(_PACK_U32(4))
        _pad(buf, 8)

    return _after_stamp(("rotors", frame_id), names)


def rotor_bytes(thrusts: Sequence[float], stamp_ns: int, frame_id: str = BODY_FRAME) -> bytes:
    """The CDR bytes of :func:`~ftquad_msgs_py.converters.rotor_message` (same arguments)."""
    f = _four(thrusts, "rotor thrusts: expected 4 values (m1..m4)")
    return b"".join((_HEADER_LE, _stamp_bytes(stamp_ns), _rotor_prefix(frame_id), _EFFORT.pack(*f.tolist())))


def rotor_command(data) -> tuple[int, np.ndarray]:
    """(stamp ns, thrusts (4,) N in m1..m4 order) of a rotor JointState arriving as raw bytes (or as
    a message), as ``converters.rotors_from_message`` reads it (by name; ConversionError naming what
    breaks the contract). The bytes :func:`rotor_bytes` writes for the body frame are read in one
    unpack (1.3 against 12.5 µs for rclpy's deserialization and the converter); anything else goes
    through :func:`joint_state_view`."""
    if isinstance(data, bytes):
        prefix = _rotor_prefix(BODY_FRAME)
        start = 4 + _STAMP.size
        if (len(data) == start + len(prefix) + _EFFORT.size and data[:4] == _HEADER_LE
                and data[start:start + len(prefix)] == prefix):
            sec, nanosec = _STAMP.unpack_from(data, 4)
            return sec * _NS + nanosec, np.array(_EFFORT.unpack_from(data, start + len(prefix)))
        data = joint_state_view(data)
    return ns_from_time(data.header.stamp), rotors_from_message(data)


def wrench_bytes(wrench: Sequence[float], stamp_ns: int, frame_id: str = BODY_FRAME) -> bytes:
    """The CDR bytes of :func:`~ftquad_msgs_py.converters.wrench_message` (same arguments)."""
    w = _four(wrench, "wrench: expected (τf, τp, τq, τr)")
    buf = bytearray(_HEADER_LE)
    _stamp(buf, stamp_ns, frame_id)
    _pad(buf, 8)
    buf.extend(struct.pack("<6d", 0.0, 0.0, -float(w[0]), float(w[1]), float(w[2]), float(w[3])))
    return bytes(buf)


_FIELDS: dict[type, tuple[tuple[str, bytes], ...]] = {}
_ZEROS = (b"", b"\0", b"\0\0", b"\0\0\0")
# A status record after the encapsulation and the stamp: frame_id "" (length 1, NUL), padding, one status.
_EMPTY_FRAME_ONE_STATUS = b"\x01\x00\x00\x00\x00\x00\x00\x00\x01\x00\x00\x00"


def _cdr_string(s: str) -> bytes:
    """A CDR string without its alignment: length (NUL included), UTF-8 bytes, NUL."""
    raw = s.encode()
    return _PACK_U32(len(raw) + 1) + raw + b"\0"


def _record_fields(cls) -> tuple[tuple[str, bytes], ...]:
    """(field name, its key as a CDR string) of a record class, stamp_ns left out; cached."""
    fields = _FIELDS.get(cls)
    if fields is None:
        import dataclasses

        names = [f.name for f in dataclasses.fields(cls) if f.name != "stamp_ns"]
        fields = _FIELDS[cls] = tuple((n, _cdr_string(n)) for n in names)
    return fields


def _value_text(value) -> str:
    """``converters._encode`` for the exact types a record's per-tick fields hold (a float
    ``repr``, an int ``str``, a bool ``true``/``false``, a tuple of them), without its chain of
    isinstance checks; anything else (strings, numpy scalars, None) goes through it."""
    kind = value.__class__
    if kind is float:
        return repr(value)
    if kind is int:
        return str(value)
    if kind is bool:
        return "true" if value else "false"
    if kind is tuple:
        return ",".join(map(_value_text, value))
    return _encode(value)


#: cls → (bytes, record) of the last record of that class this process encoded with plain values
#: (see :func:`record_bytes`). A reader in the same process (``ftquad_run --in-process``, ``ftquad_nodes``)
#: that takes exactly those bytes gets the record back without decoding them (record_from_cdr),
#: much as rclcpp's intra-process delivery hands over the message itself (rclpy has none): equal
#: bytes are the encoding of that record, and a plain record is what decoding them gives.
_ENCODED: dict[type, tuple[bytes, Any]] = {}
_KINDS = {"float": float, "int": int, "bool": bool, "str": str, "tuple": tuple}
_FIELD_KINDS: dict[type, tuple[tuple[type, type | None], ...]] = {}


def _field_kinds(cls) -> tuple[tuple[type, type | None], ...]:
    """(class, item class) of what decoding gives each field of ``cls`` (stamp_ns left out), from its
    annotation: ``float`` (float, None), ``tuple[bool, ...]`` (tuple, bool); cached."""
    kinds = _FIELD_KINDS.get(cls)
    if kinds is None:
        import dataclasses

        out = []
        for f in dataclasses.fields(cls):
            if f.name != "stamp_ns":
                kind, item, _ = _field_type_parts(str(f.type))  # as converters._decoder reads it
                out.append((_KINDS[kind], None if item is None else _KINDS[item]))
        kinds = _FIELD_KINDS[cls] = tuple(out)
    return kinds


#: (record class, hardware_id) → how record_bytes writes it: see :func:`_record_plan`.
_RECORD_PLANS: dict[tuple[type, str], tuple] = {}
#: Classes whose equal values have equal text (a float too, but for 0.0 / -0.0 and NaN: not kept).
_KEPT_CLASSES = (int, bool, str, float)


def _record_plan(cls, hardware_id: str) -> tuple:
    """What does not change between two records of ``cls``: the fields' getter; each key as a CDR
    string with the padding before it (one per alignment, 0..3 bytes) and after it (its value
    starts 4-aligned); the name, the hardware id and the field count as CDR bytes; the class each
    field decodes to (:func:`_field_kinds`); and, per field, the last value written with its
    bytes (a value that repeats, a mode or a flag, is not formatted again)."""
    import operator

    fields = _record_fields(cls)
    names = [name for name, _ in fields]
    getter = operator.attrgetter(*names)
    if len(names) == 1:  # attrgetter of one name gives the value, not a tuple
        one = getter

        def getter(record):
            return (one(record),)
    keys = tuple(tuple(_ZEROS[pad] + key + _ZEROS[-len(key) % 4] for pad in range(4)) for _, key in fields)
    plan = (getter, keys, b"\0\0\0" + _cdr_string(cls.NAME), _cdr_string(hardware_id), _PACK_U32(len(fields)),
            _field_kinds(cls), [None] * len(fields))
    _RECORD_PLANS[(cls, hardware_id)] = plan
    return plan


def record_bytes(record, hardware_id: str = "ftquad") -> bytes:
    """The CDR bytes of :func:`~ftquad_msgs_py.converters.record_message` (same arguments)."""
    cls = record.__class__
    plan = _RECORD_PLANS.get((cls, hardware_id)) or _record_plan(cls, hardware_id)
    getter, keys, name, hardware, count, kinds, kept = plan
    buf = bytearray(_HEADER_LE)
    buf += _stamp_bytes(record.stamp_ns)
    buf += _EMPTY_FRAME_ONE_STATUS
    buf.append(record.level())
    buf += name  # after the level byte at 25: 3 bytes to the next 4-aligned offset
    # Every string starts 4-aligned (relative to the payload, which starts 4-aligned itself).
    buf += _ZEROS[-len(buf) % 4]
    raw = record.summary().encode()
    buf += _PACK_U32(len(raw) + 1)
    buf += raw
    buf += b"\0"
    buf += _ZEROS[-len(buf) % 4]
    buf += hardware
    buf += _ZEROS[-len(buf) % 4]
    buf += count
    plain = True  # every value of the class decoding gives (see _ENCODED)
    for i, value in enumerate(getter(record)):
        buf += keys[i][-len(buf) % 4]
        kind = value.__class__
        last = kept[i]
        if last is not None and last[0] is kind and last[1] == value and (kind is not float or value):
            buf += last[2]
            plain = plain and last[3]
            continue
        raw = _value_text(value).encode()  # _cdr_string inlined
        text = _PACK_U32(len(raw) + 1) + raw + b"\0"
        buf += text
        field_kind, item = kinds[i]
        is_plain = kind is field_kind and (item is None or all(v.__class__ is item for v in value))
        plain = plain and is_plain
        if kind in _KEPT_CLASSES:
            kept[i] = (kind, value, text, is_plain)
    data = bytes(buf)
    if plain:
        _ENCODED[cls] = (data, record)
    return data


def restamped(data: bytes, stamp_ns: int) -> bytes:
    """The bytes of a message this module wrote (a header stamp first: odometry, rotors, wrench,
    records) with another stamp, ns: for a message that repeats except for its stamp, such as a
    rotor health that holds for a whole run, ~0.4 µs against a record's ~8 µs."""
    return data[:4] + _stamp_bytes(stamp_ns) + data[12:]


class _Reader:
    __slots__ = ("data", "off", "end")

    def __init__(self, data: bytes):
        if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
            raise ConversionError("not a plain CDR message (encapsulation header)")
        self.data = data
        self.off = 4
        self.end = "<" if data[1] else ">"

    def align(self, n: int) -> None:
        self.off += -(self.off - 4) % n

    def take(self, fmt: str, size: int, align: int):
        self.align(align)
        values = struct.unpack_from(self.end + fmt, self.data, self.off)
        self.off += size
        return values

    def string(self) -> str:
        (n,) = self.take("I", 4, 4)
        if n == 0 or self.off + n > len(self.data):
            raise ConversionError("malformed CDR string")
        raw = self.data[self.off:self.off + n - 1]
        self.off += n
        return raw.decode()

    def header(self) -> SimpleNamespace:
        sec, nanosec = self.take("iI", 8, 4)
        return SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nanosec), frame_id=self.string())

    def doubles(self) -> array.array:
        (n,) = self.take("I", 4, 4)
        if n:
            self.align(8)
        if self.off + 8 * n > len(self.data):
            raise ConversionError("malformed CDR sequence")
        values = array.array("d", self.data[self.off:self.off + 8 * n])
        if self.end == ">":
            values.byteswap()
        self.off += 8 * n
        return values


def _vec(values) -> SimpleNamespace:
    return SimpleNamespace(x=values[0], y=values[1], z=values[2])


#: (bytes, view) of the last odometry :func:`odometry_view` decoded: in one process the follower and
#: the fault manager are handed the same sample (``ftquad_run --in-process``, ``ftquad_nodes``).
_LAST_ODOMETRY: tuple = (None, None)


def odometry_view(data: bytes) -> SimpleNamespace:
    """A raw ``nav_msgs/Odometry``'s header, frames, pose and twist (covariances skipped) with the
    message's attribute paths. Raises ConversionError for bytes that are not one.

    The view is read-only by contract: bytes equal to the last ones decoded in this process give
    that very view again (a second reader of one sample does not decode it again)."""
    global _LAST_ODOMETRY
    last_data, last_view = _LAST_ODOMETRY  # one tuple, swapped whole: a reader on another thread sees a pair
    if data == last_data:
        return last_view
    view = _decode_odometry(data)
    _LAST_ODOMETRY = (data, view)
    return view


def _decode_odometry(data: bytes) -> SimpleNamespace:
    try:
        r = _Reader(data)
        header = r.header()
        child = r.string()
        pose = r.take("7d", 56, 8)
        r.off += 36 * 8
        twist = r.take("6d", 48, 8)
        r.off += 36 * 8
        if r.off > len(data):
            raise ConversionError("truncated Odometry")
    except (struct.error, UnicodeDecodeError) as exc:
        raise ConversionError(f"malformed Odometry bytes: {exc}") from None
    q = SimpleNamespace(x=pose[3], y=pose[4], z=pose[5], w=pose[6])
    return SimpleNamespace(
        header=header, child_frame_id=child,
        pose=SimpleNamespace(pose=SimpleNamespace(position=_vec(pose[0:3]), orientation=q)),
        twist=SimpleNamespace(twist=SimpleNamespace(linear=_vec(twist[0:3]), angular=_vec(twist[3:6]))))


def odometry_or_warn(data, logger):
    """A node's odometry sample as a message view: a message object handed in directly is returned as
    it is, raw bytes become :func:`odometry_view`; bytes that are not an Odometry give a throttled
    "ignoring odometry: ..." warning on ``logger`` and None (the caller counts what it refused)."""
    if not isinstance(data, bytes):
        return data
    try:
        return odometry_view(data)
    except ConversionError as exc:
        logger.warning(f"ignoring odometry: {exc}", throttle_duration_sec=1.0)
        return None


def joint_state_view(data: bytes) -> SimpleNamespace:
    """A raw ``sensor_msgs/JointState``'s header, names, positions, velocities and efforts with the
    message's attribute paths. Raises ConversionError for bytes that are not one."""
    try:
        r = _Reader(data)
        header = r.header()
        (count,) = r.take("I", 4, 4)
        if count > len(data):
            raise ConversionError("malformed JointState names")
        names = [r.string() for _ in range(count)]
        position, velocity, effort = r.doubles(), r.doubles(), r.doubles()
    except (struct.error, UnicodeDecodeError) as exc:
        raise ConversionError(f"malformed JointState bytes: {exc}") from None
    return SimpleNamespace(header=header, name=names, position=position, velocity=velocity, effort=effort)


def diagnostic_view(data: bytes) -> SimpleNamespace:
    """A raw ``diagnostic_msgs/DiagnosticArray`` (header, every status with its level, name,
    message, hardware id and key-values) with the message's attribute paths, for
    :func:`~ftquad_msgs_py.converters.record_from_message`. Raises ConversionError for bytes that
    are not one."""
    try:
        r = _Reader(data)
        header = r.header()
        (count,) = r.take("I", 4, 4)
        if count > len(data):
            raise ConversionError("malformed DiagnosticArray")
        statuses = []
        for _ in range(count):
            (level,) = r.take("B", 1, 1)
            name, message, hardware_id = r.string(), r.string(), r.string()
            (n,) = r.take("I", 4, 4)
            if n > len(data):
                raise ConversionError("malformed DiagnosticStatus values")
            values = [SimpleNamespace(key=r.string(), value=r.string()) for _ in range(n)]
            statuses.append(SimpleNamespace(level=bytes([level]), name=name, message=message,
                                            hardware_id=hardware_id, values=values))
    except (struct.error, UnicodeDecodeError) as exc:
        raise ConversionError(f"malformed DiagnosticArray bytes: {exc}") from None
    return SimpleNamespace(header=header, status=statuses)


def _cdr_bytes_at(data: bytes, off: int) -> tuple[bytes, int]:
    """The bytes of the CDR string at ``off`` (4-aligned first; NUL dropped) and the offset after it."""
    off += -(off - 4) % 4
    (n,) = _UNPACK_U32(data, off)
    end = off + 4 + n
    if n == 0 or end > len(data) or data[end - 1] != 0:
        raise ValueError("malformed string")
    return data[off + 4:end - 1], end


def record_from_cdr(data: bytes, cls):
    """The ``cls`` record of raw DiagnosticArray bytes laid out exactly as :func:`record_bytes` writes
    one (little endian, one status named ``cls.NAME``, every field once, in the class's order, sim-time
    stamp), or None when the bytes deviate in any way; the general path (:func:`diagnostic_view`,
    ``converters.record_from_message``) then decides, and names what it refuses. Values parse as
    record_from_message parses them, in about half the time of the general path (a lockstep tick
    decodes two or three records: a controller status 17 instead of 39 µs here). The very bytes
    this process last wrote for ``cls`` give that record itself, not decoded (``_ENCODED``)."""
    encoded = _ENCODED.get(cls)
    if encoded is not None and encoded[0] == data:
        return encoded[1]
    fields = _record_fields(cls)
    decoders = _decoders(cls)
    try:
        if data[:4] != _HEADER_LE or data[12:24] != _EMPTY_FRAME_ONE_STATUS:
            return None
        sec, nanosec = _STAMP.unpack_from(data, 4)
        if sec < 0 or nanosec >= _NS:
            return None
        name, off = _cdr_bytes_at(data, 25)  # after the status's level byte
        if name != cls.NAME.encode():
            return None
        for _ in range(2):  # message, hardware_id: not read, but text (UTF-8) as in any DiagnosticStatus
            text, off = _cdr_bytes_at(data, off)
            text.decode()
        off += -(off - 4) % 4
        (count,) = _UNPACK_U32(data, off)
        off += 4
        if count != len(fields):
            return None
        kwargs = {}
        size = len(data)
        for field_name, key in fields:  # (the hot loop of a tick's decoding: inlined _cdr_bytes_at)
            off += -off % 4  # the payload starts at 4: aligned to 4 relative to it is aligned to 4
            end = off + len(key)
            if data[off:end] != key:
                return None
            end += -end % 4
            (n,) = _UNPACK_U32(data, end)
            start, off = end + 4, end + 4 + n
            if n == 0 or off > size or data[off - 1] != 0:
                return None
            raw = data[start:off - 1]
            if b"\0" in raw:
                return None
            kwargs[field_name] = decoders[field_name](raw.decode())
        if off != size:
            return None
        return cls(stamp_ns=sec * _NS + nanosec, **kwargs)
    except (ValueError, struct.error, UnicodeDecodeError):
        return None


# cls → (the bytes after the stamp, the record, finite, its float problem) of the last record
# decoded by the fast path: most ticks repeat the last tick's health and diagnosis, stamp apart
_LAST_RECORD: dict[type, tuple] = {}


def _repeated_record(data: bytes, cls):
    """The last fast-path ``cls`` record with this message's stamp, if the message repeats it
    (every byte after the stamp equal, a valid sim-time stamp), else None; and that entry."""
    last = _LAST_RECORD.get(cls)
    if last is None or data[12:] != last[0] or data[:4] != _HEADER_LE:
        return None, None
    sec, nanosec = _STAMP.unpack_from(data, 4)
    if sec < 0 or nanosec >= _NS:
        return None, None
    record = object.__new__(cls)  # the frozen record's fields, its stamp replaced
    record.__dict__.update(last[1].__dict__)
    record.__dict__["stamp_ns"] = sec * _NS + nanosec
    return record, last


def _fast_record(data: bytes, cls):
    """record_from_cdr, through the repeat cache."""
    record, _ = _repeated_record(data, cls)
    if record is None:
        record = record_from_cdr(data, cls)
        if record is not None:
            _LAST_RECORD[cls] = (data[12:], record, None, None)
    return record


def read_record(data, cls):
    """``converters.record_from_message`` expecting ``cls`` for raw bytes (or a message), by
    :func:`record_from_cdr` when the bytes are laid out as this project writes them."""
    if isinstance(data, bytes):
        record = _fast_record(data, cls)
        if record is not None:
            return record
        data = diagnostic_view(data)
    return record_from_message(data, cls)


def decode_record(data, cls, finite=None):
    """(record, problem) of a ``cls`` record arriving as raw bytes (or as a message): the record of
    ``converters.diagnostic_record`` with the same checks (``problem`` "" when the record may be
    acted on; ConversionError for what is no such record), by :func:`record_from_cdr` when the
    bytes are laid out as this project writes them (every field present once: only the
    ``finite`` fields are left to check)."""
    if isinstance(data, bytes):
        record, last = _repeated_record(data, cls)
        if record is not None and last[2] == finite and last[3] is not None:
            return record, last[3]
        if record is None:
            record = record_from_cdr(data, cls)
        if record is not None:
            problem = float_problem(record, finite)
            _LAST_RECORD[cls] = (data[12:], record, finite, problem)
            return record, problem
        data = diagnostic_view(data)
    return diagnostic_record(data, cls, finite)
