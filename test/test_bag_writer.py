"""The bag writer, reader and loader without nodes: rosbag2 format, compatibility with readers this
project did not write (mcap + mcap-ros2-support), splitting, truncation, corruption, and the
loader's arrays against the values written."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from _bag_support import FAKE_TOPICS, TICK_NS, path_message, serialized, tick_messages
from ftquad_msgs_py.bag.loader import BagError, decode_cdr_messages, load_bag
from ftquad_msgs_py.bag.reader import BagReader
from ftquad_msgs_py.bag.recorder_node import import_message_type
from ftquad_msgs_py.bag.writer import BagWriter, BagWriterError, parse_qos_profiles
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message

QOS = {
    "stream": dict(history="keep_last", depth=1000, reliability="reliable", durability="volatile",
                   deadline=2**63 - 1, lifespan=2**63 - 1, liveliness="automatic",
                   liveliness_lease_duration=2**63 - 1, avoid_ros_namespace_conventions=False),
}
QOS["latched"] = {**QOS["stream"], "depth": 1, "durability": "transient_local"}
QOS["clock"] = {**QOS["stream"], "depth": 1}
TICKS = 300

# rosbag2_storage/yaml.hpp (metadata version 9): keys in the order rosbag2 writes them.
BAG_KEYS = ["version", "storage_identifier", "duration", "starting_time", "message_count",
            "topics_with_message_count", "compression_format", "compression_mode", "relative_file_paths",
            "files", "custom_data", "ros_distro"]
TOPIC_KEYS = ["name", "type", "serialization_format", "offered_qos_profiles", "type_description_hash"]
QOS_KEYS = ["history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
            "liveliness_lease_duration", "avoid_ros_namespace_conventions"]


def write_fake_bag(path: Path, ticks: int = TICKS, **options) -> dict[str, list[bytes]]:
    """A bag of the fake run; returns the bytes written per topic."""
    sent: dict[str, list[bytes]] = {t: [] for t in FAKE_TOPICS}
    with BagWriter(path, **options) as bag:
        for name, (type_name, kind) in FAKE_TOPICS.items():
            bag.create_topic(name, type_name, [QOS[kind]])
        data = serialized({"/ftquad/path": path_message()})["/ftquad/path"]
        bag.write("/ftquad/path", data, 0)
        sent["/ftquad/path"].append(data)
        for k in range(1, ticks + 1):
            for topic, data in serialized(tick_messages(k)).items():
                bag.write(topic, data, k * TICK_NS)
                sent[topic].append(data)
    return sent


@pytest.fixture(scope="module")
def fake_bag(tmp_path_factory) -> tuple[Path, dict[str, list[bytes]]]:
    path = tmp_path_factory.mktemp("bags") / "fake_run"
    sent = write_fake_bag(path, chunk_size=16 * 1024)
    return path, sent


def metadata_yaml(path: Path) -> dict:
    doc = yaml.safe_load((path / "metadata.yaml").read_text())
    assert list(doc) == ["rosbag2_bagfile_information"]
    return doc["rosbag2_bagfile_information"]


def test_bag_directory_and_metadata_follow_rosbag2_jazzy(fake_bag):
    path, sent = fake_bag
    assert sorted(p.name for p in path.iterdir()) == ["fake_run_0.mcap", "metadata.yaml"]
    meta = metadata_yaml(path)
    assert list(meta) == BAG_KEYS
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap" and meta["ros_distro"] == "jazzy"
    # MCAP chunk compression is internal to the file: rosbag2 file/message compression stays off.
    assert meta["compression_format"] == "" and meta["compression_mode"] == ""
    assert meta["relative_file_paths"] == ["fake_run_0.mcap"]
    assert meta["message_count"] == sum(len(v) for v in sent.values())
    assert meta["starting_time"] == {"nanoseconds_since_epoch": 0}
    assert meta["duration"] == {"nanoseconds": TICKS * TICK_NS}
    assert meta["files"] == [{"path": "fake_run_0.mcap", "starting_time": meta["starting_time"],
                              "duration": meta["duration"], "message_count": meta["message_count"]}]
    assert meta["custom_data"] is None  # yaml-cpp writes an empty map as ~
    by_name = {}
    for entry in meta["topics_with_message_count"]:
        assert list(entry) == ["topic_metadata", "message_count"]
        tm = entry["topic_metadata"]
        assert list(tm) == TOPIC_KEYS and tm["serialization_format"] == "cdr"
        assert tm["type_description_hash"].startswith("RIHS01_")
        for qos in tm["offered_qos_profiles"]:
            assert list(qos) == QOS_KEYS
            assert qos["deadline"] == {"sec": 9223372036, "nsec": 854775807}
        by_name[tm["name"]] = entry
    assert {n: e["message_count"] for n, e in by_name.items()} == {t: len(v) for t, v in sent.items()}
    assert by_name["/ftquad/path"]["topic_metadata"]["offered_qos_profiles"][0]["durability"] == "transient_local"


def test_mcap_package_reads_and_decodes_every_message(fake_bag):
    """The reader of the `mcap` package with the mcap-ros2-support decoder (not our code)."""
    path, sent = fake_bag
    meta = metadata_yaml(path)
    topics_meta = {e["topic_metadata"]["name"]: e for e in meta["topics_with_message_count"]}
    with open(path / "fake_run_0.mcap", "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert len(summary.chunk_indexes) > 3
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        assert all(c.message_index_length > 0 for c in summary.chunk_indexes)
        for schema in summary.schemas.values():
            assert schema.encoding == "ros2msg"
        stats = summary.statistics.channel_message_counts
        for cid, channel in summary.channels.items():
            entry = topics_meta[channel.topic]
            tm = entry["topic_metadata"]
            assert channel.message_encoding == "cdr"
            assert summary.schemas[channel.schema_id].name == tm["type"]
            assert set(channel.metadata) == {"offered_qos_profiles", "topic_type_hash"}
            assert channel.metadata["topic_type_hash"] == tm["type_description_hash"]
            assert parse_qos_profiles(channel.metadata["offered_qos_profiles"]) == tm["offered_qos_profiles"]
            assert stats[cid] == entry["message_count"]
        decoded: dict[str, list] = {t: [] for t in sent}
        raw: dict[str, list] = {t: [] for t in sent}
        for _schema, channel, message, ros_msg in reader.iter_decoded_messages(log_time_order=False):
            decoded[channel.topic].append(ros_msg)
            raw[channel.topic].append(message.data)
        assert raw == sent  # bytes exactly as written, per topic in order
        assert decoded["/ftquad/odom"][-1].pose.pose.position.x == pytest.approx(0.3 * TICKS * 1e-3)
        assert decoded["/ftquad/rotor_thrust"][10].name == ["m1", "m2", "m3", "m4"]
        assert decoded["/ftquad/controller_status"][0].status[0].values[0].key == "mode"
        assert len(decoded["/ftquad/path"][0].poses) == 25
        records = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
    assert len(records) == 1
    assert yaml.safe_load(records[0].metadata["serialized_metadata"]) == meta


def test_loader_arrays_equal_what_was_written(fake_bag):
    path, sent = fake_bag
    bag = load_bag(path)
    assert not bag.truncated and bag.warnings == []
    assert {t: bag[t].count for t in bag} == {t: len(v) for t, v in sent.items()}
    k = np.arange(1, TICKS + 1)
    t = k * TICK_NS * 1e-9  # as tick_messages computes it
    odom = bag["/ftquad/odom"]
    assert np.array_equal(odom.log_time, k * TICK_NS)
    assert np.allclose(odom.time, t, rtol=0, atol=1e-12)
    assert np.array_equal(odom["position"], np.stack([0.3 * t, np.cos(t), np.full_like(t, -3.0)], axis=1))
    assert np.allclose(odom["euler"], np.stack([0 * t, 0 * t, 0.7 * t], axis=1), atol=1e-12)
    assert np.allclose(odom["velocity"], np.stack([0.3 * np.cos(0.7 * t), 0.3 * np.sin(0.7 * t), 0 * t], axis=1))
    assert np.array_equal(odom["body_rates"][:, 2], np.full(TICKS, 0.7))
    assert set(odom["header.frame_id"]) == {"odom_ned"} and set(odom["child_frame_id"]) == {"base_link_frd"}
    rotors = bag["/ftquad/rotor_thrust"]
    assert list(rotors["names"]) == ["m1", "m2", "m3", "m4"]
    assert np.array_equal(rotors["effort"], np.stack([11.0 + t, 0 * t, 11.0 - t, 22.0 + 0.5 * t], axis=1))
    assert np.array_equal(rotors["effort.m3"], 11.0 - t)
    wrench = bag["/ftquad/wrench_cmd"]
    assert np.array_equal(wrench["force"][:, 2], -44.0 - t)
    assert np.array_equal(wrench["torque"][:, 0], 0.01 * k)
    status = bag["/ftquad/controller_status"]
    assert np.array_equal(status["mode"], np.where(k >= 50, 2, 0)) and status["mode"].dtype == np.int64
    assert np.array_equal(status["speed"], 0.3 + 1e-3 * np.sin(k))  # repr floats parse back exactly
    assert status["saturated"].shape == (TICKS, 4) and not status["saturated"].any()
    assert status["holding"].dtype == bool and list(status["note"]) == [""] * TICKS
    assert status["message"][0] == "three-rotor law (M2 failed)"
    lam = np.linspace(0.0, 6.0, 25)
    assert np.array_equal(bag["/ftquad/path"]["points"][0], np.stack([lam, np.cos(lam), np.sin(lam) + 3], axis=1))
    clock = bag["/clock"]
    assert np.array_equal(clock["clock.nanosec"], (k * TICK_NS) % 10**9)


@pytest.mark.parametrize("type_name", ["nav_msgs/msg/Odometry", "sensor_msgs/msg/JointState",
                                       "diagnostic_msgs/msg/DiagnosticArray", "nav_msgs/msg/Path"])
def test_vectorized_decoding_equals_rclpy_for_varying_layouts(type_name):
    """Messages whose strings and sequences change length (several layouts in one topic)."""
    from ftquad_msgs_py.bag.loader import decode_diagnostic_arrays
    from ftquad_msgs_py.bag.message_definitions import message_definition

    rng = np.random.default_rng(3)
    cls = import_message_type(type_name)
    msgs = []
    for i in range(60):
        m = cls()
        m.header.stamp.sec, m.header.stamp.nanosec = i, 1000 * i
        m.header.frame_id = "f" * int(rng.integers(0, 9))
        if type_name.endswith("Odometry"):
            m.child_frame_id = "c" * int(rng.integers(0, 5))
            m.pose.pose.position.x = float(rng.normal())
            m.twist.covariance[7] = float(i)
        elif type_name.endswith("JointState"):
            n = int(rng.integers(0, 4))
            m.name = [f"j{j}" * (j + 1) for j in range(n)]
            m.position = list(rng.normal(size=n))
            m.effort = list(rng.normal(size=n))
        elif type_name.endswith("Path"):
            for j in range(int(rng.integers(0, 4))):
                p = import_message_type("geometry_msgs/msg/PoseStamped")()
                p.pose.position.y = float(i + j)
                m.poses.append(p)
        else:
            status = import_message_type("diagnostic_msgs/msg/DiagnosticStatus")()
            status.name = "s" * int(rng.integers(1, 4))
            kv = import_message_type("diagnostic_msgs/msg/KeyValue")
            status.values = [kv(key="x", value=repr(float(i))), kv(key="y", value="a" * int(rng.integers(0, 5)))]
            m.status = [status]
        msgs.append(m)
    from rclpy.serialization import serialize_message

    datas = [serialize_message(m) for m in msgs]
    if type_name.endswith("DiagnosticArray"):
        fields = decode_diagnostic_arrays(datas)
        assert np.array_equal(fields["x"], np.arange(60.0))
        assert list(fields["y"]) == [m.status[0].values[1].value for m in msgs]
        assert list(fields["name"]) == [m.status[0].name for m in msgs]
        return
    d = message_definition(type_name)
    fields = decode_cdr_messages(type_name, d.text, datas)
    back = [deserialize_message(b, cls) for b in datas]
    assert list(fields["header.frame_id"]) == [m.header.frame_id for m in back]
    assert np.array_equal(fields["header.stamp.nanosec"], [m.header.stamp.nanosec for m in back])
    if type_name.endswith("Odometry"):
        assert np.array_equal(fields["pose.pose.position.x"], [m.pose.pose.position.x for m in back])
        assert np.array_equal(np.stack(fields["twist.covariance"]), [m.twist.covariance for m in back])
        assert list(fields["child_frame_id"]) == [m.child_frame_id for m in back]
    elif type_name.endswith("JointState"):
        for got, m in zip(fields["effort"], back, strict=True):
            assert np.array_equal(np.asarray(got, dtype=float), np.asarray(m.effort))
        for got, m in zip(fields["name"], back, strict=True):
            assert list(got) == list(m.name)
    else:
        for got, m in zip(fields["poses.pose.position.y"], back, strict=True):
            assert np.array_equal(np.asarray(got, dtype=float), [p.pose.position.y for p in m.poses])


def test_split_by_size_writes_numbered_files_each_a_complete_mcap(tmp_path):
    path = tmp_path / "split"
    sent = write_fake_bag(path, ticks=400, chunk_size=8 * 1024, max_file_size=40 * 1024)
    meta = metadata_yaml(path)
    files = sorted(path.glob("*.mcap"), key=lambda p: int(p.stem.rsplit("_", 1)[1]))
    assert len(files) >= 3
    assert meta["relative_file_paths"] == [f"split_{i}.mcap" for i in range(len(files))]
    assert [f["path"] for f in meta["files"]] == meta["relative_file_paths"]
    total = 0
    for f, entry in zip(files, meta["files"], strict=True):
        with open(f, "rb") as fh:
            reader = make_reader(fh, decoder_factories=[DecoderFactory()])
            n = sum(1 for _ in reader.iter_decoded_messages())
        assert n == entry["message_count"]
        total += n
    assert total == meta["message_count"] == sum(len(v) for v in sent.values())
    bag = load_bag(path)
    assert np.array_equal(bag["/ftquad/odom"].log_time, np.arange(1, 401) * TICK_NS)


@pytest.mark.parametrize("options", [{"chunk_size": 16 * 1024}, {"chunk_size": 8 * 1024, "max_file_size": 40 * 1024},
                                     {"max_file_duration_ns": 100 * TICK_NS}])
def test_batches_write_the_bag_that_one_by_one_writes(tmp_path, options):
    # serialized once: rclpy leaves padding bytes unset, so two serializations may differ
    messages = [("/ftquad/path", serialized({"/ftquad/path": path_message()})["/ftquad/path"], 0)]
    for k in range(1, 251):
        messages += [(topic, data, k * TICK_NS) for topic, data in serialized(tick_messages(k)).items()]
    for way in ("one", "many"):
        # the same directory name: the file names are in the bag's metadata
        with BagWriter(tmp_path / way / "bag", **options) as bag:
            for name, (type_name, kind) in FAKE_TOPICS.items():
                bag.create_topic(name, type_name, [QOS[kind]])
            if way == "one":
                for message in messages:
                    bag.write(*message)
            else:
                for i in range(0, len(messages), 37):
                    bag.write_many(messages[i:i + 37])
    one, many = (sorted((tmp_path / d / "bag").glob("*.mcap")) for d in ("one", "many"))
    assert len(one) == (3 if len(options) > 1 or "max_file_duration_ns" in options else 1)
    assert [f.name for f in one] == [f.name for f in many]
    assert all(a.read_bytes() == b.read_bytes() for a, b in zip(one, many, strict=True))
    assert metadata_yaml(tmp_path / "one" / "bag")["files"] == metadata_yaml(tmp_path / "many" / "bag")["files"]


def test_a_batch_that_fails_says_how_many_it_wrote(tmp_path):
    with BagWriter(tmp_path / "bag") as bag:
        bag.create_topic("/a", "std_msgs/msg/String", [QOS["stream"]])
        data = serialized({"/ftquad/path": path_message()})["/ftquad/path"]
        with pytest.raises(BagWriterError, match="topic /b was not created") as failure:
            bag.write_many([("/a", data, 1), ("/a", data, 2), ("/b", data, 3), ("/a", data, 4)])
        assert failure.value.written == 2
        assert bag.message_count == 2


def test_split_by_duration(tmp_path):
    path = tmp_path / "by_time"
    write_fake_bag(path, ticks=250, max_file_duration_ns=100 * TICK_NS)
    meta = metadata_yaml(path)
    assert len(meta["files"]) == 3
    assert all(f["duration"]["nanoseconds"] < 100 * TICK_NS for f in meta["files"])


def test_truncated_mid_chunk_yields_every_message_before_the_cut(fake_bag, tmp_path):
    path, sent = fake_bag
    source = path / "fake_run_0.mcap"
    with open(source, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    cut_chunk = chunks[len(chunks) // 2]
    cut = cut_chunk.chunk_start_offset + cut_chunk.chunk_length // 2  # inside a chunk
    damaged = tmp_path / "cut"
    damaged.mkdir()
    (damaged / "cut_0.mcap").write_bytes(source.read_bytes()[:cut])
    bag = load_bag(damaged)
    assert bag.truncated and "no summary" in bag.warnings[0]
    # every message of the chunks before the cut (read with the mcap package), none after
    expected: dict[str, list[bytes]] = {t: [] for t in sent}
    with open(source, "rb") as f:
        channels = make_reader(f).get_summary().channels
        for index in chunks[: len(chunks) // 2]:
            f.seek(index.chunk_start_offset + 9)
            for record in breakup_chunk(Chunk.read(ReadDataStream(f))):
                if isinstance(record, Message):
                    expected[channels[record.channel_id].topic].append(record.data)
    reader = BagReader(damaged)
    got = reader.raw_by_topic()
    assert {t: got[t]["data"] for t in got} == {t: v for t, v in expected.items() if v}
    assert bag["/ftquad/odom"].count == len(expected["/ftquad/odom"]) > 0


def test_unfinished_writer_leaves_flushed_chunks_readable_and_metadata_counting_them(tmp_path):
    """What a SIGKILL leaves: the file as on disk while the writer is still open."""
    path = tmp_path / "open"
    bag = BagWriter(path, chunk_size=64 * 1024)
    bag.create_topic("/ftquad/odom", "nav_msgs/msg/Odometry", [QOS["stream"]])
    for k in range(1, 201):
        bag.write("/ftquad/odom", serialized(tick_messages(k))["/ftquad/odom"], k * TICK_NS)
    bag.flush()
    for k in range(201, 211):  # in the open chunk: lost on a kill
        bag.write("/ftquad/odom", serialized(tick_messages(k))["/ftquad/odom"], k * TICK_NS)
    snapshot = tmp_path / "snapshot"
    shutil.copytree(path, snapshot)
    bag.close()
    (snapshot / "open_0.mcap").rename(snapshot / "snapshot_0.mcap")
    meta = metadata_yaml(snapshot)
    loaded = load_bag(snapshot / "snapshot_0.mcap")
    assert loaded.truncated
    assert loaded["/ftquad/odom"].count == meta["message_count"] == 200
    assert np.array_equal(loaded["/ftquad/odom"].log_time, np.arange(1, 201) * TICK_NS)


def test_missing_and_corrupt_bags_give_clear_errors(tmp_path, fake_bag):
    with pytest.raises(BagError, match="no bag at .*nowhere"):
        load_bag(tmp_path / "nowhere")
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(BagError, match="not a bag"):
        load_bag(tmp_path / "empty_dir")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an mcap file at all" * 10)
    with pytest.raises(BagError, match="not an MCAP file"):
        load_bag(junk)
    (tmp_path / "zero.mcap").write_bytes(b"")
    with pytest.raises(BagError, match="not an MCAP file"):
        load_bag(tmp_path / "zero.mcap")
    path, _ = fake_bag
    lost = tmp_path / "lost"
    lost.mkdir()
    shutil.copy(path / "metadata.yaml", lost / "metadata.yaml")
    with pytest.raises(BagError, match="lists fake_run_0.mcap, which does not exist"):
        load_bag(lost)
    with pytest.raises(BagError, match="no topic /nope"):
        load_bag(path, topics=["/nope"])
    # garbage over the middle of a complete file: the summary still says what should be there
    data = bytearray((path / "fake_run_0.mcap").read_bytes())
    data[len(data) // 3: len(data) // 3 + 400] = b"\xff" * 400
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "bad_0.mcap").write_bytes(bytes(data))
    with pytest.raises(BagError, match="corrupt"):
        load_bag(bad)


def test_writer_rejects_bad_options_and_existing_output(tmp_path):
    BagWriter(tmp_path / "b").close()
    with pytest.raises(BagWriterError, match="already exists"):
        BagWriter(tmp_path / "b")
    BagWriter(tmp_path / "b", overwrite=True).close()
    with pytest.raises(BagWriterError, match="compression"):
        BagWriter(tmp_path / "c", compression="gzip")
    with pytest.raises(BagWriterError, match="no_msgs"):
        with BagWriter(tmp_path / "d") as bag:
            bag.create_topic("/x", "no_msgs/msg/X")
    with pytest.raises(BagWriterError, match="not created"):
        with BagWriter(tmp_path / "e") as bag:
            bag.write("/x", b"\x00\x01\x00\x00", 0)


@pytest.mark.ros
def test_player_cli_reports_a_missing_bag_without_traceback(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "ftquad_msgs_py.bag.player_node", "--ros-args", "-p", f"bag:={tmp_path}/none"],
        capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "error: no bag at" in proc.stderr and "Traceback" not in proc.stderr
