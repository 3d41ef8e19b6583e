"""Helpers of the ROS node tests: isolation, params files, spinning, fake peers.

Importing this module keeps DDS discovery on loopback and gives the tests a domain of their own
unless the caller chose one (``ROS_DOMAIN_ID=73 make test``).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import yaml

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", "77")
os.environ.setdefault("ROS_LOG_DIR", str(Path(__file__).resolve().parents[1] / "runs" / "ros_logs"))

import rclpy  # noqa: E402
from ftquad_control.scenario import CONFIG_DIR  # noqa: E402
from rclpy.node import Node  # noqa: E402

from ftquad_msgs_py import TOPICS  # noqa: E402

#: Small sensor noise for the diagnosed scenarios (rad, rad/s, m, m/s).
TEST_NOISE = {"noise.attitude": 0.001, "noise.body_rate": 0.002, "noise.position": 0.005, "noise.velocity": 0.005}


def set_nested(tree: dict, key: str, value) -> None:
    parts = key.split(".")
    for part in parts[:-1]:
        tree = tree.setdefault(part, {})
    tree[parts[-1]] = value


def write_params(directory: Path, overrides: dict | None = None, base: str = "paper.yaml",
                 name: str = "test_params.yaml") -> str:
    """A params file: config/<base> with ``overrides`` (flat keys) applied under ``/**``."""
    data = yaml.safe_load((CONFIG_DIR / base).read_text())
    section = data["/**"]["ros__parameters"]
    for key, value in (overrides or {}).items():
        set_nested(section, key, value)
    path = Path(directory) / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


def node_args(params_file: str, *extra: str, sim_time: bool = True) -> list[str]:
    args = ["--ros-args", "--params-file", params_file, "-p", f"use_sim_time:={'true' if sim_time else 'false'}"]
    for item in extra:
        args += ["-p", item]
    return args


def spin_until(executor, predicate, timeout: float = 10.0, step: float = 0.02) -> bool:
    """Spin until ``predicate()`` holds (True) or ``timeout`` s of wall time pass (False)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        executor.spin_once(timeout_sec=step)
    return predicate()


def spin_for(executor, seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)


class Probe(Node):
    """Subscribes to ftquad topics and keeps every message received, by topic key."""

    def __init__(self, keys, name: str = "probe"):
        super().__init__(name, start_parameter_services=False)
        self.received: dict[str, list] = {k: [] for k in keys}
        for key in keys:
            spec = TOPICS[key]
            self.create_subscription(spec.msg_type, spec.name, lambda m, k=key: self.received[k].append(m), spec.qos)

    def publisher(self, key: str):
        spec = TOPICS[key]
        return self.create_publisher(spec.msg_type, spec.name, spec.qos)


def fresh_context():
    """rclpy.init() for one test (shut down by the caller with rclpy.try_shutdown())."""
    if rclpy.ok():
        rclpy.try_shutdown()
    rclpy.init()


class LogSpy:
    """Stands in for a node's logger (``spy(node)``); records (level, text, kwargs) of every call.

    It does not forward the calls: rclpy keys its throttle state by call site, and one forwarding
    site would mix severities."""

    def __init__(self, logger):
        self._logger = logger
        self.calls: list[tuple[str, str, dict]] = []

    def __getattr__(self, name):
        target = getattr(self._logger, name)
        if name not in ("debug", "info", "warning", "warn", "error", "fatal"):
            return target

        def log(text, **kwargs):
            self.calls.append((name, text, kwargs))
            return True
        return log

    def warnings(self, needle: str = "") -> list[tuple[str, str, dict]]:
        return [c for c in self.calls if c[0] in ("warning", "warn") and needle in c[1]]

    def errors(self) -> list[tuple[str, str, dict]]:
        return [c for c in self.calls if c[0] in ("error", "fatal")]


def spy(node) -> LogSpy:
    """Replace the node's logger by a :class:`LogSpy` (what ``node.get_logger()`` returns)."""
    node._logger = LogSpy(node.get_logger())
    return node._logger


def all_throttled(calls) -> bool:
    """There are calls, and every one of them is throttled."""
    return bool(calls) and all(kw.get("throttle_duration_sec", 0) > 0 for _, _, kw in calls)


def add(executor, *nodes):
    """Add the nodes to the executor; return the node (or the tuple of them)."""
    for node in nodes:
        executor.add_node(node)
    return nodes[0] if len(nodes) == 1 else nodes
