"""Bag tools throughput: writer, loader, recorder overhead.

    .venv/bin/python bench/bench_bags.py [--ticks 30000]

A "tick" is one control period of an ftquad run: /clock, two Odometry, three JointState, a
WrenchStamped and four DiagnosticArray messages (the contract's per-tick streams), so 30000 ticks
is the 60 s paper scenario at 2 ms. Messages are serialized once for 200 distinct ticks and
reused with advancing log times.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from ftquad_msgs_py.bag.loader import load_bag
from ftquad_msgs_py.bag.writer import BagWriter
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

PERIOD_NS = 2_000_000
TOPICS = {
    "/clock": "rosgraph_msgs/msg/Clock",
    "/ftquad/odom": "nav_msgs/msg/Odometry",
    "/ftquad/ground_truth/odom": "nav_msgs/msg/Odometry",
    "/ftquad/rotor_cmd": "sensor_msgs/msg/JointState",
    "/ftquad/rotor_thrust": "sensor_msgs/msg/JointState",
    "/ftquad/state": "sensor_msgs/msg/JointState",
    "/ftquad/wrench_cmd": "geometry_msgs/msg/WrenchStamped",
    "/ftquad/controller_status": "diagnostic_msgs/msg/DiagnosticArray",
    "/ftquad/diagnosis": "diagnostic_msgs/msg/DiagnosticArray",
    "/ftquad/rotor_health": "diagnostic_msgs/msg/DiagnosticArray",
    "/ftquad/sim_status": "diagnostic_msgs/msg/DiagnosticArray",
}


def _diag(name: str, ns: int, values: dict[str, str]) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = Time(sec=ns // 10**9, nanosec=ns % 10**9)
    status = DiagnosticStatus(name=name, message="ok", hardware_id="ftquad")
    status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
    msg.status = [status]
    return msg


def templates(count: int = 200) -> list[dict[str, bytes]]:
    rng = np.random.default_rng(1)
    out = []
    for k in range(count):
        ns = k * PERIOD_NS
        stamp = Time(sec=ns // 10**9, nanosec=ns % 10**9)
        odom = Odometry()
        odom.header.stamp, odom.header.frame_id, odom.child_frame_id = stamp, "odom_ned", "base_link_frd"
        odom.pose.pose.position.x, odom.pose.pose.orientation.w = float(rng.normal()), 1.0
        joints = JointState()
        joints.header.stamp, joints.name, joints.effort = stamp, ["m1", "m2", "m3", "m4"], list(rng.random(4))
        state = JointState()
        state.header.stamp = stamp
        state.name = ["phi", "theta", "psi", "p", "q", "r", "x", "y", "z", "vx", "vy", "vz"]
        state.position = list(rng.normal(size=12))
        wrench = WrenchStamped()
        wrench.header.stamp = stamp
        wrench.wrench.force.z = -44.0
        r = lambda: repr(float(rng.normal()))  # noqa: E731
        msgs = {
            "/clock": Clock(clock=stamp),
            "/ftquad/odom": odom,
            "/ftquad/ground_truth/odom": odom,
            "/ftquad/rotor_cmd": joints,
            "/ftquad/rotor_thrust": joints,
            "/ftquad/state": state,
            "/ftquad/wrench_cmd": wrench,
            "/ftquad/controller_status": _diag("ftquad/controller_status", ns, {
                "mode": "2", "law_status": "0", "transversal_error": r(), "speed": r(), "arc_length": r(),
                "lam": r(), "yaw_rate": r(), "det": r(), "saturated": "false,false,false,false",
                "holding": "false", "note": ""}),
            "/ftquad/diagnosis": _diag("ftquad/diagnosis", ns, {
                "announced_rotor": "2", "announced_time": "0.0", "announce_mode": "injected",
                "best_rotor": "2", "loss_estimate": r(), "match": r(), "significance": r(), "persistence": "3"}),
            "/ftquad/rotor_health": _diag("ftquad/rotor_health", ns, {"health": "1.0,0.0,1.0,1.0"}),
            "/ftquad/sim_status": _diag("ftquad/sim_status", ns, {
                "state": "running", "reason": "", "detail": "", "tick": str(k), "sim_time": r(),
                "wall_time": r(), "real_time_factor": r(), "lockstep": "true"}),
        }
        out.append({t: serialize_message(m) for t, m in msgs.items()})
    return out


def bench_writer(path: Path, ticks: int, compression: str) -> tuple[float, int]:
    tpl = templates()
    start = time.perf_counter()
    with BagWriter(path, compression=compression) as bag:
        for topic, type_name in TOPICS.items():
            bag.create_topic(topic, type_name)
        for k in range(ticks):
            ns = k * PERIOD_NS
            for topic, data in tpl[k % len(tpl)].items():
                bag.write(topic, data, ns)
        count = bag.message_count
    return time.perf_counter() - start, count


def bench_recorder_callback(messages: int = 20000) -> float:
    """µs per message spent in the recorder's callback (clock read + BagWriter.write), no DDS."""
    import rclpy
    from ftquad_msgs_py.bag.recorder_node import BagRecorder, RecorderConfig

    tmp = Path(tempfile.mkdtemp())
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        rec = BagRecorder(RecorderConfig(output=str(tmp / "cb"), topics=("/none",)), context=context)
        rec.bag.create_topic("/ftquad/odom", "nav_msgs/msg/Odometry")
        data = templates(1)[0]["/ftquad/odom"]
        start = time.perf_counter()
        for _ in range(messages):
            rec._write("/ftquad/odom", data)
        elapsed = time.perf_counter() - start
        rec.destroy_node()
    finally:
        context.try_shutdown()
        shutil.rmtree(tmp, ignore_errors=True)
    return elapsed / messages * 1e6


