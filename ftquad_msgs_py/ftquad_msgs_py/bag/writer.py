"""rosbag2-compatible (Jazzy) MCAP bag writer: a bag directory with metadata.yaml and .mcap files.

Layout and contents follow rosbag2 Jazzy (``rosbag2_cpp`` SequentialWriter, ``rosbag2_storage_mcap``
MCAPStorage, ``rosbag2_storage/yaml.hpp``, ``qos.cpp``; metadata version 9):

- ``<dir>/metadata.yaml`` (top key ``rosbag2_bagfile_information``) and ``<dir>/<name>_0.mcap``,
  ``<name>_1.mcap``, ... when split (``<name>`` = the directory's base name);
- MCAP profile ``ros2``; one schema per message type (encoding ``ros2msg``, the full definition
  with its dependencies, see :mod:`ftquad_msgs_py.bag.message_definitions`); one channel per topic,
  message encoding ``cdr``, channel metadata ``offered_qos_profiles`` (YAML text) and
  ``topic_type_hash``; messages are the CDR bytes as received;
- a metadata record ``rosbag2`` with ``serialized_metadata`` (the bag metadata, version 9);
- chunked, each chunk compressed (zstd by default), with message indexes and a summary, written by
  :mod:`ftquad_msgs_py.bag.mcap_writer` (the ``mcap`` package's file byte for byte, at a fraction
  of its cost per message).

Crash safety. The file grows by whole chunks: a chunk is closed and the file buffer handed to
the kernel when it reaches ``chunk_size`` bytes and, by :meth:`BagWriter.flush` (the recorder calls
it every ``flush_period`` seconds), whenever messages are pending. At every flush metadata.yaml
is rewritten (atomically, by rename) to describe exactly the messages in the closed chunks; a
chunk closed by size is counted there at the next flush (rosbag2 writes it only at close and
split). A writer killed without :meth:`BagWriter.close` leaves an .mcap without summary
and footer whose closed chunks are intact: a sequential reader (``ftquad_msgs_py.bag.reader``,
``mcap``'s ``StreamReader``, ``mcap recover``, ``ros2 bag reindex``) reads every message up to the
last closed chunk, and metadata.yaml counts those up to the last flush. Data reaches the kernel, not the disk:
a killed process loses nothing the kernel has; power loss may (set ``fsync=True`` to sync
every flush).

No rclpy import: QoS profiles are plain dicts (see :func:`qos_profile_to_dict`).
"""

from __future__ import annotations

import functools
import logging
import os
import re
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .mcap_writer import McapWriter
from .message_definitions import MessageDefinition, message_definition, normalize_type_name

__all__ = [
    "BagWriter",
    "BagWriterError",
    "TopicMetadata",
    "COMPRESSIONS",
    "METADATA_VERSION",
    "INFINITE_DURATION",
    "qos_profile_to_dict",
    "serialize_qos_profiles",
    "parse_qos_profiles",
    "bag_metadata_dict",
    "dump_yaml",
    "file_name",
]

_LOG = logging.getLogger(__name__)

METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
#: rmw's infinite duration as rosbag2 writes it: {sec: 9223372036, nsec: 854775807}.
INFINITE_DURATION = {"sec": 9223372036, "nsec": 854775807}
_INFINITE_NS = 2**63 - 1
#: Chunk compressions: parameter value -> MCAP writer setting.
COMPRESSIONS = {"zstd": "zstd", "lz4": "lz4", "none": ""}  # option → the MCAP chunk's compression field
# Bytes a message record adds to its data in a chunk: opcode, length, channel id, sequence,
# two times (1 + 8 + 2 + 4 + 8 + 8).
_MESSAGE_OVERHEAD = 31
_LIBRARY = "ftquad_msgs_py.bag.writer"

