"""Foreign bags: valid files that are not ftquad or not ROS 2 CDR, fed to the raw reader
(``BagReader``), the loader (``load_bag``) and ``ftquad_analyze`` (as a subprocess; the cases whose
stderr logging cannot differ, in-process through ``main``, to keep the file quick).

Each must give a clear error (a ``BagError``, or for the CLI one stderr line naming the bag and
what is wrong, exit status 2, no traceback) or load what it can and say what it left out:

- other formats are refused, naming the bag and the converter: a rosbag2 sqlite3 bag
  (``ros2 bag convert`` to MCAP), a ROS 1 bag (``rosbags-convert``), as a file or in a folder;
- JSON channels of an MCAP file (a Foxglove recording): the decision, from what the loader did
  already for topics it cannot decode and what a user asking for "the bag" expects, is to load
  the CDR topics and keep each non-CDR topic with its times and no fields, ``Bag.warnings`` naming
  it and its encoding (the reader's warning, once). Asking for such a topic by name
  (``topics=[...]``) raises ``BagError``: the caller wants its fields and cannot have them.
  ``BagReader`` reads their raw bytes (``BagTopic.message_encoding`` says what they are);
- a ros2msg schema that does not describe the messages (another definition, an empty or garbage
  text, a type containing itself, lengths that do not fit, no schema at all): the topic is kept
  without fields and a warning says why; never a hang or a traceback;
- an MCAP file without channels or messages, and a rosbag2 bag without messages: an empty bag,
  the same from the reader and the loader, with a warning that it holds no messages;
- ``ftquad_analyze`` on a valid ROS 2 bag that is not an ftquad run: one line naming the ftquad
  topics it lacks; on a ``/ftquad/controller_status`` of another type, JSON-encoded or undecodable:
  one line saying so; a position topic without header stamps is passed over.
"""

from __future__ import annotations

import json
import os
import re
import signal
import sqlite3
import struct
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from _bag_support import stamp
from ftquad_control.tools.analyze_cli import analyze_bag, main
from ftquad_msgs_py.bag.loader import BagError, load_bag
from ftquad_msgs_py.bag.message_definitions import full_message_definition
from ftquad_msgs_py.bag.reader import BagReader
from ftquad_msgs_py.bag.writer import BagWriter
from geometry_msgs.msg import Pose
from mcap.writer import Writer
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from test_bag_analyze import write_run

ROS1_HEAD = b"#ROSBAG V2.0\nE\x00\x00\x00"  # the version line, then a bag header record's length
JSON_SCHEMA = json.dumps({"type": "object", "properties": {"message": {"type": "string"}}}).encode()


def cdr_string(text: str) -> bytes:
    return serialize_message(String(data=text))


def clock(ns: int) -> bytes:
    return serialize_message(Clock(clock=stamp(ns)))


def write_mcap(path: Path, channels: list[tuple], attachments: tuple = ()) -> Path:
    """An MCAP file written with the mcap package. ``channels``: (topic, message encoding,
    schema name, schema encoding, schema bytes, [(log time ns, bytes)]); no schema name: schemaless."""
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start(profile="ros2", library="test_bag_foreign")
        for name, media_type, data in attachments:
            writer.add_attachment(0, 0, name, media_type, data)
        for topic, encoding, schema_name, schema_encoding, schema_data, messages in channels:
            schema_id = writer.register_schema(schema_name, schema_encoding, schema_data) if schema_name else 0
            channel_id = writer.register_channel(topic, encoding, schema_id)
            for seq, (ns, data) in enumerate(messages):
                writer.add_message(channel_id, ns, data, ns, sequence=seq)
        writer.finish()
    return path


def ros2msg(type_name: str) -> tuple[str, str, bytes]:
    encoding, text = full_message_definition(type_name)
    return type_name, encoding, text.encode()


