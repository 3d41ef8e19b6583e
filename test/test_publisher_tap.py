"""The recorder's publisher tap: an in-process run's bag is the one its DDS subscriptions record.

The reference is the recorder's other path (DDS subscriptions, rclpy's raw take, receive times
mapped to the newest /clock), run on the same lockstep scenario, which is deterministic: every
tapped topic must hold the same bytes at the same log times.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
import yaml
from ftquad_control.scenario import CONFIG_DIR
from ftquad_control.tools.scenario_runner import run_scenario
from ftquad_msgs_py.bag.publisher_tap import PublisherTap, clock_ns
from ftquad_msgs_py.topics import TOPICS
from mcap.reader import make_reader

pytestmark = pytest.mark.skipif(importlib.util.find_spec("ftquad_msgs_py.bag.recorder_node") is None,
                                reason="no MCAP recorder")


def _messages(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    for path in sorted(bag.glob("*.mcap")):
        with open(path, "rb") as f:
            for _, channel, message in make_reader(f, validate_crcs=True).iter_messages(log_time_order=False):
                out.setdefault(channel.topic, []).append((message.log_time, message.data))
    return out


def test_a_tapped_in_process_bag_equals_the_dds_recorded_bag(tmp_path, monkeypatch):
    from ftquad_msgs_py.bag.recorder_node import BagRecorder

    overrides = {"sim.duration": 0.4, "fault.time": 0.2}
    tapped_run = run_scenario(str(CONFIG_DIR / "diagnosed_fault.yaml"), overrides, in_process=True,
                              record=str(tmp_path / "tapped"))
    monkeypatch.setattr(BagRecorder, "tap", lambda self, nodes, topics: [])
    dds_run = run_scenario(str(CONFIG_DIR / "diagnosed_fault.yaml"), overrides, in_process=True,
                           record=str(tmp_path / "dds"))
    assert tapped_run.ok and dds_run.ok, (tapped_run.problems, dds_run.problems)
    tapped, dds = _messages(tmp_path / "tapped"), _messages(tmp_path / "dds")
    # every topic but the paced plant's held commands, never sent in lockstep
    assert sorted(tapped) == sorted(dds) == sorted(spec.name for spec in TOPICS.values() if spec.key != "held_command")
    streams = [spec.name for spec in TOPICS.values() if spec.qos_kind in ("stream", "clock")]
    for name in streams:
        assert len(tapped[name]) >= 201, name  # every tick of 0.4 s
        assert tapped[name] == dds[name], name
    # The latched topics still come through DDS, the nodes' first samples included (the plant's
    # "waiting" status is replaced when the run starts); sim status carries wall-clock figures.
    for spec in TOPICS.values():
        if spec.qos_kind == "latched":
            assert [t for t, _ in tapped[spec.name]] == [t for t, _ in dds[spec.name]], spec.name
    assert len(tapped["/ftquad/sim_status"]) == 3
    # and the bags describe their topics alike: types, hashes, the QoS the graph says is offered
    # (what rosbag2 records), message counts
    def topics(bag: Path) -> dict:
        meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        return {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    assert topics(tmp_path / "tapped") == topics(tmp_path / "dds")


class _Publisher:
    """What the tap needs of an rclpy publisher."""

    def __init__(self, topic_name: str):
        self.topic_name = topic_name
        self.sent: list = []

    def publish(self, msg) -> None:
        self.sent.append(msg)


class _Node:
    def __init__(self, *publishers):
        self.publishers = list(publishers)

    def count_publishers(self, topic: str) -> int:
        return sum(p.topic_name == topic for p in self.publishers) + (topic == "/b")


def _clock_bytes(ns: int) -> bytes:
    sec, nanosec = divmod(ns, 1_000_000_000)
    return b"\x00\x01\x00\x00" + sec.to_bytes(4, "little") + nanosec.to_bytes(4, "little")


def test_the_tap_logs_in_sim_time_and_gives_the_publishers_back():
    from rosgraph_msgs.msg import Clock

    clock, a, b, other = _Publisher("/clock"), _Publisher("/a"), _Publisher("/b"), _Publisher("/c")
    node = _Node(clock, a, b, other)
    tap = PublisherTap(sim_time=True)
    assert tap.install([node], ["/clock", "/a", "/b"]) == ["/clock", "/a", "/b"]
    a.publish(b"before")
    clock.publish(_clock_bytes(2_000_000))
    a.publish(b"x")
    b.publish(b"y")
    message = Clock()
    message.clock.sec, message.clock.nanosec = 1, 500
    clock.publish(message)  # a message object is serialized
    a.publish(b"z")
    other.publish(b"not tapped")
    samples, marks = tap.take()
    assert samples == [("/a", b"before", 0), ("/clock", _clock_bytes(2_000_000), 2_000_000), ("/a", b"x", 2_000_000),
                       ("/b", b"y", 2_000_000), ("/clock", samples[4][1], 1_000_000_500), ("/a", b"z", 1_000_000_500)]
    assert clock_ns(samples[4][1]) == 1_000_000_500
    assert [m[1] for m in marks] == [2_000_000, 1_000_000_500] and marks[0][0] <= marks[1][0]
    # every publish still went out
    assert a.sent == [b"before", b"x", b"z"] and b.sent == [b"y"] and len(clock.sent) == 2
    assert tap.take() == ([], [])
    assert tap.foreign_publishers(node, "/a") == 0 and tap.foreign_publishers(node, "/b") == 1
    assert PublisherTap.tapped(a) and not PublisherTap.tapped(other)
    # a second tap does not wrap a tapped publisher again (its samples would be taken twice)
    assert PublisherTap(sim_time=True).install([node], ["/a", "/c"]) == ["/c"]
    tap.uninstall()
    a.publish(b"after")
    assert a.sent[-1] == b"after" and tap.take() == ([], []) and tap.topics == []
    assert not PublisherTap.tapped(a)