def bench_recorder_dds(messages: int = 5000) -> tuple[float, float]:
    """Messages/s through DDS into (a) a bare raw subscription, (b) the recorder, one executor."""
    import rclpy
    from ftquad_msgs_py.bag.recorder_node import BagRecorder, RecorderConfig
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile

    data = templates(1)[0]["/ftquad/odom"]
    tmp = Path(tempfile.mkdtemp())
    rates = []
    for mode in ("bare", "recorder"):
        context = rclpy.Context()
        rclpy.init(context=context)
        try:
            pub_node = Node("bench_pub", context=context)
            pub = pub_node.create_publisher(Odometry, "/ftquad/bench", QoSProfile(depth=1000))
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(pub_node)
            if mode == "bare":
                got: list[bytes] = []
                sink = Node("bench_sink", context=context)
                sink.create_subscription(Odometry, "/ftquad/bench", got.append, QoSProfile(depth=1000), raw=True)
                count = got.__len__
            else:
                sink = BagRecorder(RecorderConfig(output=str(tmp / "dds"), topics=("/ftquad/bench",),
                                                  discovery_period=0.05), context=context)

                def count(recorder=sink) -> int:
                    return recorder.received
            executor.add_node(sink)
            end = time.monotonic() + 10
            while pub.get_subscription_count() < 1 and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
            start = time.perf_counter()
            sent = 0
            while count() < messages and time.perf_counter() - start < 60:
                # keep at most 500 in flight (below the depth of 1000: nothing dropped)
                while sent < messages and sent - count() < 500:
                    pub.publish(data)
                    sent += 1
                executor.spin_once(timeout_sec=0.01)
            rates.append(count() / (time.perf_counter() - start))
            sink.destroy_node()
            pub_node.destroy_node()
        finally:
            context.try_shutdown()
    shutil.rmtree(tmp, ignore_errors=True)
    return rates[0], rates[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=30000)
    parser.add_argument("--no-ros", action="store_true", help="skip the recorder benchmarks")
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    tmp = Path(tempfile.mkdtemp())
    try:
        for compression in ("zstd", "none"):
            path = tmp / f"bench_{compression}"
            elapsed, count = bench_writer(path, args.ticks, compression)
            size = sum(f.stat().st_size for f in path.glob("*.mcap"))
            print(f"writer ({compression}): {count} messages in {elapsed:.2f} s = {count / elapsed:,.0f} msg/s, "
                  f"file {size / 1e6:.1f} MB")
        path = tmp / "bench_zstd"
        load_bag(path)  # warm up (imports, page cache)
        start = time.perf_counter()
        bag = load_bag(path)
        elapsed = time.perf_counter() - start
        print(f"loader: {bag.messages} messages, {len(bag)} topics in {elapsed:.2f} s = "
              f"{bag.messages / elapsed:,.0f} msg/s")
        for topic in ("/ftquad/odom", "/ftquad/controller_status"):
            start = time.perf_counter()
            part = load_bag(path, topics=[topic])
            elapsed = time.perf_counter() - start
            print(f"  {topic} alone: {part[topic].count} messages in {elapsed:.2f} s "
                  f"(file scan included) = {part[topic].count / elapsed:,.0f} msg/s")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if not args.no_ros:
        os.environ.setdefault("ROS_LOG_DIR", str(Path("runs/ros_logs").resolve()))
        Path(os.environ["ROS_LOG_DIR"]).mkdir(parents=True, exist_ok=True)
        print(f"recorder callback (clock read + write, no DDS): {bench_recorder_callback():.1f} µs/message")
        bare, recorder = bench_recorder_dds()
        print(f"through DDS, one executor: bare raw subscription {bare:,.0f} msg/s, recorder {recorder:,.0f} msg/s "
              f"(overhead {1e6 / recorder - 1e6 / bare:.1f} µs/message)")


if __name__ == "__main__":
    main()