def sqlite_bag(folder: Path, metadata: bool = True) -> Path:
    """A rosbag2 sqlite3 bag (the tables rosbag2_storage_sqlite3 creates, one topic, no message)."""
    folder.mkdir()
    db = sqlite3.connect(folder / "x_0.db3")
    db.executescript(
        "CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL);"
        "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL,"
        " serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);"
        "CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, timestamp INTEGER NOT NULL,"
        " data BLOB NOT NULL);"
        "INSERT INTO topics VALUES (1, '/chatter', 'std_msgs/msg/String', 'cdr', '');")
    db.commit()
    db.close()
    if metadata:
        (folder / "metadata.yaml").write_text(
            "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: sqlite3\n"
            "  relative_file_paths:\n    - x_0.db3\n  duration:\n    nanoseconds: 0\n"
            "  starting_time:\n    nanoseconds_since_epoch: 0\n  message_count: 0\n"
            "  topics_with_message_count: []\n  compression_format: \"\"\n  compression_mode: \"\"\n")
    return folder


def json_bag(path: Path) -> Path:
    """A Foxglove-style recording: JSON channels (one with a jsonschema, one schemaless) and a CDR /clock."""
    logs = [(k * 10**6, json.dumps({"message": f"log {k}"}).encode()) for k in range(3)]
    return write_mcap(path, [
        ("/foxglove/log", "json", "foxglove.Log", "jsonschema", JSON_SCHEMA, logs),
        ("/raw_json", "json", None, None, None, [(5, b'{"x": 1}')]),
        ("/clock", "cdr", *ros2msg("rosgraph_msgs/msg/Clock"), [(k * 10**6, clock(k * 10**6)) for k in range(4)]),
    ])


