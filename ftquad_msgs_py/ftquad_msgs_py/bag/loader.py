"""Load a bag into numpy arrays keyed by topic and field.

``load_bag(path)`` returns a :class:`Bag`: ``bag["/ftquad/odom"]["pose.pose.position.x"]`` is a
(N,) float64 array, ``bag["/ftquad/odom"].log_time`` the (N,) int64 receive times, ns.

How it is fast. Messages are decoded from their CDR bytes with numpy, not one by one: messages of
a topic whose layout is the same (same length, same string and sequence lengths; ftquad's
odometry, states, rotor thrusts, wrenches and clock all are) are stacked into one (N, bytes)
matrix and every field is one strided view of it. The layout is computed once per group from the
schema stored in the bag (so the loader needs no message package installed), and the group is
checked by comparing every row's length prefixes with the first row's. DiagnosticArray (whose
key-value strings change length every message) has a dedicated parser that yields one array per
key, typed from the ftquad record definitions when the status name is one of them.

Field names are dotted paths of the message definition: ``header.stamp.sec``,
``pose.covariance`` (N, 36). A sequence (or fixed array) of messages adds a dimension to the
fields under it: a Path's ``poses.pose.position.x`` is (N, M). When messages of one topic differ
in such a length, the field is an object array of per-message arrays.

Derived fields (ftquad conventions: world NED, body FRD, ZYX Euler angles):

- every type with a header: ``time`` = header stamp, s; Clock: ``time`` = the clock, s;
- nav_msgs/Odometry: ``position`` (N, 3) m, ``quaternion`` (N, 4) x, y, z, w, ``euler`` (N, 3)
  φ, θ, ψ rad (ψ unwrapped), ``velocity_body`` (N, 3) m/s (the twist, body frame), ``velocity``
  (N, 3) m/s world (R(q) v_body), ``body_rates`` (N, 3) p, q, r rad/s;
- sensor_msgs/JointState: ``names`` (the joint names of the first message) and, when all messages
  have them, ``position.<name>``, ``velocity.<name>``, ``effort.<name>`` (N,) (so rotor thrusts are
  ``effort.m1`` ... and the 12-state is ``position.phi`` ...);
- geometry_msgs/WrenchStamped: ``force``, ``torque`` (N, 3);
- nav_msgs/Path: ``points`` (N, M, 3) (object array of (M, 3) if M varies);
- diagnostic_msgs/DiagnosticArray: ``level``, ``name``, ``message``, ``hardware_id`` and one array
  per key-value key (floats for numbers with NaN for ``none``, bools, ints, strings, (N, k) for
  comma-separated tuples of ftquad records).

Errors: a missing, empty or corrupt bag raises :class:`~ftquad_msgs_py.bag.reader.BagError` with the
path and the problem, and so does a bag of another format (rosbag2 sqlite3, ROS 1), naming it. A
truncated file (recorder killed) loads up to its last complete chunk; ``Bag.truncated`` and
``Bag.warnings`` say so. A topic that cannot be decoded (not ROS 2 CDR, no or a foreign schema, a
schema its messages do not fit) keeps its times, has no fields, and ``Bag.warnings`` says why. A
valid bag without messages loads empty, with a warning.

No rclpy import.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import re
import struct
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ftquad_msgs_py.bag.reader import BagError, BagReader, BagTopic

__all__ = ["Bag", "TopicData", "BagError", "load_bag", "parse_schema", "SchemaError",
           "decode_cdr_messages", "euler_from_quaternions"]

_LOG = logging.getLogger(__name__)

# ---------------------------------------------------------------------------------------------
# .msg schema parsing (from the text stored in the bag)
# ---------------------------------------------------------------------------------------------

_PRIMITIVE: dict[str, tuple[str, int]] = {  # type -> (numpy dtype, size = alignment)
    "bool": ("?", 1), "byte": ("u1", 1), "char": ("u1", 1), "int8": ("i1", 1), "uint8": ("u1", 1),
    "int16": ("<i2", 2), "uint16": ("<u2", 2), "int32": ("<i4", 4), "uint32": ("<u4", 4),
    "int64": ("<i8", 8), "uint64": ("<u8", 8), "float32": ("<f4", 4), "float64": ("<f8", 8),
}
_STRING = ("string", "wstring")
_SEPARATOR = re.compile(r"^={10,}\s*$", re.M)
_FIELD = re.compile(
    r"^\s*(?P<type>[A-Za-z][A-Za-z0-9_/]*)(?:<=\d+)?(?P<array>\[(?:<=)?\d*\])?\s+(?P<name>[A-Za-z][A-Za-z0-9_]*)"
    r"(?P<rest>.*)$")


class SchemaError(ValueError):
    """A schema the loader cannot parse or a message that does not fit its schema."""


@dataclass(frozen=True)
class _Field:
    name: str
    base: str                 # primitive name, 'string'/'wstring', or 'pkg/Type'
    array: str | None         # None, 'fixed', 'sequence'
    size: int                 # fixed array length (0 otherwise)


def _resolve(base: str, package: str, known: Mapping[str, Any]) -> str:
    if base in _PRIMITIVE or base in _STRING:
        return base
    if "/" in base:
        parts = base.split("/")
        return f"{parts[0]}/{parts[-1]}"
    if base == "Header" and f"{package}/Header" not in known:
        return "std_msgs/Header"
    return f"{package}/{base}"


def parse_schema(type_name: str, text: str) -> dict[str, list[_Field]]:
    """Field lists of the root type and of every ``MSG:`` section of a ros2msg schema text.

    Keys are ``pkg/Type`` (no ``/msg/``). Constants are skipped.
    """
    parts = type_name.split("/")
    if len(parts) < 2:
        raise SchemaError(f"type name {type_name!r} not understood")
    sections: list[tuple[str, str]] = []
    chunks = _SEPARATOR.split(text)
    sections.append((f"{parts[0]}/{parts[-1]}", chunks[0]))
    for chunk in chunks[1:]:
        body = chunk.lstrip("\n")
        first, _, rest = body.partition("\n")
        if not first.startswith("MSG:"):
            raise SchemaError(f"{type_name}: schema section does not start with 'MSG:' ({first[:40]!r})")
        name = first[4:].strip()
        p = name.split("/")
        sections.append((f"{p[0]}/{p[-1]}", rest))
    raw: dict[str, list[tuple[str, str | None, int, str]]] = {}
    for name, body in sections:
        fields = []
        for line in body.splitlines():
            line = line.split("#", 1)[0].rstrip()
            if not line.strip():
                continue
            m = _FIELD.match(line)
            if not m:
                raise SchemaError(f"{name}: cannot parse definition line {line.strip()!r}")
            rest = m.group("rest")
            if rest.lstrip().startswith("="):
                continue  # constant
            if m.group("name").isupper() and "=" in rest:
                continue
            arr = m.group("array")
            kind, size = None, 0
            if arr:
                inner = arr[1:-1]
                if inner and not inner.startswith("<="):
                    kind, size = "fixed", int(inner)
                else:
                    kind = "sequence"
            fields.append((m.group("type"), kind, size, m.group("name")))
        raw[name] = fields
    out: dict[str, list[_Field]] = {}
    for name, fields in raw.items():
        package = name.split("/")[0]
        out[name] = [_Field(fname, _resolve(base, package, raw), kind, size)
                     for base, kind, size, fname in fields]
    for name, fields in out.items():
        for f in fields:
            if f.base not in _PRIMITIVE and f.base not in _STRING and f.base not in out:
                raise SchemaError(f"{type_name}: {name}.{f.name} has type {f.base}, not defined in the schema")
    done: set[str] = set()

    def acyclic(name: str, inside: tuple[str, ...]) -> None:
        if name in inside:
            raise SchemaError(f"{type_name}: {' -> '.join((*inside, name))}: a type cannot contain itself")
        if name not in done:
            for f in out[name]:
                if f.base in out:
                    acyclic(f.base, (*inside, name))
            done.add(name)

    for name in out:
        acyclic(name, ())
    return out


# ---------------------------------------------------------------------------------------------
# CDR layout walking and vectorized extraction
# ---------------------------------------------------------------------------------------------

@dataclass
class _Layout:
    prefixes: list[int] = field(default_factory=list)                   # offsets of uint32 lengths
    leaves: dict[str, tuple[str, list[tuple[int, int]], bool]] = field(default_factory=dict)
    # path -> (dtype, [(offset, count)], scalar); strings use dtype 'str' and count = byte length


def _align(offset: int, n: int) -> int:
    # CDR (XCDR1) aligns relative to the end of the 4-byte encapsulation header.
    rel = offset - 4
    return offset + (-rel) % n


_EMPTY_SIZE = 8  # a message without fields: the header, one placeholder byte, padding


class _Walker:
    def __init__(self, types: dict[str, list[_Field]], root: str) -> None:
        self.types = types
        self.root = root

    def walk(self, data: bytes) -> _Layout:
        if len(data) < 4:
            raise SchemaError("message shorter than the CDR encapsulation header")
        if data[0] != 0 or data[1] != 1:
            raise SchemaError(f"CDR encapsulation {data[:2].hex()} not supported (little-endian CDR only)")
        self.data = data
        self.layout = _Layout()
        end = self._struct(self.root, 4, "", True)
        if end > len(data):
            raise SchemaError(f"message of {len(data)} bytes is shorter than its layout ({end})")
        if not self.types[self.root] and len(data) > _EMPTY_SIZE:
            raise SchemaError(f"the schema stored in the bag has no fields, but the message has {len(data)} bytes")
        return self.layout

    def _u32(self, offset: int) -> tuple[int, int]:
        offset = _align(offset, 4)
        if offset + 4 > len(self.data):
            raise SchemaError("message ends inside a length prefix")
        self.layout.prefixes.append(offset)
        return struct.unpack_from("<I", self.data, offset)[0], offset + 4

    def _leaf(self, path: str, dtype: str, offset: int, count: int, scalar: bool) -> None:
        entry = self.layout.leaves.get(path)
        if entry is None:
            self.layout.leaves[path] = (dtype, [(offset, count)], scalar)
        else:
            entry[1].append((offset, count))
            if scalar:
                self.layout.leaves[path] = (entry[0], entry[1], False)

    def _string(self, path: str, offset: int, scalar: bool) -> int:
        n, offset = self._u32(offset)
        if n == 0:  # not written by Fast CDR, tolerated
            self._leaf(path, "str", offset, 0, scalar)
            return offset
        self._leaf(path, "str", offset, n - 1, scalar)
        return offset + n

    def _struct(self, type_name: str, offset: int, prefix: str, scalar: bool) -> int:
        fields = self.types[type_name]
        if not fields:  # empty message: one uint8 placeholder
            return offset + 1
        for f in fields:
            path = f"{prefix}{f.name}"
            if f.array is None:
                offset = self._value(f.base, path, offset, scalar)
                continue
            if f.array == "fixed":
                count = f.size
            else:
                count, offset = self._u32(offset)
            if f.base in _PRIMITIVE:
                dtype, size = _PRIMITIVE[f.base]
                if count:
                    offset = _align(offset, size)
                self._leaf(path, dtype, offset, count, False)
                offset += count * size
            else:
                if count == 0:
                    self._touch(f.base, path)
                if count > len(self.data) - offset:  # every element takes a byte at least
                    raise SchemaError(f"{path}: {count} elements cannot fit in a message of {len(self.data)} bytes")
                for _ in range(count):
                    offset = self._value(f.base, path, offset, False)
        return offset

    def _touch(self, base: str, path: str) -> None:
        """Declare the leaves under an empty sequence (so the field exists, with 0 columns)."""
        if base in _PRIMITIVE:
            self.layout.leaves.setdefault(path, (_PRIMITIVE[base][0], [], False))
        elif base in _STRING:
            self.layout.leaves.setdefault(path, ("str", [], False))
        else:
            for f in self.types[base]:
                self._touch(f.base, f"{path}.{f.name}")

    def _value(self, base: str, path: str, offset: int, scalar: bool) -> int:
        if base in _PRIMITIVE:
            dtype, size = _PRIMITIVE[base]
            offset = _align(offset, size)
            self._leaf(path, dtype, offset, 1, scalar)
            return offset + size
        if base == "string":
            return self._string(path, offset, scalar)
        if base == "wstring":
            raise SchemaError("wstring fields are not supported by the fast loader")
        return self._struct(base, offset, path + ".", scalar)


def _strings(rows: np.ndarray, places: list[tuple[int, int]], scalar: bool) -> np.ndarray:
    """(n,) or (n, len(places)) object array of the strings at ``places`` [(offset, length)]."""
    n = rows.shape[0]
    out = np.empty((n, len(places)), dtype=object)
    by_length: dict[int, list[int]] = {}
    for j, (_offset, length) in enumerate(places):
        by_length.setdefault(length, []).append(j)
    for length, columns in by_length.items():
        if length == 0:
            out[:, columns] = ""
            continue
        starts = np.array([places[j][0] for j in columns])
        idx = (starts[:, None] + np.arange(length)).ravel()
        raw = np.ascontiguousarray(rows[:, idx]).view(f"S{length}").reshape(n, len(columns))
        out[:, columns] = np.char.decode(raw, "utf-8", "replace")
    return out[:, 0] if scalar else out


def _extract(layout: _Layout, rows: np.ndarray) -> dict[str, np.ndarray]:
    """Arrays of every leaf for a (n, L) uint8 matrix of same-layout messages."""
    n = rows.shape[0]
    out: dict[str, np.ndarray] = {}
    for path, (dtype, places, scalar) in layout.leaves.items():
        if dtype == "str":
            out[path] = _strings(rows, places, scalar)
            continue
        dt = np.dtype(dtype)
        if dtype == "?":
            dt = np.dtype("u1")
        size = dt.itemsize
        total = sum(c for _, c in places)
        if scalar:
            offset, _ = places[0]
            arr = np.ascontiguousarray(rows[:, offset:offset + size]).view(dt).reshape(n)
        elif len(places) == 1:
            offset, count = places[0]
            arr = np.ascontiguousarray(rows[:, offset:offset + size * count]).view(dt).reshape(n, count)
        elif total == 0:
            arr = np.empty((n, 0), dtype=dt)
        else:
            counts = {c for _, c in places}
            if len(counts) == 1:
                c = counts.pop()
                starts = np.fromiter((o for o, _ in places), dtype=np.int64, count=len(places))
                idx = (starts[:, None] + np.arange(c * size)).ravel()
            else:
                idx = np.concatenate([o + np.arange(c * size) for o, c in places])
            arr = np.ascontiguousarray(rows[:, idx]).view(dt).reshape(n, total)
        out[path] = arr.astype(bool) if dtype == "?" else arr
    return out


def decode_cdr_messages(type_name: str, schema_text: str, datas: list[bytes]) -> dict[str, np.ndarray]:
    """Field arrays of CDR messages of one type (see the module doc for names and shapes).

    :param type_name: ``pkg/msg/Type``
    :param schema_text: its ros2msg definition (as stored in the bag)
    :param datas: the messages' CDR bytes, in order
    :raises SchemaError: if the schema cannot be parsed or a message does not fit it
    """
    types = parse_schema(type_name, schema_text)
    parts = type_name.split("/")
    walker = _Walker(types, f"{parts[0]}/{parts[-1]}")
    n = len(datas)
    if n == 0:
        return {}
    lengths = np.fromiter(map(len, datas), dtype=np.int64, count=n)
    groups: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []
    for length in np.unique(lengths):
        index = np.flatnonzero(lengths == length)
        if len(index) == n:
            blob = b"".join(datas)
        else:
            blob = b"".join([datas[i] for i in index])
        rows = np.frombuffer(blob, dtype=np.uint8).reshape(len(index), int(length))
        remaining = np.arange(len(index))
        while len(remaining):
            first = remaining[0]
            layout = walker.walk(bytes(rows[first]))
            if layout.prefixes:
                cols = (np.asarray(layout.prefixes)[:, None] + np.arange(4)).ravel()
                cols = np.concatenate([[0, 1], cols])
            else:
                cols = np.array([0, 1])
            sub_rows = rows[remaining]
            same = np.all(sub_rows[:, cols] == rows[first, cols], axis=1)
            members = remaining[same]
            groups.append((index[members], _extract(layout, sub_rows[same])))
            remaining = remaining[~same]
    return _merge(groups, n)


def _merge(groups: list[tuple[np.ndarray, dict[str, np.ndarray]]], n: int) -> dict[str, np.ndarray]:
    if len(groups) == 1:
        index, fields = groups[0]
        order = np.argsort(index, kind="stable")
        return {k: v[order] for k, v in fields.items()}
    keys: list[str] = []
    for _, fields in groups:
        for k in fields:
            if k not in keys:
                keys.append(k)
    out: dict[str, np.ndarray] = {}
    for k in keys:
        parts = [(idx, f.get(k)) for idx, f in groups]
        if all(v is not None for _, v in parts) and len({(v.shape[1:], v.dtype) for _, v in parts}) == 1:
            sample = parts[0][1]
            arr = np.empty((n, *sample.shape[1:]), dtype=sample.dtype)
            for idx, v in parts:
                arr[idx] = v
        else:
            arr = np.empty(n, dtype=object)
            for idx, v in parts:
                if v is None:
                    continue
                for j, i in enumerate(idx):
                    arr[i] = v[j]
        out[k] = arr
    return out


# ---------------------------------------------------------------------------------------------
# DiagnosticArray: a dedicated parser
# ---------------------------------------------------------------------------------------------

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")


_Status = tuple[int, str, str, str, list[tuple[str, str]]]


def _diagnostic_rows(datas: list[bytes]) -> Iterator[tuple[int, int, list[_Status]]]:
    unpack = _U32.unpack_from
    for data in datas:
        if data[:2] != b"\x00\x01":
            raise SchemaError(f"CDR encapsulation {data[:2].hex()} not supported")
        sec, nsec = _STAMP.unpack_from(data, 4)
        off = 12
        n = unpack(data, off)[0]
        off += 4 + n
        off += (-(off - 4)) % 4
        count = unpack(data, off)[0]
        off += 4
        statuses = []
        for _ in range(count):
            level = data[off]
            off += 1
            strings = []
            for _s in range(3):
                off += (-(off - 4)) % 4
                n = unpack(data, off)[0]
                strings.append(data[off + 4:off + 3 + n].decode("utf-8", "replace"))
                off += 4 + n
            off += (-(off - 4)) % 4
            nkv = unpack(data, off)[0]
            off += 4
            kvs = []
            for _k in range(nkv):
                pair = []
                for _s in range(2):
                    off += (-(off - 4)) % 4
                    n = unpack(data, off)[0]
                    pair.append(data[off + 4:off + 3 + n].decode("utf-8", "replace"))
                    off += 4 + n
                kvs.append((pair[0], pair[1]))
            statuses.append((level, strings[0], strings[1], strings[2], kvs))
        yield sec, nsec, statuses


@functools.cache
def _record_types() -> dict[str, type]:
    """The ftquad record classes by status name ({} without the ftquad_msgs_py package)."""
    try:
        from ftquad_msgs_py.records import RECORD_TYPES
    except Exception as exc:  # noqa: BLE001 - missing or broken package: parse untyped
        _LOG.debug("ftquad record types not available (%s); key-values typed by their text", exc)
        return {}
    return dict(RECORD_TYPES)


def _record_field_types(status_name: str) -> dict[str, str]:
    cls = _record_types().get(status_name)
    if cls is None:
        return {}
    return {f.name: str(f.type).replace(" ", "") for f in dataclasses.fields(cls)}


def _typed_column(values: np.ndarray, type_text: str | None) -> np.ndarray:
    """A column of key-value texts (``S`` bytes array, N) as the most specific array.

    ``type_text`` is the ftquad record field type (``float``, ``int | None``, ``tuple[bool, ...]``)
    when known; otherwise ints, then floats (``none`` -> NaN), then booleans are tried.
    """
    base = (type_text or "").removesuffix("|None")
    if base.startswith("tuple["):
        item = base[len("tuple["):].split(",")[0]
        rows = [v.split(b",") if v else [] for v in values.tolist()]
        widths = {len(r) for r in rows}
        if len(widths) == 1 and item in ("bool", "float", "int"):
            flat = np.array([x for r in rows for x in r], dtype=values.dtype if len(rows) else "S1")
            width = widths.pop()
            if item == "bool":
                return (flat == b"true").reshape(len(rows), width)
            flat = np.where(flat == b"none", b"nan", flat)
            try:
                return flat.astype(float).reshape(len(rows), width)
            except ValueError:
                pass
        return np.array([v.decode("utf-8", "replace") for v in values.tolist()], dtype=object)
    if base == "str":
        return np.char.decode(values, "utf-8", "replace").astype(object)
    if base == "bool" or not base:
        is_bool = (values == b"true") | (values == b"false")
        if base == "bool" or (len(values) and bool(np.all(is_bool))):
            if np.all(is_bool):
                return values == b"true"
    if base == "int" or not base:
        try:
            return values.astype(np.int64)
        except ValueError:
            pass
    if base in ("float", "int") or not base:
        try:
            return np.where(values == b"none", b"nan", values).astype(np.float64)
        except ValueError:
            pass
    return np.char.decode(values, "utf-8", "replace").astype(object)


class _Gather:
    """Vectorized little-endian CDR reads at per-message offsets into one concatenated blob."""

    def __init__(self, datas: list[bytes]) -> None:
        self.blob = np.frombuffer(b"".join(datas), dtype=np.uint8)
        lengths = np.fromiter(map(len, datas), dtype=np.int64, count=len(datas))
        self.base = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
        self.end = self.base + lengths

    def u32(self, rel: np.ndarray, base: np.ndarray, end: np.ndarray) -> np.ndarray:
        if np.any(base + rel + 4 > end):
            raise SchemaError("message ends inside a length prefix")
        idx = (base + rel)[:, None] + np.arange(4)
        return np.ascontiguousarray(self.blob[idx]).view("<u4").reshape(len(rel)).astype(np.int64)

    def texts(self, start: np.ndarray, length: np.ndarray, base: np.ndarray) -> np.ndarray:
        """(N,) ``S`` array of the byte strings blob[base+start : base+start+length]."""
        if np.any(base + start + length > self.end):
            raise SchemaError("a string runs past the end of its message")
        width = int(length.max()) if len(length) else 0
        if width == 0:
            return np.zeros(len(start), dtype="S1")
        cols = np.arange(width)
        idx = np.minimum((base + start)[:, None] + cols, len(self.blob) - 1)
        raw = self.blob[idx] * (cols < length[:, None])
        return np.ascontiguousarray(raw, dtype=np.uint8).view(f"S{width}").reshape(len(start))


def _align4(rel: np.ndarray) -> np.ndarray:
    return rel + (-(rel - 4)) % 4


def _diagnostic_vectorized(datas: list[bytes]) -> dict[str, np.ndarray] | None:
    """Fields of DiagnosticArrays that all have the same status and key-value counts and keys,
    read for all messages at once; ``None`` if they do not (the caller falls back)."""
    g = _Gather(datas)
    n = len(datas)
    base, end = g.base, g.end
    if np.any(end - base < 16) or np.any(g.blob[base] != 0) or np.any(g.blob[base + 1] != 1):
        return None
    out: dict[str, np.ndarray] = {}
    sec = g.u32(np.full(n, 4), base, end).astype(np.uint32).view(np.int32)
    out["header.stamp.sec"] = sec.astype(np.int32)
    out["header.stamp.nanosec"] = g.u32(np.full(n, 8), base, end).astype(np.uint32)
    flen = g.u32(np.full(n, 12), base, end)
    out["header.frame_id"] = np.char.decode(g.texts(np.full(n, 16), np.maximum(flen - 1, 0), base),
                                            "utf-8", "replace").astype(object)
    rel = _align4(16 + flen)
    counts = g.u32(rel, base, end)
    rel = rel + 4
    if np.any(counts != counts[0]):
        return None
    out["status_count"] = counts
    statuses = []
    for _ in range(int(counts[0])):
        status: dict[str, np.ndarray] = {}
        status["level"] = g.blob[base + rel].astype(np.int16)
        rel = rel + 1
        for key in ("name", "message", "hardware_id"):
            rel = _align4(rel)
            length = g.u32(rel, base, end)
            status[key] = g.texts(rel + 4, np.maximum(length - 1, 0), base)
            rel = rel + 4 + length
        rel = _align4(rel)
        nkv = g.u32(rel, base, end)
        rel = rel + 4
        if np.any(nkv != nkv[0]):
            return None
        if np.any(status["name"] != status["name"][0]):
            return None
        kvs: list[tuple[bytes, np.ndarray]] = []
        for _k in range(int(nkv[0])):
            pair = []
            for _s in range(2):
                rel = _align4(rel)
                length = g.u32(rel, base, end)
                pair.append(g.texts(rel + 4, np.maximum(length - 1, 0), base))
                rel = rel + 4 + length
            key_text = pair[0]
            if np.any(key_text != key_text[0]):
                return None
            kvs.append((bytes(key_text[0]), pair[1]))
        statuses.append((status, kvs))
    if np.any(base + rel > end):
        return None
    single = len(statuses) == 1
    for status, kvs in statuses:
        name = status["name"][0].decode("utf-8", "replace") if n else ""
        prefix = "" if single else f"{name}/"
        out[f"{prefix}level"] = status["level"]
        for key in ("name", "message", "hardware_id"):
            out[f"{prefix}{key}"] = np.char.decode(status[key], "utf-8", "replace").astype(object)
        types = _record_field_types(name)
        for key_bytes, values in kvs:
            key = key_bytes.decode("utf-8", "replace")
            label = f"{prefix}{key}"
            if label in out:
                label = f"{prefix}values.{key}"
            out[label] = _typed_column(values, types.get(key))
    return out


def decode_diagnostic_arrays(datas: list[bytes]) -> dict[str, np.ndarray]:
    """Fields of DiagnosticArray messages: stamp, per-status level/name/message/hardware_id and
    one array per key-value key. With one status per message the keys are plain (``mode``);
    otherwise they are prefixed with the status name (``ftquad/diagnosis/mode``)."""
    if datas:
        fast = _diagnostic_vectorized(datas)
        if fast is not None:
            return fast
    rows = list(_diagnostic_rows(datas))
    n = len(rows)
    out: dict[str, np.ndarray] = {
        "header.stamp.sec": np.array([r[0] for r in rows], dtype=np.int32),
        "header.stamp.nanosec": np.array([r[1] for r in rows], dtype=np.uint32),
        "status_count": np.array([len(r[2]) for r in rows], dtype=np.int64),
    }
    single = all(len(r[2]) == 1 for r in rows)
    columns: dict[tuple[str, str], list] = {}
    record_names: dict[str, str] = {}
    for i, (_s, _ns, statuses) in enumerate(rows):
        for level, name, message, hardware_id, kvs in statuses:
            group = "" if single else name
            record_names.setdefault(group, name)
            for key, value in (("level", level), ("name", name), ("message", message),
                               ("hardware_id", hardware_id), *kvs):
                col = columns.get((group, key))
                if col is None:
                    col = columns[(group, key)] = [None] * n
                col[i] = value
    for (group, key), values in columns.items():
        label = f"{group}/{key}" if group else key
        if label in out:
            label = f"{group}/values.{key}" if group else f"values.{key}"
        if key == "level":
            out[label] = np.array([-1 if v is None else int(v) for v in values], dtype=np.int16)
        elif key in ("name", "message", "hardware_id"):
            out[label] = np.array(["" if v is None else v for v in values], dtype=object)
        else:
            texts = np.array([b"none" if v is None else v.encode("utf-8") for v in values])
            out[label] = _typed_column(texts, _record_field_types(record_names[group]).get(key))
    return out


# ---------------------------------------------------------------------------------------------
# Derived fields
# ---------------------------------------------------------------------------------------------

def euler_from_quaternions(q: np.ndarray, unwrap: bool = True) -> np.ndarray:
    """ZYX Euler angles (φ, θ, ψ) of unit quaternions (x, y, z, w), shape (N, 4) -> (N, 3), rad.

    R = Rz(ψ) Ry(θ) Rx(φ) maps body FRD to world NED. ψ is unwrapped along N when ``unwrap``.
    """
    q = np.asarray(q, dtype=float)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q / np.where(norm > 0, norm, 1.0), -1, 0)
    phi = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    theta = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    psi = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    if unwrap and psi.ndim == 1 and len(psi) > 1:
        psi = np.unwrap(psi)
    return np.stack([phi, theta, psi], axis=-1)


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R(q) v for quaternions (N, 4) x, y, z, w and vectors (N, 3)."""
    u = q[:, :3]
    w = q[:, 3:4]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def _stack(fields: dict[str, np.ndarray], prefix: str, names: Iterable[str]) -> np.ndarray | None:
    cols = [fields.get(f"{prefix}{n}") for n in names]
    if any(c is None or c.dtype == object for c in cols):
        return None
    return np.stack(cols, axis=-1).astype(float)


