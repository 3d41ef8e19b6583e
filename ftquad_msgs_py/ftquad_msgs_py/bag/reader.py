"""Read rosbag2 MCAP bags (directories with metadata.yaml, or single .mcap files) as raw messages.

Complete files are read through their summary. A file without summary or footer (a recorder
killed with SIGKILL, a copy cut short) is read sequentially from the start: every record up to
the first incomplete or unreadable one counts, so all messages of the chunks that were
completely written come back, and the reader notes the file as truncated.

Errors a user can cause (no such path, not a bag, not MCAP, unreadable) raise :class:`BagError`
with a message that names the file and the problem. Bags of other formats are named as such, with
the tool that converts them: a rosbag2 sqlite3 bag (``ros2 bag convert``) and a ROS 1 bag
(``rosbags-convert``). An MCAP file that is valid but not all ROS 2 CDR (a Foxglove JSON recording,
say) is read; :attr:`BagTopic.message_encoding` says what its bytes are, and the reader's
``warnings`` name the topics that are not CDR. A bag without any message reads as empty, with a
warning.

No rclpy import.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Metadata, Schema

from ftquad_msgs_py.bag.writer import parse_qos_profiles

__all__ = ["BagError", "BagReader", "BagTopic", "RawMessage", "bag_files"]

_LOG = logging.getLogger(__name__)
_MAGIC = b"\x89MCAP0\r\n"
_CDR = "cdr"
_SQLITE_MAGIC = b"SQLite format 3\x00"
_ROS1_MAGICS = (b"#ROSBAG", b"#ROSRECORD")
_CONVERT_SQLITE = "convert it to MCAP with `ros2 bag convert` (output storage_id: mcap)"
_CONVERT_ROS1 = "convert it with rosbags-convert (pip install rosbags)"
_SERVICE_EVENT = "/_service_event"

try:  # pragma: no cover - both are installed with mcap's compression extras
    import zstandard

    _DECOMPRESS_ERRORS: tuple[type[BaseException], ...] = (zstandard.ZstdError,)
except ImportError:  # pragma: no cover
    _DECOMPRESS_ERRORS = ()
_READ_ERRORS = (McapError, struct.error, ValueError, EOFError, RuntimeError, UnicodeDecodeError,
                KeyError, *_DECOMPRESS_ERRORS)


class BagError(Exception):
    """A bag that does not exist, is not a bag, or cannot be read."""


def _other_format(head: bytes) -> str | None:
    """What a file that starts with ``head`` is, if it is a bag format known not to be MCAP."""
    if head.startswith(_SQLITE_MAGIC[:8]):
        return f"a rosbag2 sqlite3 file: sqlite3 storage is not supported (MCAP only); {_CONVERT_SQLITE}"
    if head.startswith(_ROS1_MAGICS):
        return f"a ROS 1 bag, not supported (ROS 2 MCAP only); {_CONVERT_ROS1}"
    return None


def _not_mcap(path: Path, head: bytes) -> BagError:
    """The error for a file that does not start with the MCAP magic."""
    other = _other_format(head)
    if other:
        return BagError(f"{path} is {other}")
    return BagError(f"{path} is not an MCAP file (bad magic {head[:8]!r})")


def _head(path: Path) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(len(_MAGIC))
    except OSError:
        return b""


@dataclass
class BagTopic:
    """A topic as stored in the bag.

    :param name: topic name
    :param type: ``pkg/msg/Type`` (the schema name)
    :param schema_encoding: ``ros2msg`` normally
    :param schema_text: the full definition stored in the bag
    :param qos_text: ``offered_qos_profiles`` of the channel metadata (YAML text)
    :param type_hash: ``RIHS01_...`` from the channel metadata (may be ``""``)
    :param message_count: messages found (summary statistics, or counted while reading)
    :param message_encoding: the channel's message encoding: ``cdr`` for ROS 2 (others, such as
        ``json`` or ``protobuf``, are not ROS 2 messages)
    """

    name: str
    type: str
    schema_encoding: str
    schema_text: str
    qos_text: str = ""
    type_hash: str = ""
    message_count: int = 0
    message_encoding: str = _CDR

    @property
    def offered_qos_profiles(self) -> list[dict[str, Any]]:
        """The QoS profiles of the channel metadata (``[]`` if absent or unreadable)."""
        try:
            return parse_qos_profiles(self.qos_text)
        except (ValueError, TypeError, RuntimeError):
            return []


@dataclass(frozen=True)
class RawMessage:
    """One stored message: topic, times (ns) and CDR bytes."""

    topic: str
    log_time: int
    publish_time: int
    data: bytes
    sequence: int = 0


def bag_files(path: str | Path) -> tuple[Path, list[Path], dict[str, Any] | None]:
    """``(bag_dir, mcap_files, metadata)`` of a bag directory or a single .mcap file.

    Files come from metadata.yaml's ``relative_file_paths`` when it has them (missing ones are an
    error), else every ``*.mcap`` in the directory in split-index order. ``metadata`` is the
    ``rosbag2_bagfile_information`` dict, or ``None`` without a readable metadata.yaml.

    :raises BagError: if the path does not exist or holds no .mcap file.
    """
    p = Path(path)
    if not p.exists():
        raise BagError(f"no bag at {p}: no such file or directory")
    if p.is_file():
        if p.name == "metadata.yaml":
            p = p.parent
        else:
            return p.parent, [p], None
    metadata = None
    meta_path = p / "metadata.yaml"
    if meta_path.is_file():
        import yaml

        try:
            doc = yaml.load(meta_path.read_text(encoding="utf-8"), Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))
            metadata = doc["rosbag2_bagfile_information"]
        except (yaml.YAMLError, TypeError, KeyError, UnicodeDecodeError) as exc:
            _LOG.warning("%s is not a rosbag2 metadata file (%s); reading the .mcap files directly",
                         meta_path, type(exc).__name__)
            metadata = None
    files: list[Path] = []
    storage = metadata.get("storage_identifier", "mcap") if metadata else "mcap"
    if storage == "sqlite3":
        raise BagError(f"{p} is a rosbag2 sqlite3 bag: sqlite3 storage is not supported (MCAP only); "
                       f"{_CONVERT_SQLITE}")
    if storage != "mcap":
        raise BagError(f"{p}: rosbag2 storage '{storage}' is not supported (MCAP only)")
    if metadata and metadata.get("relative_file_paths"):
        if metadata.get("compression_format"):
            raise BagError(f"{p}: rosbag2 file compression '{metadata['compression_format']}' "
                           "is not supported (MCAP chunk compression is)")
        for rel in metadata["relative_file_paths"]:
            f = p / rel
            if not f.is_file():
                raise BagError(f"{p}: metadata.yaml lists {rel}, which does not exist")
            files.append(f)
    else:
        def index(f: Path) -> tuple[int, str]:
            stem = f.stem.rsplit("_", 1)
            return (int(stem[1]) if len(stem) == 2 and stem[1].isdigit() else 1 << 30, f.name)

        files = sorted(p.glob("*.mcap"), key=index)
    if not files:
        for other in sorted(p.glob("*.db3")) + sorted(p.glob("*.bag")):
            what = _other_format(_head(other))
            if what:
                raise BagError(f"{p} is not an MCAP bag: {other.name} is {what}")
        raise BagError(f"{p} is not a bag: no metadata.yaml with files and no .mcap file")
    return p, files, metadata


_RECORD = struct.Struct("<BQ")
_MESSAGE = struct.Struct("<HIQQ")
_CHUNK = struct.Struct("<QQQII")
_U64 = struct.Struct("<Q")
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
_OP_CHUNK, _OP_ATTACHMENT, _OP_METADATA, _OP_DATA_END = 0x06, 0x09, 0x0C, 0x0F


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise McapError(f"unsupported chunk compression {compression!r}")


def _parse(record_type, body: bytes):
    from io import BytesIO

    from mcap.data_stream import ReadDataStream

    return record_type.read(ReadDataStream(BytesIO(body)))


@dataclass
class _ChannelMessages:
    log_time: list[int] = field(default_factory=list)
    publish_time: list[int] = field(default_factory=list)
    sequence: list[int] = field(default_factory=list)
    data: list[bytes] = field(default_factory=list)
    order: list[int] = field(default_factory=list)  # position in the file, over all channels


class _FileScan:
    """Everything readable in one .mcap file, by one sequential pass over its records.

    Stops at the data-section end (summary not needed), or at the first record that is cut
    short or cannot be decoded (``complete`` False, ``problem`` says why).
    """

    def __init__(self, path: Path, messages: bool = True) -> None:
        self.path = path
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.messages: dict[int, _ChannelMessages] = {}
        self.counts: dict[int, int] = {}
        self.metadata: list[Metadata] = []
        self.attachments: list[Attachment] = []
        self.complete = False
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self.problem = ""
        self.stopped_at = 0
        self.size = 0
        self._keep = messages
        self._next = 0
        try:
            with open(path, "rb") as f:
                buf = f.read()
        except OSError as exc:
            raise BagError(f"cannot read {path}: {exc.strerror}") from None
        self.size = len(buf)
        self._scan(buf)

    def _records(self, buf: bytes, pos: int, end: int, top: bool) -> int:
        """Handle the records in buf[pos:end]; returns where it stopped."""
        unpack_record = _RECORD.unpack_from
        unpack_message = _MESSAGE.unpack_from
        keep = self._keep
        while pos + 9 <= end:
            op, length = unpack_record(buf, pos)
            body = pos + 9
            stop = body + length
            if stop > end:
                if top:
                    self.problem = (f"record (opcode 0x{op:02x}) of {length} bytes at byte {pos} runs past "
                                    f"the end of the file ({end} bytes)")
                else:
                    self.problem = f"chunk record at {pos} runs past the chunk's end"
                return pos
            if op == _OP_MESSAGE:
                channel_id, sequence, log_time, publish_time = unpack_message(buf, body)
                self.counts[channel_id] = self.counts.get(channel_id, 0) + 1
                if self.start_ns is None or log_time < self.start_ns:
                    self.start_ns = log_time
                if self.end_ns is None or log_time > self.end_ns:
                    self.end_ns = log_time
                if keep:
                    bucket = self.messages.get(channel_id)
                    if bucket is None:
                        bucket = self.messages[channel_id] = _ChannelMessages()
                    bucket.log_time.append(log_time)
                    bucket.publish_time.append(publish_time)
                    bucket.sequence.append(sequence)
                    bucket.data.append(buf[body + 22:stop])
                    bucket.order.append(self._next)
                    self._next += 1
            elif op == _OP_CHUNK and top:
                _start, _end, usize, _crc, clen = _CHUNK.unpack_from(buf, body)
                p = body + _CHUNK.size
                compression = buf[p:p + clen].decode("utf-8")
                p += clen
                dlen = _U64.unpack_from(buf, p)[0]
                p += 8
                if p + dlen > stop:
                    self.problem = f"chunk at byte {pos}: data length {dlen} exceeds the record"
                    return pos
                inner = _decompress(compression, buf[p:p + dlen], usize)
                counts_before = dict(self.counts)
                lengths_before = {cid: len(b.data) for cid, b in self.messages.items()}
                got = self._records(inner, 0, len(inner), top=False)
                if got != len(inner):
                    # A damaged chunk: drop what was taken from it, report, stop.
                    self.counts = counts_before
                    for cid, bucket in self.messages.items():
                        n = lengths_before.get(cid, 0)
                        del bucket.log_time[n:], bucket.publish_time[n:], bucket.sequence[n:]
                        del bucket.data[n:], bucket.order[n:]
                    self.problem = f"chunk at byte {pos} is damaged ({self.problem})"
                    return pos
            elif op == _OP_SCHEMA:
                record = _parse(Schema, buf[body:stop])
                self.schemas.setdefault(record.id, record)
            elif op == _OP_CHANNEL:
                record = _parse(Channel, buf[body:stop])
                self.channels.setdefault(record.id, record)
            elif op == _OP_METADATA and top:
                self.metadata.append(_parse(Metadata, buf[body:stop]))
            elif op == _OP_ATTACHMENT and top:
                self.attachments.append(_parse(Attachment, buf[body:stop]))
            elif op in (_OP_DATA_END, _OP_FOOTER) and top:
                self.complete = True
                return stop
            pos = stop
        if top and pos < end:
            self.problem = f"{end - pos} stray bytes at the end"
        return pos

    def _scan(self, buf: bytes) -> None:
        if len(buf) < len(_MAGIC) or buf[:8] != _MAGIC:
            raise _not_mcap(self.path, buf[:8])
        if len(buf) < 17 or buf[8] != _OP_HEADER:
            raise BagError(f"{self.path} is corrupt: no MCAP header record after the magic")
        try:
            self.stopped_at = self._records(buf, 8, len(buf), top=True)
        except _READ_ERRORS as exc:
            self.problem = f"{type(exc).__name__}: {exc}"
        if not self.complete and not self.problem:
            self.problem = "no data-end record (file cut short)"


class BagReader:
    """Reads the messages of a bag (directory or .mcap file).

    :param path: bag directory, its metadata.yaml, or one .mcap file
    :raises BagError: missing path, not a bag, not an MCAP file

    ``path`` is then the bag directory, or the .mcap file when one was given (so that messages
    name it, and nothing reads the other files of its folder).
    """

    def __init__(self, path: str | Path) -> None:
        bag_dir, self.files, self.metadata = bag_files(path)
        given = Path(path)
        self.path = given if given.is_file() and given.name != "metadata.yaml" else bag_dir
        self.truncated_files: list[Path] = []
        self.warnings: list[str] = []
        self.topics: dict[str, BagTopic] = {}
        self._indexed: dict[Path, bool] = {}
        #: first and last log time of the bag, ns (None if it has no message)
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        for f in self.files:
            schemas, channels, counts = self._summary(f)
            for cid, ch in channels.items():
                self._add_topic(ch, schemas.get(ch.schema_id), counts.get(cid, 0))
        foreign = [t for t in self.topics.values() if t.message_encoding != _CDR]
        if foreign:
            self._warn(f"bag {self.path}: {len(foreign)} topic(s) not in ROS 2 CDR encoding, so not decodable "
                       "as ROS 2 messages: " + ", ".join(
                           f"{t.name} (message encoding '{t.message_encoding}', schema "
                           f"'{t.type or 'none'}' {t.schema_encoding or 'none'})" for t in foreign))
        if not self.message_count:
            self._warn(f"bag {self.path} holds no messages "
                       f"({'topics: ' + ', '.join(self.topics) if self.topics else 'and no topics'})")

    def _warn(self, msg: str) -> None:
        self.warnings.append(msg)
        _LOG.warning(msg)

    def _add_topic(self, ch: Channel, schema: Schema | None, count: int) -> None:
        topic = self.topics.get(ch.topic)
        if topic is None:
            topic = BagTopic(
                name=ch.topic,
                type=schema.name if schema else "",
                schema_encoding=schema.encoding if schema else "",
                schema_text=schema.data.decode("utf-8", "replace") if schema else "",
                qos_text=ch.metadata.get("offered_qos_profiles", ""),
                type_hash=ch.metadata.get("topic_type_hash", ""),
                message_encoding=ch.message_encoding,
            )
            self.topics[ch.topic] = topic
        topic.message_count += count

    def _summary(self, path: Path) -> tuple[dict[int, Schema], dict[int, Channel], dict[int, int]]:
        """Schemas, channels and counts: from the summary, else by a sequential pass."""
        try:
            with open(path, "rb") as f:
                head = f.read(len(_MAGIC))
                if head != _MAGIC:
                    raise _not_mcap(path, head)
                f.seek(0)
                summary = SeekingReader(f).get_summary()
        except BagError:
            raise
        except OSError as exc:
            if not path.is_file():
                raise BagError(f"cannot read {path}: {exc.strerror}") from None
            summary = None
        except _READ_ERRORS:
            summary = None
        if summary is not None and summary.statistics is not None:
            self._indexed[path] = True
            if summary.statistics.message_count:
                self._extend(summary.statistics.message_start_time, summary.statistics.message_end_time)
            return dict(summary.schemas), dict(summary.channels), dict(summary.statistics.channel_message_counts)
        scan = _FileScan(path, messages=False)
        self._note_truncation(scan)
        if scan.start_ns is not None:
            self._extend(scan.start_ns, scan.end_ns)
        return scan.schemas, scan.channels, scan.counts

    def _extend(self, start: int, end: int) -> None:
        self.start_ns = start if self.start_ns is None else min(self.start_ns, start)
        self.end_ns = end if self.end_ns is None else max(self.end_ns, end)

    def _note_truncation(self, scan: _FileScan) -> None:
        if scan.path in self.truncated_files:
            return
        self.truncated_files.append(scan.path)
        n = sum(scan.counts.values())
        msg = (f"{scan.path.name}: no summary (recording not finalized); read sequentially: {n} "
               f"messages in complete chunks, up to byte {scan.stopped_at} of {scan.size} "
               f"({scan.problem or 'complete data section'})")
        self._warn(msg)

    @property
    def truncated(self) -> bool:
        """Whether some file had no summary (read sequentially up to its last complete chunk)."""
        return bool(self.truncated_files)

    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self.topics.values())

    def _scans(self) -> Iterator[_FileScan]:
        for path in self.files:
            scan = _FileScan(path)
            if not scan.complete and not self._indexed.get(path):
                self._note_truncation(scan)
            elif not scan.complete:
                raise BagError(f"{path} is corrupt: {scan.problem}")
            yield scan

    def raw_by_topic(self, topics: Iterable[str] | None = None) -> dict[str, dict[str, list]]:
        """Per topic: lists ``log_time``, ``publish_time``, ``sequence``, ``data``, in file order."""
        wanted = set(topics) if topics is not None else None
        out: dict[str, dict[str, list]] = {
            name: {"log_time": [], "publish_time": [], "sequence": [], "data": []}
            for name in self.topics if wanted is None or name in wanted}
        for scan in self._scans():
            for cid, bucket in scan.messages.items():
                ch = scan.channels.get(cid)
                if ch is None or ch.topic not in out:
                    continue
                dest = out[ch.topic]
                dest["log_time"].extend(bucket.log_time)
                dest["publish_time"].extend(bucket.publish_time)
                dest["sequence"].extend(bucket.sequence)
                dest["data"].extend(bucket.data)
        return out

    def messages(self, topics: Iterable[str] | None = None,
                 log_time_order: bool = True) -> Iterator[RawMessage]:
        """The stored messages, file by file (each file read whole, one at a time).

        :param topics: only these topics (all if ``None``)
        :param log_time_order: sort by log time within each file (ties in file order), else
            file order
        """
        wanted = set(topics) if topics is not None else None
        for scan in self._scans():
            items: list[tuple[int, int, RawMessage]] = []
            for cid, bucket in scan.messages.items():
                ch = scan.channels.get(cid)
                if ch is None or (wanted is not None and ch.topic not in wanted):
                    continue
                items.extend(
                    (lt if log_time_order else 0, order, RawMessage(ch.topic, lt, pt, d, sq))
                    for lt, pt, sq, d, order in zip(bucket.log_time, bucket.publish_time, bucket.sequence,
                                                    bucket.data, bucket.order, strict=True))
            items.sort(key=lambda item: (item[0], item[1]))
            for _, _, message in items:
                yield message

    def attachments(self) -> list[Attachment]:
        """The MCAP attachments of all files (``name``, ``media_type``, ``data``), in file order."""
        out: list[Attachment] = []
        for path in self.files:
            if self._indexed.get(path):
                try:
                    with open(path, "rb") as f:
                        out.extend(SeekingReader(f).iter_attachments())
                    continue
                except _READ_ERRORS:
                    pass
            out.extend(_FileScan(path, messages=False).attachments)
        return out

    def recorded_topics(self, include_service_events: bool = False) -> list[str]:
        """Topic names, service-event topics left out unless asked for."""
        return [t for t in self.topics if include_service_events or not t.endswith(_SERVICE_EVENT)]