@contextmanager
def deadline(seconds: int):
    """Fail (instead of hanging the suite) if the block takes longer than ``seconds``."""
    def expired(*_):
        raise AssertionError(f"took more than {seconds} s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def test_sqlite3_bags_are_refused_naming_the_bag_and_the_conversion(tmp_path):
    with_meta = sqlite_bag(tmp_path / "sq")
    without_meta = sqlite_bag(tmp_path / "sq_nometa", metadata=False)
    for given, named in ((with_meta, with_meta), (with_meta / "metadata.yaml", with_meta),
                         (without_meta, without_meta), (with_meta / "x_0.db3", with_meta / "x_0.db3")):
        for read in (BagReader, load_bag):
            with pytest.raises(BagError) as err:
                read(given)
            text = str(err.value)
            assert text.startswith(str(named)), text
            assert "sqlite3 storage is not supported" in text and "ros2 bag convert" in text, text


def test_ros1_bags_are_refused_as_a_file_and_in_a_folder(tmp_path):
    (tmp_path / "old.bag").write_bytes(ROS1_HEAD + b"\x00" * 64)
    (tmp_path / "dir").mkdir()
    (tmp_path / "dir" / "run.bag").write_bytes(ROS1_HEAD)
    (tmp_path / "renamed").mkdir()
    (tmp_path / "renamed" / "renamed_0.mcap").write_bytes(ROS1_HEAD)
    cases = {tmp_path / "old.bag": f"{tmp_path / 'old.bag'} is a ROS 1 bag",
             tmp_path / "dir": f"{tmp_path / 'dir'} is not an MCAP bag: run.bag is a ROS 1 bag",
             tmp_path / "renamed": f"{tmp_path / 'renamed' / 'renamed_0.mcap'} is a ROS 1 bag"}
    for given, start in cases.items():
        for read in (BagReader, load_bag):
            with pytest.raises(BagError) as err:
                read(given)
            assert str(err.value).startswith(start), str(err.value)
            assert "not supported" in str(err.value) and "rosbags-convert" in str(err.value)


def test_json_topics_are_read_raw_loaded_without_fields_and_refused_by_name(tmp_path):
    """The decision for non-CDR channels: ``load_bag`` without a topic filter does not refuse the
    bag (its CDR topics are what the user came for, and the loader already kept topics it could
    not decode, with their times and a warning); each JSON topic is kept with its times and no
    fields, and the reader's one warning naming it and its encoding is in ``Bag.warnings``.
    Asked for by name, a JSON topic is a ``BagError``: an empty topic would look like a loaded one."""
    path = json_bag(tmp_path / "foxglove.mcap")
    reader = BagReader(path)
    assert reader.path == path  # the file given, not its folder
    assert {t.name: t.message_encoding for t in reader.topics.values()} == {
        "/foxglove/log": "json", "/raw_json": "json", "/clock": "cdr"}
    raw = reader.raw_by_topic()
    assert [json.loads(d)["message"] for d in raw["/foxglove/log"]["data"]] == ["log 0", "log 1", "log 2"]
    assert len(reader.warnings) == 1
    warning = reader.warnings[0]
    assert str(path) in warning and "not in ROS 2 CDR" in warning
    assert "/foxglove/log (message encoding 'json', schema 'foxglove.Log' jsonschema)" in warning
    assert "/raw_json (message encoding 'json', schema 'none' none)" in warning and "/clock" not in warning

    bag = load_bag(path)
    assert bag.warnings == reader.warnings  # said once, by the reader
    assert np.allclose(bag["/clock"]["time"], np.arange(4) * 1e-3)
    log = bag["/foxglove/log"]
    assert log.count == 3 and len(log) == 0 and list(log.log_time) == [0, 10**6, 2 * 10**6]
    assert bag["/raw_json"].count == 1 and len(bag["/raw_json"]) == 0
    assert list(load_bag(path, topics=["/clock"])) == ["/clock"]
    for asked in (["/foxglove/log"], ["/clock", "/raw_json"]):
        with pytest.raises(BagError, match=rf"bag {re.escape(str(path))}: {asked[-1]} has message encoding "
                                           r"'json', not ROS 2 CDR, so it cannot be loaded"):
            load_bag(path, topics=asked)


GOOD = ("/chatter", "cdr", *ros2msg("std_msgs/msg/String"), [(1, cdr_string("hello"))])
HELLO = cdr_string("hello")  # 14 bytes: encapsulation, length, "hello\0"


@pytest.mark.parametrize("channel, reason", [
    (("/s", "cdr", "std_msgs/msg/String", "ros2msg", b"float64 x\nfloat64 y\nfloat64 z\n", [(1, HELLO)]),
     r"message of 14 bytes is shorter than its layout \(28\)"),
    (("/n", "cdr", "nope_msgs/msg/Nope", "ros2msg", b"", [(1, HELLO)]),
     r"the schema stored in the bag has no fields, but the message has 14 bytes"),
    (("/j", "cdr", "junk_msgs/msg/Junk", "ros2msg", b"\x00\xff garbage !!! {{", [(1, HELLO)]),
     r"cannot parse definition line"),
    (("/r", "cdr", "a_msgs/msg/A", "ros2msg", b"A child\n", [(1, HELLO)]),
     r"a_msgs/A -> a_msgs/A: a type cannot contain itself"),
    (("/q", "cdr", "a_msgs/msg/A", "ros2msg", b"B[] items\n" + b"=" * 80 + b"\nMSG: a_msgs/B\nuint8 x\n",
      [(1, b"\x00\x01\x00\x00" + struct.pack("<I", 2**32 - 1) + b"\x00" * 8)]),
     r"items: 4294967295 elements cannot fit in a message of 16 bytes"),
    (("/f", "cdr", "a_msgs/msg/A", "ros2msg", b"B[2000000000] items\n" + b"=" * 80 + b"\nMSG: a_msgs/B\nuint8 x\n",
      [(1, HELLO)]),
     r"items: 2000000000 elements cannot fit in a message of 14 bytes"),
    (("/d", "cdr", "diagnostic_msgs/msg/DiagnosticArray", "ros2msg", b"",
      [(1, b"\x00\x01\x00\x00" + b"\x00" * 8 + struct.pack("<I", 2**31) + b"\x00" * 40)]),
     r"a string runs past the end of its message"),
    (("/x", "cdr", None, None, None, [(1, HELLO)]), r"the bag stores no schema for it"),
    (("/i", "cdr", "std_msgs/msg/String", "ros2idl", b"module std_msgs { };", [(1, HELLO)]),
     r"schema encoding 'ros2idl' is not supported \(ros2msg only\)"),
], ids=["other definition", "unknown type, empty schema",
        "garbage schema", "type containing itself", "sequence longer than the message",
        "fixed array longer than the message", "DiagnosticArray string past the end", "no schema",
        "idl schema"])
def test_schemas_that_do_not_describe_the_messages_leave_the_topic_undecoded_with_the_reason(
        tmp_path, channel, reason):
    path = write_mcap(tmp_path / "odd.mcap", [GOOD, channel])
    with deadline(10):  # before: the two length cases and the DiagnosticArray one never returned
        bag = load_bag(path)
    assert bag["/chatter"]["data"].tolist() == ["hello"]
    topic = bag[channel[0]]
    assert topic.count == 1 and len(topic) == 0
    assert len(bag.warnings) == 1
    assert re.match(rf"{channel[0]} \({re.escape(channel[2] or 'no type')}\): not decoded: .*{reason}",
                    bag.warnings[0]), bag.warnings[0]


def test_bags_without_messages_load_empty_with_the_same_warning(tmp_path):
    empty = write_mcap(tmp_path / "empty.mcap", [])
    silent = write_mcap(tmp_path / "silent.mcap", [GOOD[:5] + ([],)])
    with BagWriter(tmp_path / "nothing"):
        pass
    cases = {empty: "and no topics", silent: "topics: /chatter", tmp_path / "nothing": "and no topics"}
    for path, what in cases.items():
        reader = BagReader(path)
        bag = load_bag(path)
        assert reader.message_count == 0 and bag.messages == 0
        assert reader.warnings == bag.warnings == [f"bag {path} holds no messages ({what})"]
        assert list(bag) == list(reader.topics) == (["/chatter"] if path == silent else [])
        assert all(bag[t].count == 0 for t in bag)


def copy_to_mcap(bag: Path, path: Path, extra: list[tuple]) -> Path:
    """The topics and attachments of ``bag`` in one MCAP file written by the mcap package, plus ``extra`` channels."""
    reader = BagReader(bag)
    raw = reader.raw_by_topic()
    channels = [(name, "cdr", t.type, t.schema_encoding, t.schema_text.encode(),
                 list(zip(raw[name]["log_time"], raw[name]["data"], strict=True)))
                for name, t in reader.topics.items()]
    attachments = [(a.name, a.media_type, a.data) for a in reader.attachments()]
    return write_mcap(path, channels + extra, attachments)


def same_metrics(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(
        a[k] == b[k] or (isinstance(a[k], float) and np.isnan(a[k]) and np.isnan(b[k])) for k in a)


def test_an_ftquad_run_with_a_foreign_topic_is_analysed_and_notes_it(tmp_path):
    """An ftquad run copied into one MCAP file, with a Foxglove JSON topic added."""
    run = tmp_path / "run"
    write_run(run)
    path = copy_to_mcap(run, tmp_path / "mixed.mcap", [
        ("/foxglove/log", "json", "foxglove.Log", "jsonschema", JSON_SCHEMA, [(0, b'{"message": "hi"}')])])
    analysis, reference = analyze_bag(path), analyze_bag(run)
    assert analysis.metrics.pop("bag_messages") == reference.metrics.pop("bag_messages") + 1
    assert same_metrics(analysis.metrics, reference.metrics)
    assert analysis.sources == reference.sources and analysis.sources["scenario"] == "bag attachment paper.yaml"
    foreign = [n for n in analysis.notes if "/foxglove/log (message encoding 'json'" in n]
    assert len(foreign) == 1 and foreign[0].startswith(f"bag {path}:")
    assert analysis.figure_data.title == reference.figure_data.title
    # a first position topic that is a Pose (no header) is passed over for the next one
    pose_odom = copy_to_mcap(run, tmp_path / "pose_odom.mcap", [
        ("/ftquad/ground_truth/odom", "cdr", *ros2msg("geometry_msgs/msg/Pose"), [(0, serialize_message(Pose()))])])
    analysis = analyze_bag(pose_odom)
    assert analysis.sources["position"] == "/ftquad/odom"
    assert np.array_equal(analysis.figure_data.position, reference.figure_data.position)


def test_analyze_cli_fails_in_one_line_on_foreign_bags(tmp_path, capsys):
    chatter = tmp_path / "chatter"
    with BagWriter(chatter) as bag:
        bag.create_topic("/chatter", "std_msgs/msg/String")
        for k in range(5):
            bag.write("/chatter", cdr_string(f"hello {k}"), k)
    wrong_status = tmp_path / "wrong_status"
    with BagWriter(wrong_status) as bag:
        bag.create_topic("/ftquad/controller_status", "std_msgs/msg/String")
        bag.write("/ftquad/controller_status", cdr_string("mode=2"), 1)
    json_status = write_mcap(tmp_path / "json_status.mcap", [(
        "/ftquad/controller_status", "json", "diagnostic_msgs/msg/DiagnosticArray", "jsonschema", JSON_SCHEMA,
        [(1, b'{"status": []}')])])
    bad_status = write_mcap(tmp_path / "bad_status.mcap", [(
        "/ftquad/controller_status", "cdr", *ros2msg("diagnostic_msgs/msg/DiagnosticArray"), [(1, HELLO)])])
    (tmp_path / "old.bag").write_bytes(ROS1_HEAD)
    (tmp_path / "ros1").mkdir()
    (tmp_path / "ros1" / "run.bag").write_bytes(ROS1_HEAD)
    sq, foxglove, empty = sqlite_bag(tmp_path / "sq"), json_bag(tmp_path / "foxglove.mcap"), write_mcap(
        tmp_path / "empty.mcap", [])
    missing_all = ("ftquad topics missing: /ftquad/controller_status; /ftquad/ground_truth/odom or "
                   "/ftquad/true_state or /ftquad/odom or /ftquad/state; /ftquad/rotor_thrust or /ftquad/rotor_cmd; "
                   "/ftquad/fault_status; /ftquad/sim_status; /ftquad/path")
    not_ftquad = "has no /ftquad/controller_status messages, so it is not a recording of an ftquad run"
    cases = {  # bag -> the line on stderr starts with "error: " and this
        sq: f"{sq} is a rosbag2 sqlite3 bag: sqlite3 storage is not supported (MCAP only); convert it to MCAP "
            "with `ros2 bag convert`",
        tmp_path / "old.bag": f"{tmp_path / 'old.bag'} is a ROS 1 bag, not supported (ROS 2 MCAP only); convert it "
                              "with rosbags-convert",
        tmp_path / "ros1": f"{tmp_path / 'ros1'} is not an MCAP bag: run.bag is a ROS 1 bag",
        foxglove: f"bag {foxglove} {not_ftquad}; {missing_all} (topics in the bag: /foxglove/log (foxglove.Log), "
                  "/raw_json (no type), /clock (rosgraph_msgs/msg/Clock))",
        empty: f"bag {empty} {not_ftquad}; {missing_all} (topics in the bag: none)",
        chatter: f"bag {chatter} {not_ftquad}; {missing_all} (topics in the bag: /chatter (std_msgs/msg/String))",
        wrong_status: f"bag {wrong_status}: /ftquad/controller_status has type std_msgs/msg/String, not "
                      "diagnostic_msgs/msg/DiagnosticArray",
        json_status: f"bag {json_status}: /ftquad/controller_status cannot be read (bag {json_status}: 1 topic(s) "
                     "not in ROS 2 CDR",
        bad_status: f"bag {bad_status}: /ftquad/controller_status cannot be read (/ftquad/controller_status "
                    "(diagnostic_msgs/msg/DiagnosticArray): not decoded: ",
    }
    env = dict(os.environ, ROS_LOG_DIR=str(Path(os.environ.get("ROS_LOG_DIR", "runs/ros_logs")).resolve()))
    # as a subprocess (stderr as a user sees it, logging included); the rest in-process, to keep this quick
    subprocesses = [sq, tmp_path / "old.bag", foxglove, chatter]
    procs = {bag: subprocess.Popen([sys.executable, "-m", "ftquad_control.tools.analyze_cli", str(bag), "--no-figures"],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
             for bag in subprocesses}
    results = {bag: (*proc.communicate(timeout=60), proc.returncode) for bag, proc in procs.items()}
    for bag in cases:
        if bag not in results:
            code = main([str(bag), "--no-figures"])
            results[bag] = (*capsys.readouterr(), code)
    for bag, expected in cases.items():
        out, err, code = results[bag]
        assert code == 2 and out == "", (bag, code, out, err)
        assert "Traceback" not in err and err.count("\n") == 1, err
        assert err.startswith(f"error: {expected}"), err