def _derive(type_name: str, fields: dict[str, np.ndarray]) -> None:
    if "header.stamp.sec" in fields and fields["header.stamp.sec"].dtype != object:
        fields["time"] = fields["header.stamp.sec"].astype(np.float64) + fields["header.stamp.nanosec"] * 1e-9
    short = type_name.replace("/msg/", "/")
    if short == "rosgraph_msgs/Clock":
        fields["time"] = fields["clock.sec"].astype(np.float64) + fields["clock.nanosec"] * 1e-9
    elif short == "nav_msgs/Odometry":
        pos = _stack(fields, "pose.pose.position.", "xyz")
        quat = _stack(fields, "pose.pose.orientation.", "xyzw")
        vel = _stack(fields, "twist.twist.linear.", "xyz")
        rates = _stack(fields, "twist.twist.angular.", "xyz")
        if pos is not None:
            fields["position"] = pos
        if quat is not None:
            fields["quaternion"] = quat
            fields["euler"] = euler_from_quaternions(quat)
        if vel is not None:
            fields["velocity_body"] = vel
            if quat is not None:
                fields["velocity"] = _rotate(quat, vel)
        if rates is not None:
            fields["body_rates"] = rates
    elif short == "sensor_msgs/JointState":
        names = fields.get("name")
        if names is not None and len(names) and names.dtype == object and names.ndim == 2:
            first = tuple(names[0])
            fields["names"] = np.array(first, dtype=object)
            if all(tuple(r) == first for r in names):
                for array_name in ("position", "velocity", "effort"):
                    arr = fields.get(array_name)
                    if arr is not None and arr.dtype != object and arr.shape[1] == len(first):
                        for j, joint in enumerate(first):
                            fields[f"{array_name}.{joint}"] = arr[:, j]
    elif short == "geometry_msgs/WrenchStamped":
        force = _stack(fields, "wrench.force.", "xyz")
        torque = _stack(fields, "wrench.torque.", "xyz")
        if force is not None:
            fields["force"] = force
        if torque is not None:
            fields["torque"] = torque
    elif short == "nav_msgs/Path":
        xs = [fields.get(f"poses.pose.position.{c}") for c in "xyz"]
        if all(x is not None for x in xs):
            if all(x.dtype != object for x in xs):
                fields["points"] = np.stack(xs, axis=-1)
            else:
                pts = np.empty(len(xs[0]), dtype=object)
                for i in range(len(pts)):
                    pts[i] = np.stack([np.asarray(x[i], dtype=float) for x in xs], axis=-1)
                fields["points"] = pts


