"""The recorder as a separate process (``python -m ftquad_msgs_py.bag.recorder_node``): SIGINT
finalizes the bag; SIGKILL leaves every chunk flushed before the kill readable."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from _bag_support import TICK_NS, FakeRun, deserialized, ros_context
from ftquad_msgs_py.bag.loader import load_bag
from ftquad_msgs_py.bag.reader import BagReader
from mcap.reader import make_reader
from rclpy.node import Node

pytestmark = pytest.mark.ros

TOPICS = ["/clock", "/ftquad/odom", "/ftquad/rotor_thrust", "/ftquad/wrench_cmd", "/ftquad/controller_status",
          "/ftquad/path"]


@contextlib.contextmanager
def recorder_process(out: Path, *extra: str):
    """A recorder process writing to ``out``, killed on the way out if still running."""
    cmd = [sys.executable, "-m", "ftquad_msgs_py.bag.recorder_node", "--ros-args",
           "-p", f"output:={out}", "-p", "discovery_period:=0.05", "-p", "flush_period:=0.1",
           "-p", "chunk_size:=4096", *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=os.environ.copy())
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()


def stop(proc: subprocess.Popen, sig: int = signal.SIGINT) -> str:
    """Send ``sig`` and wait for the exit; the process's stderr."""
    proc.send_signal(sig)
    return proc.communicate(timeout=20)[1]


def metadata(out: Path) -> dict | None:
    try:
        return yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    except (OSError, TypeError, KeyError, yaml.YAMLError):
        return None


def recorded_topics(out: Path) -> set[str]:
    meta = metadata(out)
    return {e["topic_metadata"]["name"] for e in meta["topics_with_message_count"]} if meta else set()


def wait_for(condition, timeout: float, proc: subprocess.Popen) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return
        if proc.poll() is not None:
            raise AssertionError(f"recorder exited early ({proc.returncode}): {proc.communicate()[1][-2000:]}")
        time.sleep(0.02)
    raise AssertionError("timed out")


def matched(run: FakeRun) -> bool:
    """Every publisher of the fake run sees the recorder's subscription."""
    return all(p.get_subscription_count() >= 1 for p in run.publishers.values())


def run_ticks(run: FakeRun, first: int, last: int, pause: float = 0.002) -> None:
    for k in range(first, last + 1):
        run.publish_tick(k)
        time.sleep(pause)


@pytest.fixture
def publisher():
    with ros_context() as ctx:
        node = Node("fake_run", context=ctx)
        run = FakeRun(node)
        run.publish_path()
        yield run
        node.destroy_node()


CONFIG = Path(__file__).resolve().parents[1] / "config" / "paper.yaml"


def test_sigint_finalizes_the_bag(tmp_path, publisher):
    out = tmp_path / "sigint"
    with recorder_process(out, "--params-file", str(CONFIG), "-p", f"params_files:=['{CONFIG}']",
                          "-p", "custom_data:=['run=sigint', 'note=a b']") as proc:
        wait_for(lambda: recorded_topics(out) == set(TOPICS) and matched(publisher), 20, proc)
        run_ticks(publisher, 1, 200)
        wait_for(lambda: (metadata(out) or {}).get("message_count", 0) >= 5 * 200, 10, proc)
        err = stop(proc)
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    meta = metadata(out)
    with open(out / "sigint_0.mcap", "rb") as f:
        summary = make_reader(f).get_summary()  # summary and footer written
    assert summary is not None and summary.statistics.message_count == meta["message_count"]
    counts = {e["topic_metadata"]["name"]: e["message_count"] for e in meta["topics_with_message_count"]}
    assert counts == {t: 200 for t in TOPICS if t != "/ftquad/path"} | {"/ftquad/path": 1}
    assert meta["custom_data"] == {"run": "sigint", "note": "a b"}
    # the run's parameters travel with the bag: the params file as given, and what the recorder got
    attachments = {a.name: a.data for a in BagReader(out).attachments()}
    assert attachments["paper.yaml"] == CONFIG.read_bytes()
    from ftquad_control.scenario import load_params_file

    stored = tmp_path / "stored.yaml"
    stored.write_bytes(attachments["ros_parameters.yaml"])
    assert load_params_file(stored) == load_params_file(CONFIG)
    bag = load_bag(out)
    assert not bag.truncated
    odom = bag["/ftquad/odom"]
    assert np.array_equal(odom["header.stamp.nanosec"], np.arange(1, 201) * TICK_NS)
    # log times are sim time (the recorder follows /clock), never before the message's stamp tick
    assert np.all(odom.log_time >= odom.time * 1e9 - TICK_NS - 1)
    assert np.all(odom.log_time <= 200 * TICK_NS)


def test_sigkill_leaves_every_flushed_chunk_readable(tmp_path, publisher):
    out = tmp_path / "sigkill"
    with recorder_process(out) as proc:
        wait_for(lambda: recorded_topics(out) == set(TOPICS) and matched(publisher), 20, proc)
        run_ticks(publisher, 1, 300)
        wait_for(lambda: (metadata(out) or {}).get("message_count", 0) >= 5 * 300, 10, proc)
        run_ticks(publisher, 301, 320, pause=0.0)  # some of these are still in the open chunk
        stop(proc, signal.SIGKILL)
    assert proc.returncode == -signal.SIGKILL
    meta = metadata(out)  # as rewritten after the last flushed chunk
    bag = load_bag(out)
    assert bag.truncated and "no summary" in bag.warnings[0]
    counts = {e["topic_metadata"]["name"]: e["message_count"] for e in meta["topics_with_message_count"]}
    for topic in TOPICS:
        assert bag[topic].count >= counts[topic]
    assert bag["/ftquad/odom"].count >= 300
    # what was read is exactly what was published, in order, from the first tick on
    raw = BagReader(out).raw_by_topic()
    for topic in TOPICS:
        got = deserialized(topic, raw[topic]["data"])
        assert got == publisher.sent[topic][: len(got)]
    assert np.array_equal(bag["/ftquad/odom"]["header.stamp.nanosec"],
                          np.arange(1, bag["/ftquad/odom"].count + 1) * TICK_NS)


def test_a_renamed_recorder_and_its_queues_node_have_names_of_their_own(tmp_path, publisher):
    """``ros2 launch ... name=`` / ``-r __node:=`` renames the recorder; its subscriptions' node
    keeps a name of its own (the remap applied to it gave two nodes one name)."""
    out = tmp_path / "renamed"
    with recorder_process(out, "-r", "__node:=my_recorder") as proc:
        wait_for(lambda: recorded_topics(out) == set(TOPICS) and matched(publisher), 20, proc)
        names = publisher.node.get_node_names()
        err = stop(proc)
    assert proc.returncode == 0, err
    assert sorted(n for n in names if "recorder" in n) == ["my_recorder", "my_recorder_queues"]
    assert "share an exact name" not in err and "already registered" not in err
