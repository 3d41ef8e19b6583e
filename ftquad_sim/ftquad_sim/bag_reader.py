"""Read rosbag2 MCAP bags (directories with metadata.yaml, or single .mcap files) as raw messages.

Complete files are read through their summary. A file without summary or footer (a recorder
killed with SIGKILL, a copy cut short) is read sequentially from the start: every record up to
the first incomplete or unreadable one counts, so all messages of the chunks that were
completely written come back, and the reader notes the file as truncated.

Errors a user can cause (no such path, not a bag, not MCAP, unreadable) raise :class:`BagError`
with a message that names the file and the problem.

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
from mcap.records import Channel, Footer, Message, Metadata, Schema, Statistics
from mcap.stream_reader import StreamReader

from .bag_writer import parse_qos_profiles

__all__ = ["BagError", "BagReader", "BagTopic", "RawMessage", "bag_files"]

_LOG = logging.getLogger(__name__)
_MAGIC = b"\x89MCAP0\r\n"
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


@dataclass
class BagTopic:
    """A topic as stored in the bag.

    :param name: topic name
    :param type: ``pkg/msg/Type`` (the schema name)
    :param schema_encoding: ``ros2msg`` normally
    :param schema_text: the full definition stored in the bag
    :param offered_qos_profiles: QoS profile dicts from the channel metadata
    :param type_hash: ``RIHS01_...`` from the channel metadata (may be ``""``)
    :param message_count: messages found (summary statistics, or counted while reading)
    """

    name: str
    type: str
    schema_encoding: str
    schema_text: str
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)
    type_hash: str = ""
    message_count: int = 0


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
            doc = yaml.safe_load(meta_path.read_text(encoding="utf-8"))
            metadata = doc["rosbag2_bagfile_information"]
        except (yaml.YAMLError, TypeError, KeyError, UnicodeDecodeError) as exc:
            _LOG.warning("%s is not a rosbag2 metadata file (%s); reading the .mcap files directly",
                         meta_path, type(exc).__name__)
            metadata = None
    files: list[Path] = []
    if metadata and metadata.get("relative_file_paths"):
        if metadata.get("storage_identifier", "mcap") != "mcap":
            raise BagError(f"{p}: storage '{metadata.get('storage_identifier')}' is not mcap")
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
        raise BagError(f"{p} is not a bag: no metadata.yaml with files and no .mcap file")
    return p, files, metadata


class _FileContents:
    """Schemas, channels and (for sequential reads) messages of one .mcap file."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.counts: dict[int, int] = {}
        self.metadata: list[Metadata] = []
        self.indexed = False
        self.truncated = False
        self.problem = ""