# ---------------------------------------------------------------------------------------------
# Public containers
# ---------------------------------------------------------------------------------------------

@dataclass
class TopicData(Mapping):
    """The arrays of one topic. A mapping field name -> array (all with N rows).

    :param name: topic name
    :param type: ``pkg/msg/Type``
    :param log_time: (N,) int64, receive time, ns (sim time for ftquad recordings)
    :param publish_time: (N,) int64, ns
    :param fields: field name -> (N, ...) array
    """

    name: str
    type: str
    log_time: np.ndarray
    publish_time: np.ndarray
    fields: dict[str, np.ndarray]

    def __getitem__(self, key: str) -> np.ndarray:
        try:
            return self.fields[key]
        except KeyError:
            near = [k for k in self.fields if key in k][:8]
            hint = f"; similar: {', '.join(near)}" if near else ""
            raise KeyError(f"{self.name} has no field {key!r}{hint}") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self.fields)

    def __len__(self) -> int:
        return len(self.fields)

    @property
    def count(self) -> int:
        """Number of messages N."""
        return int(len(self.log_time))

    @property
    def time(self) -> np.ndarray:
        """(N,) s: the header stamp (or the clock), else the log time."""
        if "time" in self.fields:
            return self.fields["time"]
        return self.log_time * 1e-9

    @property
    def log_time_s(self) -> np.ndarray:
        return self.log_time * 1e-9