# rmw enum values (rmw/types.h) -> the names rmw_qos_*_to_str gives (rosbag2 metadata v9).
_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown", 4: "best_available"}
_DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown", 4: "best_available"}
_LIVELINESS = {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown", 5: "best_available"}
_QOS_KEYS = ("history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
             "liveliness_lease_duration", "avoid_ros_namespace_conventions")


class BagWriterError(RuntimeError):
    """The bag cannot be created or written (bad path, bad option, unknown topic...)."""


# ---------------------------------------------------------------------------------------------
# QoS profiles
# ---------------------------------------------------------------------------------------------

def _duration_dict(value: Any) -> dict[str, int]:
    if isinstance(value, dict):
        return {"sec": int(value["sec"]), "nsec": int(value["nsec"])}
    ns = int(getattr(value, "nanoseconds", value))
    if ns >= _INFINITE_NS or ns < 0:
        return dict(INFINITE_DURATION)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _policy_name(value: Any, names: dict[int, str]) -> str:
    if isinstance(value, str):
        return value
    return names.get(int(value), "unknown")


def qos_profile_to_dict(qos: Any) -> dict[str, Any]:
    """A QoS profile (an ``rclpy.qos.QoSProfile`` or anything with its attributes) as the dict
    rosbag2 writes: policy names as strings, durations as ``{sec, nsec}``."""
    return {
        "history": _policy_name(qos.history, _HISTORY),
        "depth": int(qos.depth),
        "reliability": _policy_name(qos.reliability, _RELIABILITY),
        "durability": _policy_name(qos.durability, _DURABILITY),
        "deadline": _duration_dict(qos.deadline),
        "lifespan": _duration_dict(qos.lifespan),
        "liveliness": _policy_name(qos.liveliness, _LIVELINESS),
        "liveliness_lease_duration": _duration_dict(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }


def _normalize_qos(profile: dict[str, Any]) -> dict[str, Any]:
    missing = [k for k in _QOS_KEYS if k not in profile]
    if missing:
        raise BagWriterError(f"QoS profile {profile!r} lacks {', '.join(missing)}")
    return {
        "history": _policy_name(profile["history"], _HISTORY),
        "depth": int(profile["depth"]),
        "reliability": _policy_name(profile["reliability"], _RELIABILITY),
        "durability": _policy_name(profile["durability"], _DURABILITY),
        "deadline": _duration_dict(profile["deadline"]),
        "lifespan": _duration_dict(profile["lifespan"]),
        "liveliness": _policy_name(profile["liveliness"], _LIVELINESS),
        "liveliness_lease_duration": _duration_dict(profile["liveliness_lease_duration"]),
        "avoid_ros_namespace_conventions": bool(profile["avoid_ros_namespace_conventions"]),
    }


def serialize_qos_profiles(profiles: list[dict[str, Any]]) -> str:
    """The channel-metadata text of a list of QoS profiles, as yaml-cpp dumps it for rosbag2."""
    return dump_yaml([_normalize_qos(p) for p in profiles]).rstrip("\n")


def parse_qos_profiles(text: str) -> list[dict[str, Any]]:
    """QoS profiles from channel-metadata text (metadata v9 names, or v8 and older integers)."""
    import yaml

    if not text or not text.strip():
        return []
    data = yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
    if not data:
        return []
    if not isinstance(data, list):
        raise ValueError(f"offered_qos_profiles is not a list: {text[:80]!r}")
    return [_normalize_qos(p) for p in data]


# ---------------------------------------------------------------------------------------------
# A small YAML emitter in yaml-cpp's block style (what rosbag2's metadata.yaml looks like)
# ---------------------------------------------------------------------------------------------

_PLAIN = re.compile(r"^[A-Za-z_/][A-Za-z0-9_/.\-]*$")
_RESERVED = frozenset({"true", "false", "yes", "no", "on", "off", "null", "y", "n", "~"})


def _scalar(value: Any) -> str:
    if value is None:
        return "~"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    text = str(value)
    if _PLAIN.match(text) and text.lower() not in _RESERVED:
        return text
    import json

    return json.dumps(text, ensure_ascii=False)  # a JSON string is a YAML double-quoted scalar


def _inline(value: Any) -> str:
    if isinstance(value, dict):
        return "~"  # yaml-cpp writes an empty map as null
    if isinstance(value, list):
        return "[]"
    return _scalar(value)


def _emit(value: Any, indent: int, lines: list[str], prefix: str) -> None:
    """Append ``value`` to ``lines``; ``prefix`` is what its first line starts with."""
    pad = " " * indent
    if isinstance(value, dict) and value:
        for i, (key, item) in enumerate(value.items()):
            head = prefix if i == 0 else pad
            if isinstance(item, (dict, list)) and item:
                lines.append(f"{head}{key}:")
                _emit(item, indent + 2, lines, " " * (indent + 2))
            else:
                lines.append(f"{head}{key}: {_inline(item)}")
    elif isinstance(value, list) and value:
        for i, item in enumerate(value):
            head = prefix if i == 0 else pad
            if isinstance(item, (dict, list)) and item:
                _emit(item, indent + 2, lines, head + "- ")
            else:
                lines.append(f"{head}- {_inline(item)}")
    else:
        lines.append(f"{prefix}{_inline(value)}")


def dump_yaml(value: Any) -> str:
    """Block-style YAML of dicts, lists and scalars (keys in insertion order, 2-space indents,
    sequences indented under their key, empty strings as ``""``, empty maps as ``~``)."""
    lines: list[str] = []
    _emit(value, 0, lines, "")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------
# Bag metadata
# ---------------------------------------------------------------------------------------------

@dataclass
class TopicMetadata:
    """One topic of the bag (rosbag2 ``TopicMetadata`` + message count).

    :param name: topic name, e.g. ``/ftquad/odom``
    :param type: ``pkg/msg/Type``
    :param offered_qos_profiles: the publishers' QoS profiles (dicts, see :func:`qos_profile_to_dict`)
    :param type_description_hash: ``RIHS01_...`` (``""`` if unknown)
    :param serialization_format: ``cdr``
    :param message_count: messages written (all files)
    """

    name: str
    type: str
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)
    type_description_hash: str = ""
    serialization_format: str = "cdr"
    message_count: int = 0


@dataclass
class _FileStats:
    path: str
    message_count: int = 0
    start_ns: int | None = None
    end_ns: int | None = None

    def add(self, count: int, start: int | None, end: int | None) -> None:
        if count == 0:
            return
        self.message_count += count
        self.start_ns = start if self.start_ns is None else min(self.start_ns, start)
        self.end_ns = end if self.end_ns is None else max(self.end_ns, end)


def _time_fields(start: int | None, end: int | None) -> tuple[dict[str, int], dict[str, int]]:
    if start is None:
        # rosbag2 leaves an empty bag's starting time at time_point::max().
        return {"nanoseconds_since_epoch": _INFINITE_NS}, {"nanoseconds": 0}
    return {"nanoseconds_since_epoch": int(start)}, {"nanoseconds": int(end - start)}


def bag_metadata_dict(
    topics: list[TopicMetadata],
    files: list[dict[str, Any]],
    compression_format: str = "",
    compression_mode: str = "",
    custom_data: dict[str, str] | None = None,
) -> dict[str, Any]:
    """The rosbag2 ``BagMetadata`` (version 9) as a dict, in rosbag2's key order.

    :param topics: the topics with their message counts
    :param files: per file ``{path, message_count, start_ns, end_ns}`` (times ``None`` if empty)
    :param compression_format: rosbag2 file/message compression; ``""`` for MCAP chunk
        compression, which is internal to the MCAP file
    """
    starts = [f["start_ns"] for f in files if f["start_ns"] is not None]
    ends = [f["end_ns"] for f in files if f["end_ns"] is not None]
    starting, duration = _time_fields(min(starts) if starts else None, max(ends) if ends else None)
    file_entries = []
    for f in files:
        f_start, f_duration = _time_fields(f["start_ns"], f["end_ns"])
        file_entries.append({
            "path": f["path"], "starting_time": f_start, "duration": f_duration,
            "message_count": int(f["message_count"]),
        })
    return {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": duration,
        "starting_time": starting,
        "message_count": sum(int(f["message_count"]) for f in files),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.type,
                    "serialization_format": t.serialization_format,
                    "offered_qos_profiles": [_normalize_qos(p) for p in t.offered_qos_profiles],
                    "type_description_hash": t.type_description_hash,
                },
                "message_count": int(t.message_count),
            }
            for t in topics
        ],
        "compression_format": compression_format,
        "compression_mode": compression_mode,
        "relative_file_paths": [f["path"] for f in files],
        "files": file_entries,
        "custom_data": dict(custom_data or {}),
        "ros_distro": ROS_DISTRO,
    }


