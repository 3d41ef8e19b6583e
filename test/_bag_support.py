"""Shared helpers for the bag tests: a fake ftquad run publishing the contract's message types
at sim time, and an rclpy context fixture. Not a test module."""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry, Path
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

TICK_NS = 1_000_000  # 1 ms of sim time per tick

#: topic -> (type name, qos kind) of the fake run (a subset of the ftquad contract).
FAKE_TOPICS = {
    "/clock": ("rosgraph_msgs/msg/Clock", "clock"),
    "/ftquad/odom": ("nav_msgs/msg/Odometry", "stream"),
    "/ftquad/rotor_thrust": ("sensor_msgs/msg/JointState", "stream"),
    "/ftquad/wrench_cmd": ("geometry_msgs/msg/WrenchStamped", "stream"),
    "/ftquad/controller_status": ("diagnostic_msgs/msg/DiagnosticArray", "stream"),
    "/ftquad/path": ("nav_msgs/msg/Path", "latched"),
}


def stamp(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def tick_messages(k: int, rng: np.random.Generator | None = None) -> dict[str, object]:
    """The messages of tick k (sim time k ms): deterministic values that depend on k."""
    ns = k * TICK_NS
    t = ns * 1e-9
    clock = Clock(clock=stamp(ns))
    odom = Odometry()
    odom.header.stamp = stamp(ns)
    odom.header.frame_id = "odom_ned"
    odom.child_frame_id = "base_link_frd"
    odom.pose.pose.position.x, odom.pose.pose.position.y, odom.pose.pose.position.z = 0.3 * t, np.cos(t), -3.0
    psi = 0.7 * t  # yaw only: q = (0, 0, sin ψ/2, cos ψ/2)
    odom.pose.pose.orientation.z, odom.pose.pose.orientation.w = float(np.sin(psi / 2)), float(np.cos(psi / 2))
    odom.twist.twist.linear.x = 0.3
    odom.twist.twist.angular.z = 0.7
    rotors = JointState()
    rotors.header.stamp = stamp(ns)
    rotors.header.frame_id = "base_link_frd"
    rotors.name = ["m1", "m2", "m3", "m4"]
    rotors.effort = [11.0 + t, 0.0, 11.0 - t, 22.0 + 0.5 * t]
    wrench = WrenchStamped()
    wrench.header.stamp = stamp(ns)
    wrench.header.frame_id = "base_link_frd"
    wrench.wrench.force.z = -44.0 - t
    wrench.wrench.torque.x, wrench.wrench.torque.y, wrench.wrench.torque.z = 0.01 * k, -0.02, 0.003
    status = DiagnosticStatus(name="ftquad/controller_status", message="three-rotor law (M2 failed)",
                              hardware_id="ftquad")
    status.level = bytes([0])
    status.values = [
        KeyValue(key="mode", value=str(2 if k >= 50 else 0)),
        KeyValue(key="transversal_error", value=repr(float(0.9 * np.exp(-t)))),
        KeyValue(key="speed", value=repr(float(0.3 + 1e-3 * np.sin(k)))),
        KeyValue(key="arc_length", value=repr(float(0.3 * t))),
        KeyValue(key="lam", value=repr(float(0.3 * t / np.sqrt(2.0)))),
        KeyValue(key="yaw_rate", value=repr(0.7)),
        KeyValue(key="saturated", value="false,false,false,false"),
        KeyValue(key="holding", value="false"),
        KeyValue(key="note", value=""),
    ]
    diag = DiagnosticArray()
    diag.header.stamp = stamp(ns)
    diag.status = [status]
    return {"/clock": clock, "/ftquad/odom": odom, "/ftquad/rotor_thrust": rotors,
            "/ftquad/wrench_cmd": wrench, "/ftquad/controller_status": diag}


def record_array(name: str, ns: int, values: dict[str, str], message: str = "") -> DiagnosticArray:
    """A DiagnosticArray with one status of key-values, as the ftquad records are published."""
    status = DiagnosticStatus(name=name, message=message, hardware_id="ftquad")
    status.level = bytes([0])
    status.values = [KeyValue(key=k, value=v) for k, v in values.items()]
    msg = DiagnosticArray()
    msg.header.stamp = stamp(ns)
    msg.status = [status]
    return msg


def fault_status(ns: int, rotor: int, time_s: float | None) -> DiagnosticArray:
    t = "none" if time_s is None else repr(time_s)
    return record_array("ftquad/fault_status", ns, {
        "announce_mode": "injected", "injected_rotor": str(rotor), "injected_health": "0.0",
        "injected_time": t, "detected_rotor": "0", "detected_time": "none", "detection_latency": "none",
        "announced_rotor": str(rotor), "announced_time": t, "recovered_time": "none", "false_alarms": "0"})


def sim_status(ns: int, state: str, reason: str = "") -> DiagnosticArray:
    return record_array("ftquad/sim_status", ns, {
        "state": state, "reason": reason, "detail": "", "tick": str(ns // TICK_NS), "sim_time": repr(ns * 1e-9),
        "wall_time": "1.0", "real_time_factor": "1.0", "lockstep": "true"})


def path_message() -> Path:
    path = Path()
    path.header.frame_id = "odom_ned"
    for lam in np.linspace(0.0, 6.0, 25):
        pose = PoseStamped()
        pose.header.frame_id = "odom_ned"
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = float(lam), float(np.cos(lam)), \
            float(np.sin(lam) + 3)
        pose.pose.orientation.w = 1.0
        path.poses.append(pose)
    return path


def deserialized(topic: str, datas: list[bytes]) -> list:
    """Messages of a fake-run topic from CDR bytes."""
    from ftquad_msgs_py.bag.recorder_node import import_message_type
    from rclpy.serialization import deserialize_message

    cls = import_message_type(FAKE_TOPICS[topic][0])
    return [deserialize_message(d, cls) for d in datas]


def serialized(messages: dict[str, object]) -> dict[str, bytes]:
    return {topic: serialize_message(msg) for topic, msg in messages.items()}


class FakeRun:
    """Publishes the fake run's topics from one node, with the contract's QoS."""

    def __init__(self, node) -> None:
        from ftquad_msgs_py.topics import CLOCK_QOS, LATCHED_QOS, STREAM_QOS

        qos = {"clock": CLOCK_QOS, "stream": STREAM_QOS, "latched": LATCHED_QOS}
        from ftquad_msgs_py.bag.recorder_node import import_message_type

        self.node = node
        self.publishers = {name: node.create_publisher(import_message_type(t), name, qos[kind])
                           for name, (t, kind) in FAKE_TOPICS.items()}
        self.sent: dict[str, list] = {name: [] for name in FAKE_TOPICS}

    def publish(self, topic: str, msg) -> None:
        """Publish and remember the message (the object: the CDR padding bytes DDS sends may
        differ from those of ``serialize_message``, the values do not)."""
        self.publishers[topic].publish(msg)
        self.sent[topic].append(msg)

    def publish_path(self) -> None:
        self.publish("/ftquad/path", path_message())

    def publish_tick(self, k: int, include_clock: bool = True) -> None:
        for topic, msg in tick_messages(k).items():
            if topic == "/clock" and not include_clock:
                continue
            self.publish(topic, msg)


def spin_until(executor, condition: Callable[[], bool], timeout: float = 10.0, step: float = 0.01) -> bool:
    """Spin ``executor`` until ``condition()`` holds or ``timeout`` s pass; returns the condition."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return True
        executor.spin_once(timeout_sec=step)
    return condition()


@contextlib.contextmanager
def ros_context():
    """An initialized rclpy context of its own (shut down on exit)."""
    import rclpy

    os.environ.setdefault("ROS_LOG_DIR", os.path.join(os.getcwd(), "runs", "ros_logs"))
    os.makedirs(os.environ["ROS_LOG_DIR"], exist_ok=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        context.try_shutdown()