@dataclass
class Bag(Mapping):
    """A loaded bag: a mapping topic name -> :class:`TopicData`.

    :param path: the bag directory (or file)
    :param files: its .mcap files
    :param metadata: the ``rosbag2_bagfile_information`` of metadata.yaml (``None`` without one)
    :param truncated: some file had no summary and was read up to its last complete chunk
    :param warnings: what went wrong while reading (truncation, undecodable topics)
    """

    path: Path
    files: list[Path]
    metadata: dict[str, Any] | None
    topics: dict[str, TopicData]
    truncated: bool = False
    warnings: list[str] = field(default_factory=list)
    messages: int = 0

    def __getitem__(self, topic: str) -> TopicData:
        try:
            return self.topics[topic]
        except KeyError:
            raise KeyError(f"bag {self.path} has no topic {topic!r}; topics: {', '.join(self.topics)}") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self.topics)

    def __len__(self) -> int:
        return len(self.topics)


def _decode_topic(topic: BagTopic, datas: list[bytes]) -> dict[str, np.ndarray]:
    short = topic.type.replace("/msg/", "/")
    if short == "diagnostic_msgs/DiagnosticArray":
        return decode_diagnostic_arrays(datas)
    if not topic.schema_encoding:
        raise SchemaError("the bag stores no schema for it")
    if topic.schema_encoding != "ros2msg":
        raise SchemaError(f"schema encoding {topic.schema_encoding!r} is not supported (ros2msg only)")
    return decode_cdr_messages(topic.type, topic.schema_text, datas)


