"""A chunked, indexed MCAP writer whose per-message cost is one struct pack (issue 13).

The ``mcap`` package's ``Writer`` builds a ``Message`` dataclass and writes it field by field into a
``BytesIO`` for every message: about 4 µs, most of what recording a 500 Hz system costs in the
recorder's process. This writer keeps the open chunk in one ``bytearray`` and appends a message
with one precompiled ``struct`` pack (≈0.6 µs); its message indexes are flat lists packed once per
chunk.

The file is the one ``mcap.writer.Writer(stream, chunk_size=…, compression=…,
index_types=IndexType.ALL, enable_crcs=True)`` writes for the same calls, byte for byte (tested):
schemas and channels go into the chunk open when they are registered, every closed chunk is
followed by its message indexes, and ``finish`` writes the data end, the summary (schemas, channels,
statistics, chunk, attachment and metadata indexes), the summary offsets and the footer with its
CRC. So every MCAP reader, ``ros2 bag`` and Foxglove read it as they read the ``mcap`` package's
files. Only that configuration is offered: it is the one a rosbag2-compatible bag needs.

Compression: ``"zstd"`` (``zstandard.compress``, its default level, as ``mcap`` does), ``"lz4"``
(``lz4.frame.compress``) or ``""`` (none).
"""

from __future__ import annotations

import struct
import zlib
from typing import BinaryIO

__all__ = ["MAGIC", "McapWriter"]

#: The 8 bytes an MCAP file starts and ends with.
MAGIC = b"\x89MCAP0\r\n"

_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_MESSAGE_INDEX, _CHUNK_INDEX, _ATTACHMENT, _ATTACHMENT_INDEX = 0x07, 0x08, 0x09, 0x0A
_STATISTICS, _METADATA, _METADATA_INDEX, _SUMMARY_OFFSET, _DATA_END = 0x0B, 0x0C, 0x0D, 0x0E, 0x0F

#: A message record up to its data: opcode, record length, channel id, sequence, log time, publish time.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_CONTENT = 2 + 4 + 8 + 8  # the head's bytes after opcode and length
_RECORD_HEAD = struct.Struct("<BQ")
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")


def _string(value: str) -> bytes:
    data = value.encode()
    return _U32.pack(len(data)) + data


def _string_map(values: dict[str, str]) -> bytes:
    body = b"".join(_string(k) + _string(v) for k, v in values.items())
    return _U32.pack(len(body)) + body


def _record(opcode: int, content: bytes) -> bytes:
    return _RECORD_HEAD.pack(opcode, len(content)) + content


def _compressor(compression: str):
    if compression == "zstd":
        import zstandard

        return zstandard.compress
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.compress
    if compression == "":
        return None
    raise ValueError(f"compression: {compression!r} is not one of 'zstd', 'lz4', '' (none)")


