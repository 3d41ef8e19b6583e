"""ftquad's MCAP writer against the ``mcap`` package's: the same calls give the same file, byte for byte.

The reference is another implementation (``mcap.writer.Writer`` in the configuration a rosbag2
bag uses); the files are also read back with ``mcap``'s reader, CRCs checked.
"""

from __future__ import annotations

import io
import random

import pytest
from ftquad_msgs_py.bag.mcap_writer import McapWriter
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as ReferenceWriter

COMPRESSIONS = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "": CompressionType.NONE}


def _random_calls(rng: random.Random, messages: int) -> list[tuple]:
    """A recording's calls: schemas and channels (some registered mid-recording), messages with
    times that mostly rise but sometimes step back, attachments, metadata and chunk flushes."""
    calls: list[tuple] = [("schema", "std_msgs/msg/String", "ros2msg", b"string data\n")]
    channels = 0

    def channel():
        nonlocal channels
        channels += 1
        schema = rng.randint(1, sum(c[0] == "schema" for c in calls))
        meta = {"offered_qos_profiles": "- history: keep_last\n" * rng.randint(0, 2), "topic_type_hash": "RIHS01_ab"}
        calls.append(("channel", f"/ftquad/topic_{channels}", "cdr", schema, meta if rng.random() < 0.8 else {}))

    channel()
    t = 1_000_000_000
    for _ in range(messages):
        u = rng.random()
        if u < 0.01:
            calls.append(("schema", f"pkg/msg/T{rng.randint(0, 99)}", "ros2msg", rng.randbytes(rng.randint(0, 40))))
        elif u < 0.03:
            channel()
        elif u < 0.04:
            calls.append(("attachment", t, t + 5, f"file{rng.randint(0, 9)}.yaml", "application/yaml",
                          rng.randbytes(rng.randint(0, 300))))
        elif u < 0.05:
            calls.append(("metadata", "rosbag2", {"serialized_metadata": "x" * rng.randint(0, 50)}))
        elif u < 0.07:
            calls.append(("flush",))
        t += rng.choice((2_000_000, 2_000_000, 0, -1_000_000))
        size = rng.choice((0, 8, 60, 300, rng.randint(0, 3000)))
        calls.append(("message", rng.randint(1, channels), max(t, 0), rng.randbytes(size),
                      max(t - rng.randint(0, 1000), 0), rng.randint(0, 2**32 - 1)))
    return calls


def _play(writer, calls: list[tuple]) -> None:
    writer.start(profile="ros2", library="ftquad test")
    for call in calls:
        kind, args = call[0], call[1:]
        if kind == "schema":
            writer.register_schema(name=args[0], encoding=args[1], data=args[2])
        elif kind == "channel":
            writer.register_channel(topic=args[0], message_encoding=args[1], schema_id=args[2], metadata=args[3])
        elif kind == "message":
            writer.add_message(channel_id=args[0], log_time=args[1], data=args[2], publish_time=args[3],
                               sequence=args[4])
        elif kind == "attachment":
            writer.add_attachment(log_time=args[0], create_time=args[1], name=args[2], media_type=args[3],
                                  data=args[4])
        elif kind == "metadata":
            writer.add_metadata(args[0], args[1])
        elif kind == "flush":
            writer.flush()
    writer.finish()


def _reference_bytes(calls, compression, chunk_size) -> bytes:
    out = io.BytesIO()
    _play(ReferenceWriter(out, chunk_size=chunk_size, compression=COMPRESSIONS[compression],
                          index_types=IndexType.ALL, enable_crcs=True), calls)
    return out.getvalue()


def _own_bytes(calls, compression, chunk_size) -> bytes:
    out = io.BytesIO()
    _play(McapWriter(out, chunk_size=chunk_size, compression=compression), calls)
    return out.getvalue()


@pytest.mark.parametrize("compression", ["zstd", "lz4", ""])
@pytest.mark.parametrize("seed", range(6))
def test_the_file_is_the_mcap_packages_byte_for_byte(compression, seed):
    rng = random.Random(1000 * seed + len(compression))
    calls = _random_calls(rng, rng.choice((0, 1, 50, 600)))
    chunk_size = rng.choice((1024, 16 * 1024, 2**62))
    own = _own_bytes(calls, compression, chunk_size)
    assert own == _reference_bytes(calls, compression, chunk_size)
    # and mcap's reader takes it, CRCs checked, with every message in log-time order
    reader = make_reader(io.BytesIO(own), validate_crcs=True)
    sent = sorted(((c[2], c[1], c[3]) for c in calls if c[0] == "message"), key=lambda m: m[0])
    got = [(m.log_time, m.channel_id, m.data) for _, _, m in reader.iter_messages(log_time_order=True)]
    assert sorted(got, key=lambda m: m[0]) == got
    assert sorted(got) == sorted(sent)
    summary = reader.get_summary()
    assert summary.statistics.message_count == len(sent)


def test_a_file_with_no_message_is_the_mcap_packages_too():
    calls = [("schema", "a/msg/B", "ros2msg", b"int32 x\n"), ("channel", "/a", "cdr", 1, {})]
    assert _own_bytes(calls, "zstd", 1024) == _reference_bytes(calls, "zstd", 1024)


def test_an_unknown_compression_is_refused_by_name():
    with pytest.raises(ValueError, match="compression: 'gzip'"):
        McapWriter(io.BytesIO(), compression="gzip")


def test_a_finished_file_cannot_be_finished_again():
    writer = McapWriter(io.BytesIO(), compression="")
    writer.start()
    writer.finish()
    with pytest.raises(RuntimeError, match="already finished"):
        writer.finish()