def load_bag(path: str | Path, topics: Iterable[str] | None = None) -> Bag:
    """Load a bag (directory, its metadata.yaml, or one .mcap file) into arrays.

    Topics that are not ROS 2 CDR (a JSON or protobuf channel of an MCAP file from another tool)
    are kept with their times and no fields, and ``Bag.warnings`` names them (the reader's
    warning); asked for by name, such a topic raises :class:`BagError`.

    :param path: the bag
    :param topics: only these topics (all if ``None``); unknown or non-CDR names raise :class:`BagError`
    :raises BagError: missing, empty or corrupt bag, or an unknown or non-CDR topic asked for
    """
    reader = BagReader(path)
    if topics is not None:
        topics = list(topics)
        unknown = [t for t in topics if t not in reader.topics]
        if unknown:
            raise BagError(f"bag {reader.path} has no topic {', '.join(unknown)}; "
                           f"topics: {', '.join(reader.topics) or 'none'}")
        foreign = [reader.topics[t] for t in topics if reader.topics[t].message_encoding != "cdr"]
        if foreign:
            raise BagError(f"bag {reader.path}: " + ", ".join(
                f"{t.name} has message encoding '{t.message_encoding}'" for t in foreign)
                + ", not ROS 2 CDR, so it cannot be loaded (BagReader gives the raw bytes)")
    raw = reader.raw_by_topic(topics)
    warnings = list(reader.warnings)
    out: dict[str, TopicData] = {}
    total = 0
    for name, lists in raw.items():
        topic = reader.topics[name]
        datas = lists["data"]
        n = len(datas)
        log_time = np.array(lists["log_time"], dtype=np.int64).reshape(n)
        publish_time = np.array(lists["publish_time"], dtype=np.int64).reshape(n)
        if n > 1 and np.any(np.diff(log_time) < 0):
            order = np.argsort(log_time, kind="stable")
            datas = [datas[i] for i in order]
            log_time, publish_time = log_time[order], publish_time[order]
        try:
            fields = {}
            if n and topic.message_encoding == "cdr":  # (the reader's warnings name the others)
                fields = _decode_topic(topic, datas)
                _derive(topic.type, fields)
        except (SchemaError, struct.error, IndexError, KeyError, ValueError, UnicodeDecodeError,
                RecursionError) as exc:
            msg = f"{name} ({topic.type or 'no type'}): not decoded: {exc}"
            warnings.append(msg)
            _LOG.warning(msg)
            fields = {}
        total += n
        out[name] = TopicData(name=name, type=topic.type, log_time=log_time, publish_time=publish_time,
                              fields=fields)
    return Bag(path=reader.path, files=reader.files, metadata=reader.metadata, topics=out,
               truncated=reader.truncated, warnings=warnings, messages=total)