def file_name(bag_dir: Path | str, index: int) -> str:
    """``<basename(bag_dir)>_<index>.mcap``."""
    return f"{Path(bag_dir).name}_{index}.mcap"


# ---------------------------------------------------------------------------------------------
# The writer
# ---------------------------------------------------------------------------------------------

@dataclass
class _Topic:
    meta: TopicMetadata
    definition: MessageDefinition
    channel_id: int = 0  # in the current file
    pending: int = 0     # messages in the open chunk


def _locked(method):
    """Serialize the method on the writer's lock; a failed file operation is a BagWriterError naming the file."""
    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        with self._lock:
            try:
                return method(self, *args, **kwargs)
            except OSError as exc:
                raise BagWriterError(f"cannot write the bag {self.path}: {_os_reason(self.path, exc)}") from None
    return wrapper


def _os_reason(path: Path, exc: OSError) -> str:
    """``exc`` in words: which file, and why (a parent that is a file named as such)."""
    for candidate in (path, *path.parents):
        if candidate.exists():
            if not candidate.is_dir():
                return f"{candidate} is a file, not a directory"
            break
    where = f"{exc.filename}: " if exc.filename and str(exc.filename) != str(path) else ""
    return where + (exc.strerror or str(exc))


class BagWriter:
    """Writes a rosbag2-compatible MCAP bag directory (thread-safe).

    Usage::

        with BagWriter("runs/bags/run1") as bag:
            bag.create_topic("/ftquad/odom", "nav_msgs/msg/Odometry", [qos_dict])
            bag.write("/ftquad/odom", cdr_bytes, log_time_ns)

    :param path: the bag directory to create (must not exist, unless ``overwrite``)
    :param compression: chunk compression, ``zstd``, ``lz4`` or ``none``
    :param chunk_size: uncompressed bytes after which a chunk is closed (>= 1024)
    :param max_file_size: split to a new .mcap when the current one reaches this many bytes
        (0: no limit); checked whenever a chunk closes, as rosbag2 does with its cache
    :param max_file_duration_ns: split when the current file spans this much log time (0: no limit)
    :param fsync: also ``os.fsync`` the file at every flush (survives power loss, slower)
    :param overwrite: replace an existing bag directory
    :param custom_data: ``custom_data`` of metadata.yaml
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        compression: str = "zstd",
        chunk_size: int = 512 * 1024,
        max_file_size: int = 0,
        max_file_duration_ns: int = 0,
        fsync: bool = False,
        overwrite: bool = False,
        custom_data: dict[str, str] | None = None,
    ) -> None:
        if compression not in COMPRESSIONS:
            raise BagWriterError(f"compression {compression!r} not one of {', '.join(COMPRESSIONS)}")
        if int(chunk_size) < 1024:
            raise BagWriterError(f"chunk_size {chunk_size} too small (>= 1024 bytes)")
        if int(max_file_size) < 0 or int(max_file_duration_ns) < 0:
            raise BagWriterError("max_file_size and max_file_duration_ns must be >= 0 (0: no split)")
        if 0 < int(max_file_size) < 1024:
            raise BagWriterError(f"max_file_size {max_file_size} below the 1024-byte minimum (rosbag2 mcap)")
        self.path = Path(path)
        if self.path.exists():
            if not overwrite:
                raise BagWriterError(f"{self.path} already exists (choose another output or overwrite)")
            if self.path.is_dir():
                for child in self.path.iterdir():
                    if child.is_file() and (child.suffix == ".mcap" or child.name == "metadata.yaml"):
                        child.unlink()
            else:
                raise BagWriterError(f"{self.path} exists and is not a directory")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BagWriterError(f"cannot create bag directory {self.path}: {_os_reason(self.path, exc)}") from None
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.max_file_size = int(max_file_size)
        self.max_file_duration_ns = int(max_file_duration_ns)
        self.fsync = bool(fsync)
        self.custom_data = dict(custom_data or {})
        self._topics: dict[str, _Topic] = {}
        self._files: list[_FileStats] = []
        self._schema_ids: dict[str, int] = {}
        self._pending_bytes = 0
        self._pending_start: int | None = None
        self._pending_end: int | None = None
        self._pending_count = 0
        self._metadata_stale = False  # chunks closed since metadata.yaml was last written
        self._stream = None
        self._mcap: McapWriter | None = None
        self._closed = False
        self._last_flush = time.monotonic()
        self._lock = threading.RLock()  # callbacks of a multi-threaded executor may write concurrently
        self._open_file()
        try:
            self._write_metadata_yaml()
        except OSError as exc:
            raise BagWriterError(f"cannot write the bag {self.path}: {_os_reason(self.path, exc)}") from None

    # -- public API ---------------------------------------------------------------------------

    @property
    def topics(self) -> dict[str, TopicMetadata]:
        """Topic name -> metadata (counts are of messages in closed chunks)."""
        return {name: t.meta for name, t in self._topics.items()}

    @property
    def files(self) -> list[str]:
        """Relative paths of the .mcap files written so far."""
        return [f.path for f in self._files]

    @property
    def message_count(self) -> int:
        """Messages written, including those in the open chunk."""
        return sum(f.message_count for f in self._files) + self._pending_count

    @_locked
    def create_topic(
        self,
        name: str,
        type_name: str,
        offered_qos_profiles: list[dict[str, Any]] | None = None,
        *,
        definition: MessageDefinition | None = None,
    ) -> TopicMetadata:
        """Add a topic (schema + channel). The definition and type hash are looked up from the
        installed ``.msg``/``.json`` unless ``definition`` is given.

        :raises BagWriterError: if the topic exists with another type or the type is unknown.
        """
        self._check_open()
        try:
            type_name = normalize_type_name(type_name)
        except LookupError as exc:
            raise BagWriterError(f"topic {name}: {exc}") from None
        if name in self._topics:
            existing = self._topics[name]
            if existing.meta.type != type_name:
                raise BagWriterError(
                    f"topic {name} already recorded as {existing.meta.type}, not {type_name}")
            return existing.meta
        if definition is None:
            try:
                definition = message_definition(type_name)
            except LookupError as exc:
                raise BagWriterError(f"topic {name}: {exc}") from None
        profiles = [_normalize_qos(p) for p in (offered_qos_profiles or [])]
        meta = TopicMetadata(name=name, type=type_name, offered_qos_profiles=profiles,
                             type_description_hash=definition.type_hash)
        topic = _Topic(meta=meta, definition=definition)
        self._topics[name] = topic
        self._register(topic)
        self._write_metadata_yaml()
        return meta

    @_locked
    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None,
              sequence: int = 0) -> None:
        """Write one message (its CDR bytes) to a created topic.

        :param log_time_ns: receive time, ns (sim time when recording with use_sim_time)
        :param publish_time_ns: send time, ns (defaults to ``log_time_ns``)
        """
        self._check_open()
        t = self._topics.get(topic)
        if t is None:
            raise BagWriterError(f"topic {topic} was not created (create_topic first)")
        log_time_ns = self._log_time(topic, log_time_ns)
        publish = log_time_ns if publish_time_ns is None else max(0, int(publish_time_ns))
        self._add(t, bytes(data), log_time_ns, publish, int(sequence) & 0xFFFFFFFF)

    @_locked
    def write_many(self, messages: list[tuple[str, bytes, int]]) -> None:
        """Write messages ``(topic, CDR bytes, log time in ns)`` in order, as :meth:`write` with
        the publish time equal to the log time, under one lock (the recorder's batches).

        :raises BagWriterError: as :meth:`write`; its ``written`` attribute says how many of the
            messages were written before the one that failed.
        """
        self._check_open()
        topics = self._topics
        written = 0
        try:
            for topic, data, log_time_ns in messages:
                t = topics.get(topic)
                if t is None:
                    raise BagWriterError(f"topic {topic} was not created (create_topic first)")
                if log_time_ns.__class__ is not int or log_time_ns < 0:
                    log_time_ns = self._log_time(topic, log_time_ns)
                self._add(t, data if data.__class__ is bytes else bytes(data), log_time_ns, log_time_ns, 0)
                written += 1
        except BagWriterError as exc:
            exc.written = written
            raise
        except OSError as exc:
            error = BagWriterError(f"cannot write the bag {self.path}: {_os_reason(self.path, exc)}")
            error.written = written
            raise error from None

    @staticmethod
    def _log_time(topic: str, log_time_ns: int) -> int:
        log_time_ns = int(log_time_ns)
        if log_time_ns < 0:
            _LOG.warning("negative log time %d on %s written as 0", log_time_ns, topic)
            log_time_ns = 0
        return log_time_ns

    def _add(self, t: _Topic, data: bytes, log_time_ns: int, publish_ns: int, sequence: int) -> None:
        if self.max_file_duration_ns:
            starts = [t for t in (self._current.start_ns, self._pending_start) if t is not None]
            if starts and log_time_ns - min(starts) >= self.max_file_duration_ns:
                self._split()
        self._mcap.add_message(t.channel_id, log_time_ns, data, publish_ns, sequence)
        t.pending += 1
        self._pending_count += 1
        self._pending_bytes += len(data) + _MESSAGE_OVERHEAD
        if self._pending_start is None:
            self._pending_start = self._pending_end = log_time_ns
        elif log_time_ns < self._pending_start:
            self._pending_start = log_time_ns
        elif log_time_ns > self._pending_end:
            self._pending_end = log_time_ns
        if self._pending_bytes >= self.chunk_size:
            # metadata.yaml waits for the next flush (flush_period): rewriting it after every chunk
            # cost an in-process recording ~8 µs per tick
            self._close_chunk()
            self._metadata_stale = True

    @_locked
    def add_attachment(self, name: str, data: bytes, media_type: str = "application/octet-stream",
                       log_time_ns: int = 0) -> None:
        """Store a file in the current .mcap (an MCAP attachment; rosbag2 ignores them, Foxglove
        and the ``mcap`` tools list them). ftquad stores the run's parameters this way."""
        self._check_open()
        self.flush()
        now = time.time_ns()
        self._mcap.add_attachment(create_time=now, log_time=int(log_time_ns), name=name, media_type=media_type,
                                  data=bytes(data))
        self._stream.flush()

    @_locked
    def flush(self) -> None:
        """Close the open chunk (if it has messages), hand the bytes to the kernel, and rewrite
        metadata.yaml for what is now in closed chunks. Splits the file if it is over size."""
        self._check_open()
        if self._pending_count == 0 and not self._metadata_stale:
            return
        if self._pending_count:
            self._close_chunk()
        self._last_flush = time.monotonic()
        self._write_metadata_yaml()
        self._metadata_stale = False

    def _close_chunk(self) -> None:
        self._mcap.flush()
        if self.fsync:
            os.fsync(self._stream.fileno())
        self._commit_pending()
        if self.max_file_size and self._stream.tell() >= self.max_file_size:
            self._split()

    @_locked
    def flush_if_older(self, period_s: float) -> bool:
        """:meth:`flush` if messages are pending (or closed since metadata.yaml was written) and
        the last flush is ``period_s`` ago."""
        if (self._pending_count or self._metadata_stale) and time.monotonic() - self._last_flush >= period_s:
            self.flush()
            return True
        return False

    @_locked
    def close(self) -> None:
        """Finish the current file (summary, footer, ``rosbag2`` metadata record) and write the
        final metadata.yaml. Idempotent."""
        if self._closed:
            return
        self._closed = True  # also when finishing fails: a second close must not write again
        self._finish_file()
        self._write_metadata_yaml()

    def metadata(self) -> dict[str, Any]:
        """The bag metadata (version 9 dict) of what is in closed chunks."""
        files = [{"path": f.path, "message_count": f.message_count, "start_ns": f.start_ns,
                  "end_ns": f.end_ns} for f in self._files]
        return bag_metadata_dict([t.meta for t in self._topics.values()], files,
                                 custom_data=self.custom_data)

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- internals ----------------------------------------------------------------------------

    @property
    def _current(self) -> _FileStats:
        return self._files[-1]

    def _check_open(self) -> None:
        if self._closed:
            raise BagWriterError(f"bag {self.path} is closed")

    def _open_file(self) -> None:
        name = file_name(self.path, len(self._files))
        try:
            self._stream = open(self.path / name, "wb")  # noqa: SIM115 - closed in _finish_file
        except OSError as exc:
            raise BagWriterError(f"cannot create {self.path / name}: {exc.strerror}") from None
        # Chunks are closed by this class (flush), never by the MCAP writer on its own, so that
        # every closed chunk is followed by a flush of the file buffer.
        self._mcap = McapWriter(self._stream, chunk_size=2**62, compression=COMPRESSIONS[self.compression])
        self._mcap.start(profile="ros2", library=_LIBRARY)
        self._stream.flush()
        self._files.append(_FileStats(path=name))
        self._schema_ids = {}
        for topic in self._topics.values():
            self._register(topic)

    def _register(self, topic: _Topic) -> None:
        d = topic.definition
        schema_id = self._schema_ids.get(d.type_name)
        if schema_id is None:
            schema_id = self._mcap.register_schema(name=d.type_name, encoding=d.encoding,
                                                   data=d.text.encode("utf-8"))
            self._schema_ids[d.type_name] = schema_id
        topic.channel_id = self._mcap.register_channel(
            topic=topic.meta.name, message_encoding=topic.meta.serialization_format, schema_id=schema_id,
            metadata={
                "offered_qos_profiles": serialize_qos_profiles(topic.meta.offered_qos_profiles),
                "topic_type_hash": topic.meta.type_description_hash,
            })

    def _commit_pending(self) -> None:
        self._current.add(self._pending_count, self._pending_start, self._pending_end)
        for t in self._topics.values():
            t.meta.message_count += t.pending
            t.pending = 0
        self._pending_count = 0
        self._pending_bytes = 0
        self._pending_start = self._pending_end = None

    def _finish_file(self) -> None:
        if self._pending_count:
            self._mcap.flush()
            self._commit_pending()
        # rosbag2 (update_metadata at close/split): the bag metadata so far, without the top key.
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": dump_yaml(self.metadata())})
        self._mcap.finish()
        self._stream.flush()
        if self.fsync:
            os.fsync(self._stream.fileno())
        self._stream.close()

    def _split(self) -> None:
        self._finish_file()
        self._open_file()
        self._write_metadata_yaml()

    def _write_metadata_yaml(self) -> None:
        text = dump_yaml({"rosbag2_bagfile_information": self.metadata()})
        target = self.path / "metadata.yaml"
        tmp = self.path / ".metadata.yaml.tmp"
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            if self.fsync:
                f.flush()
                os.fsync(f.fileno())
        os.replace(tmp, target)

