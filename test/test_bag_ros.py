"""Recorder and player nodes in one process (in-process executor): record a fake run at sim time,
replay it into a subscriber, compare."""

from __future__ import annotations

import time

import numpy as np
import pytest
import yaml
from _bag_support import FAKE_TOPICS, TICK_NS, FakeRun, deserialized, ros_context, spin_until, tick_messages
from ftquad_msgs_py.bag.loader import load_bag
from ftquad_msgs_py.bag.player_node import BagPlayer, PlayerConfig
from ftquad_msgs_py.bag.recorder_node import BagRecorder, RecorderConfig, import_message_type
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile

pytestmark = pytest.mark.ros

TICKS = 150
DATA_TOPICS = [t for t in FAKE_TOPICS if t not in ("/clock", "/ftquad/path")]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Record a fake run: path latched before the recorder starts, then TICKS lockstep ticks."""
    out = tmp_path_factory.mktemp("rec") / "run"
    with ros_context() as ctx:
        pub = Node("fake_run", context=ctx)
        run = FakeRun(pub)
        run.publish_path()  # latched: must reach a recorder that starts later
        recorder = BagRecorder(RecorderConfig(output=str(out), discovery_period=0.05, chunk_size=8192), context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(pub)
        executor.add_node(recorder)
        assert spin_until(executor, lambda: set(recorder.recorded_topics) == set(FAKE_TOPICS)
                          and recorder.received_by_topic.get("/ftquad/path") == 1)
        for k in range(1, TICKS + 1):
            run.publish("/clock", tick_messages(k)["/clock"])
            assert spin_until(executor, lambda k=k: recorder.get_clock().now().nanoseconds == k * TICK_NS, 5, 0.0)
            run.publish_tick(k, include_clock=False)
            assert spin_until(executor, lambda k=k: all(recorder.received_by_topic.get(t, 0) == k
                                                        for t in DATA_TOPICS + ["/clock"]), 5, 0.0)
        recorder.destroy_node()  # finalizes the bag
        pub.destroy_node()
    return out, run.sent


def test_recorded_counts_bytes_and_sim_log_times(recorded):
    out, sent = recorded
    bag = load_bag(out)
    assert not bag.truncated
    assert {t: bag[t].count for t in bag} == {t: len(v) for t, v in sent.items()}
    meta = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert {e["topic_metadata"]["name"]: e["message_count"] for e in meta["topics_with_message_count"]} == \
        {t: len(v) for t, v in sent.items()}
    from ftquad_msgs_py.bag.reader import BagReader

    raw = BagReader(out).raw_by_topic()
    for topic, messages in sent.items():
        assert deserialized(topic, raw[topic]["data"]) == messages
    for topic in DATA_TOPICS:
        data = bag[topic]
        # log time = receive time on the sim clock = the tick's stamp (lockstep)
        assert np.array_equal(data.log_time, np.arange(1, TICKS + 1) * TICK_NS)
        assert np.allclose(data.time, data.log_time * 1e-9, rtol=0, atol=1e-12)
    # QoS as offered (DDS discovery does not carry the history depth): everything transient local
    qos = {e["topic_metadata"]["name"]: e["topic_metadata"]["offered_qos_profiles"][0]
           for e in meta["topics_with_message_count"]}
    assert qos["/ftquad/path"]["durability"] == "transient_local"
    assert qos["/ftquad/odom"]["durability"] == "transient_local" and qos["/ftquad/odom"]["reliability"] == "reliable"


def test_recorder_clock_follows_the_recorded_clock_and_listeners_get_what_is_written(tmp_path):
    """In sim time the recorder sets its node's clock from the /clock samples it records, instead
    of rclpy's own typed /clock subscription (a wake-up of its process per tick): the graph shows
    /clock read by the queues node only. A listener (``listen``) gets every sample of its topic,
    the bytes that are written, in order."""
    ticks = 20
    out = tmp_path / "run"
    with ros_context() as ctx:
        pub = Node("fake_run", context=ctx)
        run = FakeRun(pub)
        recorder = BagRecorder(RecorderConfig(output=str(out), discovery_period=0.05), context=ctx)
        heard: list[bytes] = []
        recorder.listen("/ftquad/odom", heard.append)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(pub)
        executor.add_node(recorder)
        assert spin_until(executor, lambda: set(recorder.recorded_topics) == set(FAKE_TOPICS))
        assert recorder.get_parameter("use_sim_time").value is True
        readers = sorted(i.node_name for i in pub.get_subscriptions_info_by_topic("/clock"))
        assert readers == ["bag_recorder_queues"]
        for k in range(1, ticks + 1):
            run.publish_tick(k)
            assert spin_until(executor, lambda k=k: recorder.received_by_topic.get("/ftquad/odom", 0) == k, 5, 0.0)
            recorder.drain()
            assert recorder.get_clock().now().nanoseconds == k * TICK_NS
        recorder.destroy_node()
        pub.destroy_node()
    from ftquad_msgs_py.bag.reader import BagReader

    assert heard == list(BagReader(out).raw_by_topic()["/ftquad/odom"]["data"])
    assert len(heard) == ticks


class Sink:
    """Subscribes to the fake run's topics, raw, with arrival times."""

    def __init__(self, node: Node, topics) -> None:
        self.data = {t: [] for t in topics}
        self.when = {t: [] for t in topics}
        for t in topics:
            type_name, kind = FAKE_TOPICS[t]
            qos = QoSProfile(depth=1000, durability=DurabilityPolicy.TRANSIENT_LOCAL if kind == "latched"
                             else DurabilityPolicy.VOLATILE)
            node.create_subscription(import_message_type(type_name), t, lambda d, t=t: self._on(t, d), qos, raw=True)

    def _on(self, topic: str, data: bytes) -> None:
        self.data[topic].append(data)
        self.when[topic].append(time.monotonic())