class BagReader:
    """Reads the messages of a bag (directory or .mcap file).

    :param path: bag directory, its metadata.yaml, or one .mcap file
    :raises BagError: missing path, not a bag, not an MCAP file
    """

    def __init__(self, path: str | Path) -> None:
        self.path, self.files, self.metadata = bag_files(path)
        self.truncated_files: list[Path] = []
        self.warnings: list[str] = []
        self._contents = [self._scan(f) for f in self.files]
        self.topics: dict[str, BagTopic] = {}
        for contents in self._contents:
            for cid, ch in contents.channels.items():
                schema = contents.schemas.get(ch.schema_id)
                topic = self.topics.get(ch.topic)
                if topic is None:
                    qos_text = ch.metadata.get("offered_qos_profiles", "")
                    try:
                        qos = parse_qos_profiles(qos_text)
                    except (ValueError, TypeError, RuntimeError):
                        qos = []
                    topic = BagTopic(
                        name=ch.topic,
                        type=schema.name if schema else "",
                        schema_encoding=schema.encoding if schema else "",
                        schema_text=schema.data.decode("utf-8", "replace") if schema else "",
                        offered_qos_profiles=qos,
                        type_hash=ch.metadata.get("topic_type_hash", ""),
                    )
                    self.topics[ch.topic] = topic
                topic.message_count += contents.counts.get(cid, 0)

    @property
    def truncated(self) -> bool:
        """Whether some file had no summary (read sequentially up to its last complete record)."""
        return bool(self.truncated_files)

    @property
    def message_count(self) -> int:
        return sum(t.message_count for t in self.topics.values())

    def _check_magic(self, path: Path) -> None:
        try:
            with open(path, "rb") as f:
                head = f.read(len(_MAGIC))
        except OSError as exc:
            raise BagError(f"cannot read {path}: {exc.strerror}") from None
        if len(head) < len(_MAGIC):
            raise BagError(f"{path} is empty or shorter than an MCAP header")
        if head != _MAGIC:
            raise BagError(f"{path} is not an MCAP file (bad magic {head[:8]!r})")

    def _scan(self, path: Path) -> _FileContents:
        """Schemas, channels, counts: from the summary, or by a sequential pass."""
        self._check_magic(path)
        contents = _FileContents(path)
        try:
            with open(path, "rb") as f:
                summary = SeekingReader(f).get_summary()
        except _READ_ERRORS:
            summary = None
        if summary is not None and summary.statistics is not None and summary.chunk_indexes:
            contents.indexed = True
            contents.schemas = dict(summary.schemas)
            contents.channels = dict(summary.channels)
            contents.counts = dict(summary.statistics.channel_message_counts)
            return contents
        # No usable summary: one sequential pass to find what is readable.
        for _ in self._sequential(contents, count_only=True):
            pass
        return contents

    def _sequential(self, contents: _FileContents, count_only: bool = False,
                    topics: set[str] | None = None) -> Iterator[tuple[Channel, Message]]:
        """Records of a file in file order until the end or the first unreadable record."""
        path = contents.path
        counting = count_only
        if counting:
            contents.counts = {}
        footer_seen = False
        with open(path, "rb") as f:
            records = StreamReader(f, record_size_limit=1 << 32).records
            while True:
                try:
                    record = next(records)
                except StopIteration:
                    break
                except _READ_ERRORS as exc:
                    if counting:
                        contents.truncated = True
                        contents.problem = f"{type(exc).__name__}: {exc}".rstrip(": ")
                        if path not in self.truncated_files:
                            self.truncated_files.append(path)
                            n = sum(contents.counts.values())
                            msg = (f"{path.name}: no summary; read sequentially, {n} messages up to "
                                   f"byte {f.tell()} of {path.stat().st_size} "
                                   f"(stopped at {contents.problem or 'end of data'})")
                            self.warnings.append(msg)
                            _LOG.warning(msg)
                    break
                if isinstance(record, Message):
                    ch = contents.channels.get(record.channel_id)
                    if ch is None:
                        continue
                    if counting:
                        contents.counts[record.channel_id] = contents.counts.get(record.channel_id, 0) + 1
                    elif topics is None or ch.topic in topics:
                        yield ch, record
                elif isinstance(record, Schema):
                    contents.schemas.setdefault(record.id, record)
                elif isinstance(record, Channel):
                    contents.channels.setdefault(record.id, record)
                elif isinstance(record, Metadata) and counting:
                    contents.metadata.append(record)
                elif isinstance(record, (Footer, Statistics)):
                    footer_seen = footer_seen or isinstance(record, Footer)
        if counting and not footer_seen and not contents.truncated:
            contents.truncated = True
            self.truncated_files.append(path)
            msg = f"{path.name}: no footer; read sequentially, all records complete"
            self.warnings.append(msg)
            _LOG.warning(msg)

    def messages(self, topics: Iterable[str] | None = None,
                 log_time_order: bool = True) -> Iterator[RawMessage]:
        """The stored messages, file by file.

        :param topics: only these topics (all if ``None``)
        :param log_time_order: sort by log time within each file (else file order, faster)
        """
        wanted = set(topics) if topics is not None else None
        for contents in self._contents:
            if contents.indexed:
                try:
                    with open(contents.path, "rb") as f:
                        reader = SeekingReader(f)
                        for _schema, ch, m in reader.iter_messages(
                                topics=sorted(wanted) if wanted is not None else None,
                                log_time_order=log_time_order):
                            yield RawMessage(ch.topic, m.log_time, m.publish_time, m.data, m.sequence)
                except _READ_ERRORS as exc:
                    raise BagError(f"{contents.path}: corrupt ({type(exc).__name__}: {exc})") from None
                continue
            stream = ((ch, m) for ch, m in self._sequential(contents, topics=wanted))
            if log_time_order:
                stream = iter(sorted(stream, key=lambda cm: cm[1].log_time))
            for ch, m in stream:
                yield RawMessage(ch.topic, m.log_time, m.publish_time, m.data, m.sequence)

    def raw_by_topic(self, topics: Iterable[str] | None = None) -> dict[str, list[Message]]:
        """All messages grouped per topic, in file order (fast path for the loader)."""
        wanted = set(topics) if topics is not None else None
        out: dict[str, list[Message]] = {name: [] for name in self.topics
                                         if wanted is None or name in wanted}
        for contents in self._contents:
            if contents.indexed:
                try:
                    with open(contents.path, "rb") as f:
                        for _schema, ch, m in SeekingReader(f).iter_messages(
                                topics=sorted(out), log_time_order=False):
                            out[ch.topic].append(m)
                except _READ_ERRORS as exc:
                    raise BagError(f"{contents.path}: corrupt ({type(exc).__name__}: {exc})") from None
            else:
                for ch, m in self._sequential(contents, topics=set(out)):
                    out[ch.topic].append(m)
        return out

    def recorded_topics(self, include_service_events: bool = False) -> list[str]:
        """Topic names, service-event topics left out unless asked for."""
        return [t for t in self.topics if include_service_events or not t.endswith(_SERVICE_EVENT)]