class McapWriter:
    """Writes one MCAP file to ``stream`` (opened for binary writing, at the position the file starts).

    :param chunk_size: a chunk closes once its uncompressed records pass this many bytes
    :param compression: ``"zstd"``, ``"lz4"`` or ``""``

    Not thread-safe: :class:`~ftquad_msgs_py.bag.writer.BagWriter` locks around it.
    """

    def __init__(self, stream: BinaryIO, chunk_size: int = 1024 * 1024, compression: str = "zstd") -> None:
        self._stream = stream
        self._offset = stream.tell()  # the file position, tracked: tell() on every record is slow
        self._chunk_size = int(chunk_size)
        self._compression = compression
        self._compress = _compressor(compression)
        self._schemas: list[bytes] = []  # records, in id order
        self._channels: list[bytes] = []
        self._chunk = bytearray()
        # per channel of the open chunk, in order of first message: flat [log time, offset, ...]
        self._chunk_index: dict[int, list[int]] = {}
        self._chunk_start = self._chunk_end = 0
        self._chunk_messages = 0
        self._chunk_indexes: list[bytes] = []
        self._attachment_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        # the closed chunks' messages: per channel (in order of first message), in all, their times
        self._channel_counts: dict[int, int] = {}
        self._message_count = 0
        self._start_time = self._end_time = 0
        self._finished = False

    # -- file structure ------------------------------------------------------------------------
    def _write(self, data: bytes | bytearray) -> None:
        self._stream.write(data)
        self._offset += len(data)

    def start(self, profile: str = "", library: str = "") -> None:
        """Write the magic and the header."""
        self._write(MAGIC + _record(_HEADER, _string(profile) + _string(library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Add a schema; returns its id (1, 2, …)."""
        schema_id = len(self._schemas) + 1
        record = _record(_SCHEMA, _U16.pack(schema_id) + _string(name) + _string(encoding)
                         + _U32.pack(len(data)) + bytes(data))
        self._schemas.append(record)
        self._chunk += record
        self._close_chunk_if_full()
        return schema_id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        """Add a channel; returns its id (1, 2, …)."""
        channel_id = len(self._channels) + 1
        record = _record(_CHANNEL, _U16.pack(channel_id) + _U16.pack(schema_id) + _string(topic)
                         + _string(message_encoding) + _string_map(metadata or {}))
        self._channels.append(record)
        self._chunk += record
        self._close_chunk_if_full()
        return channel_id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        """Append one message (``data``: its encoded bytes) to the open chunk. Times in ns."""
        chunk = self._chunk
        if self._chunk_messages:
            if log_time < self._chunk_start:
                self._chunk_start = log_time
            if log_time > self._chunk_end:
                self._chunk_end = log_time
        else:
            self._chunk_start = self._chunk_end = log_time
        index = self._chunk_index.get(channel_id)
        if index is None:
            index = self._chunk_index[channel_id] = []
        index.append(log_time)
        index.append(len(chunk))
        chunk += _MESSAGE_HEAD.pack(_MESSAGE, _MESSAGE_CONTENT + len(data), channel_id, sequence,
                                    log_time, publish_time)
        chunk += data
        self._chunk_messages += 1
        if len(chunk) > self._chunk_size:
            self.close_chunk()

    def add_attachment(self, create_time: int, log_time: int, name: str, media_type: str, data: bytes) -> None:
        """Write an attachment record (after the open chunk's records written so far)."""
        content = (_U64.pack(log_time) + _U64.pack(create_time) + _string(name) + _string(media_type)
                   + _U64.pack(len(data)) + bytes(data))
        content += _U32.pack(zlib.crc32(content))
        offset = self._offset
        record = _record(_ATTACHMENT, content)
        self._write(record)
        self._attachment_indexes.append(_record(
            _ATTACHMENT_INDEX, _U64.pack(offset) + _U64.pack(len(record)) + _U64.pack(log_time)
            + _U64.pack(create_time) + _U64.pack(len(data)) + _string(name) + _string(media_type)))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a metadata record (a named string map)."""
        offset = self._offset
        record = _record(_METADATA, _string(name) + _string_map(data))
        self._write(record)
        self._metadata_indexes.append(_record(_METADATA_INDEX, _U64.pack(offset) + _U64.pack(len(record))
                                              + _string(name)))

    def _close_chunk_if_full(self) -> None:
        if len(self._chunk) > self._chunk_size:
            self.close_chunk()

    def close_chunk(self) -> None:
        """Write the open chunk and its message indexes, if it holds a message (schemas and
        channels alone wait for the next chunk)."""
        if not self._chunk_messages:
            return
        records = bytes(self._chunk)
        compressed = self._compress(records) if self._compress is not None else records
        chunk_start = self._offset
        chunk = _record(_CHUNK, _U64.pack(self._chunk_start) + _U64.pack(self._chunk_end)
                        + _U64.pack(len(records)) + _U32.pack(zlib.crc32(records))
                        + _string(self._compression) + _U64.pack(len(compressed)) + compressed)
        self._write(chunk)
        index_start = self._offset
        offsets = bytearray()
        indexes = bytearray()
        counts = self._channel_counts
        for channel_id, entries in self._chunk_index.items():
            offsets += _U16.pack(channel_id) + _U64.pack(index_start + len(indexes))
            indexes += _record(_MESSAGE_INDEX, _U16.pack(channel_id) + _U32.pack(8 * len(entries))
                               + struct.pack(f"<{len(entries)}Q", *entries))
            counts[channel_id] = counts.get(channel_id, 0) + len(entries) // 2
        self._write(indexes)
        # The file's statistics from its chunks' (every message is in one), not per message.
        if self._message_count:
            self._start_time = min(self._start_time, self._chunk_start)
            self._end_time = max(self._end_time, self._chunk_end)
        else:
            self._start_time, self._end_time = self._chunk_start, self._chunk_end
        self._message_count += self._chunk_messages
        self._chunk_indexes.append(_record(
            _CHUNK_INDEX, _U64.pack(self._chunk_start) + _U64.pack(self._chunk_end) + _U64.pack(chunk_start)
            + _U64.pack(len(chunk)) + _U32.pack(len(offsets)) + offsets + _U64.pack(len(indexes))
            + _string(self._compression) + _U64.pack(len(compressed)) + _U64.pack(len(records))))
        self._chunk.clear()
        self._chunk_index = {}
        self._chunk_messages = 0
        self._chunk_start = self._chunk_end = 0

    def flush(self) -> None:
        """Close the open chunk (if it holds a message) and flush the stream."""
        self.close_chunk()
        self._stream.flush()

    def finish(self) -> None:
        """Close the open chunk, then write the data end, the summary and the footer. The stream
        stays open."""
        if self._finished:
            raise RuntimeError("the MCAP file is already finished")
        self._finished = True
        self.close_chunk()
        self._write(_record(_DATA_END, _U32.pack(0)))  # no data-section CRC, as mcap's default
        summary_start = self._offset
        summary = bytearray()
        groups = []
        counts = b"".join(_U16.pack(c) + _U64.pack(n) for c, n in self._channel_counts.items())
        statistics = _record(_STATISTICS, _U64.pack(self._message_count) + _U16.pack(len(self._schemas))
                             + _U32.pack(len(self._channels)) + _U32.pack(len(self._attachment_indexes))
                             + _U32.pack(len(self._metadata_indexes)) + _U32.pack(len(self._chunk_indexes))
                             + _U64.pack(self._start_time) + _U64.pack(self._end_time)
                             + _U32.pack(len(counts)) + counts)
        for opcode, records in ((_SCHEMA, self._schemas), (_CHANNEL, self._channels),
                                (_STATISTICS, [statistics]), (_CHUNK_INDEX, self._chunk_indexes),
                                (_ATTACHMENT_INDEX, self._attachment_indexes),
                                (_METADATA_INDEX, self._metadata_indexes)):
            start = len(summary)
            for record in records:
                summary += record
            groups.append((opcode, summary_start + start, len(summary) - start))
        summary_offset_start = summary_start + len(summary)
        for opcode, start, length in groups:
            summary += _record(_SUMMARY_OFFSET, bytes([opcode]) + _U64.pack(start) + _U64.pack(length))
        footer_head = _RECORD_HEAD.pack(_FOOTER, 8 + 8 + 4) + _U64.pack(summary_start) + _U64.pack(summary_offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._write(summary)
        self._write(footer_head + _U32.pack(crc) + MAGIC)