def play(bag, listen, **config):
    """Play ``bag`` with ``config`` into a sink subscribed to ``listen``."""
    with ros_context() as ctx:
        node = Node("sink", context=ctx)
        sink = Sink(node, listen)
        player = BagPlayer(PlayerConfig(bag=str(bag), delay=0.2, **config), context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        executor.add_node(player)
        player.start()
        assert spin_until(executor, player.finished.is_set, 20)
        spin_until(executor, lambda: False, 0.2)  # let the last messages arrive
        assert player.error is None
        published = player.published
        player.destroy_node()
        node.destroy_node()
    return sink, published


def stored(bag) -> dict[str, list[bytes]]:
    from ftquad_msgs_py.bag.reader import BagReader

    raw = BagReader(bag).raw_by_topic()
    return {t: raw[t]["data"] for t in raw}


def test_replay_republishes_every_message_with_clock_from_the_bag(recorded):
    out, sent = recorded
    sink, published = play(out, list(FAKE_TOPICS), rate=2.0)
    assert published == sum(len(v) for v in sent.values())
    assert sink.data == stored(out)  # every topic (/clock from the bag): the stored bytes, in order


def test_replay_keeps_original_timing_scaled_by_rate(recorded):
    out, _ = recorded
    span = (TICKS - 1) * TICK_NS * 1e-9  # sim time between the first and last odometry
    sink, _ = play(out, ["/ftquad/odom"], rate=0.5, topics=("/ftquad/odom",), clock=False)
    when = np.array(sink.when["/ftquad/odom"])
    assert len(when) == TICKS
    # 0.3 s at rate 0.5 (0.15 s of sim time). The player schedules on absolute wall times, so
    # delays do not add up; a loaded machine can still deliver the first message late.
    assert 0.75 * span / 0.5 <= when[-1] - when[0] <= span / 0.5 + 0.4
    assert np.all(np.diff(when) >= 0)


def test_replay_start_offset_topic_filter_and_loop(recorded):
    out, sent = recorded
    # start 100 ms into the bag (which starts with the path at t = 0): ticks 100..TICKS
    sink, _ = play(out, ["/ftquad/odom", "/ftquad/wrench_cmd"], rate=2.0, start_offset=0.1,
                   topics=("/ftquad/odom",))
    assert sink.data["/ftquad/wrench_cmd"] == []  # filtered out
    assert sink.data["/ftquad/odom"] == stored(out)["/ftquad/odom"][99:]
    # loop: the bag plays again from the start (wait until every message arrived twice)
    from collections import Counter

    expected = Counter(stored(out)["/ftquad/rotor_thrust"])
    with ros_context() as ctx:
        node = Node("sink", context=ctx)
        sink = Sink(node, ["/ftquad/rotor_thrust"])
        player = BagPlayer(PlayerConfig(bag=str(out), rate=3.0, delay=0.2, loop=True,
                                        topics=("/ftquad/rotor_thrust",), clock=False), context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        executor.add_node(player)
        player.start()

        def twice() -> bool:
            got = Counter(sink.data["/ftquad/rotor_thrust"])
            return all(got[m] >= 2 for m in expected)

        assert spin_until(executor, twice, 20)
        player.stop()
        assert not player.error and player.published >= 2 * TICKS
        assert set(sink.data["/ftquad/rotor_thrust"]) == set(expected)
        player.destroy_node()
        node.destroy_node()


def test_replay_synthesizes_clock_for_a_bag_without_one(recorded, tmp_path):
    from ftquad_msgs_py.bag.writer import BagWriter

    out, _ = recorded
    bag = tmp_path / "noclock"
    with BagWriter(bag) as w:
        w.create_topic("/ftquad/odom", "nav_msgs/msg/Odometry")
        for k, data in enumerate(stored(out)["/ftquad/odom"][:20], start=1):
            w.write("/ftquad/odom", data, k * TICK_NS)
    with ros_context() as ctx:
        node = Node("sink", context=ctx)
        clocks = []
        node.create_subscription(import_message_type("rosgraph_msgs/msg/Clock"), "/clock",
                                 lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec), 100)
        player = BagPlayer(PlayerConfig(bag=str(bag), rate=2.0, delay=0.2), context=ctx)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        executor.add_node(player)
        player.start()
        assert spin_until(executor, lambda: player.finished.is_set() and len(clocks) >= 20, 10)
        assert clocks == [k * TICK_NS for k in range(1, 21)]
        player.destroy_node()
        node.destroy_node()
