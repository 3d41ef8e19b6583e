"""bag_recorder: record topics to a rosbag2-compatible MCAP bag (see :mod:`ftquad_msgs_py.bag.writer`).

Subscribes to every selected topic as serialized (raw CDR bytes, exactly what the publisher
sent), with a QoS adapted to the publishers' offers as rosbag2 does (reliable only if every
publisher is, transient-local only if every publisher is, so latched topics such as the path
arrive), and writes each message with its receive time on the node's clock (sim time with
``use_sim_time``, the default here) as log time.

The samples are taken in batches, not one callback each (issue 13): the subscriptions live on a
second node, ``<name>_queues``, that no executor spins, and every ``DRAIN_PERIOD`` of wall time
the recorder takes what waits in their queues (``queue_depth`` deep) and writes it in receive
order. A sample's receive time is DDS's (``received_timestamp``, system clock); in sim time it is
the value of the newest ``/clock`` sample received before it (the recorder records ``/clock``),
what the node's clock read then. A 500 Hz system then wakes the recorder 50 times a second
instead of ten thousand. For the same reason, once ``/clock`` is recorded in sim time, the node's
clock is set from the recorded ``/clock`` samples at every batch, and rclpy's own (typed) ``/clock``
subscription for it is dropped: it ran a Python callback, a wake-up of the recorder's process, at
every tick of a lockstep run (issue 13; in one interleaved A/B, most of what the recorder cost a
multi-process run).

Topics: the ``topics`` parameter, or (empty, the default) every ``/ftquad/...`` topic plus
``/clock``, found by polling the graph every ``discovery_period`` seconds; a topic is subscribed
as soon as it has a publisher (its offered QoS is needed). Service-event and action topics,
``/rosout`` and ``/parameter_events`` are left out unless named explicitly.

Stopping: SIGINT (Ctrl-C) or SIGTERM closes the bag (summary, footer, final metadata.yaml). A
SIGKILL leaves every chunk flushed so far readable: chunks close every ``flush_period`` seconds
of wall time (and at ``chunk_size`` bytes), and metadata.yaml is rewritten after each.

Parameters (read once at start; read-only afterwards):

- ``output`` (string): bag directory; default ``ftquad_<YYYY_MM_DD-HH_MM_SS>`` in the cwd
- ``topics`` (string[]): topics to record; ``[]`` = all ``topic_prefix`` topics + ``/clock``
- ``topic_prefix`` (string, ``/ftquad/``): prefix for automatic selection
- ``discovery_period`` (s, 0.25): graph polling period, wall time
- ``queue_depth`` (int, 1000): subscription history depth
- ``compression`` (``zstd`` | ``lz4`` | ``none``): chunk compression
- ``chunk_size`` (bytes, 524288): chunk closes at this uncompressed size
- ``flush_period`` (s, 0.5): longest wall time a message waits in an open chunk
- ``max_bag_size`` (bytes, 0 = no split), ``max_bag_duration`` (s of log time, 0 = no split)
- ``overwrite`` (bool, false): replace an existing output directory
- ``params_files`` (string[]): files stored in the bag as MCAP attachments (the run's params
  files, so the bag says which scenario it records; ``ftquad_analyze`` reads them)
- ``custom_data`` (string[] ``KEY=VALUE``): the bag's metadata.yaml ``custom_data``

Parameters given to the recorder that are not its own (e.g. the whole scenario when it is started
with ``--params-file config/paper.yaml``) are stored too, as the attachment
``ros_parameters.yaml`` (a ROS params file).
"""

from __future__ import annotations

import bisect
import dataclasses
import datetime
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidHandle, ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ftquad_msgs_py.bag.publisher_tap import PublisherTap, clock_ns
from ftquad_msgs_py.bag.writer import COMPRESSIONS, BagWriter, BagWriterError, qos_profile_to_dict
from ftquad_msgs_py.node_main import run_node
from ftquad_msgs_py.params_yaml import dump_params
from ftquad_msgs_py.sim_clock import StampClock

__all__ = ["BagRecorder", "RecorderConfig", "select_topic", "adapt_request_qos", "import_message_type", "main"]

#: Wall time between two batches taken from the subscriptions' queues, s.
DRAIN_PERIOD = 0.02
_ALWAYS_EXCLUDED = ("/rosout", "/parameter_events")
_EXCLUDED_SUFFIXES = ("/_service_event", "/_action/feedback", "/_action/status")


@dataclass
class RecorderConfig:
    """Recorder settings (see the module doc for each)."""

    output: str = ""
    topics: tuple[str, ...] = ()
    topic_prefix: str = "/ftquad/"
    discovery_period: float = 0.25
    queue_depth: int = 1000
    compression: str = "zstd"
    chunk_size: int = 512 * 1024
    flush_period: float = 0.5
    max_bag_size: int = 0
    max_bag_duration: float = 0.0
    overwrite: bool = False
    params_files: tuple[str, ...] = ()
    custom_data: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.compression not in COMPRESSIONS:
            raise ValueError(f"compression: {self.compression!r} is not one of {', '.join(COMPRESSIONS)}")
        if not 0.01 <= self.discovery_period <= 60.0:
            raise ValueError(f"discovery_period: {self.discovery_period} s not in [0.01, 60]")
        if not 1 <= self.queue_depth <= 1_000_000:
            raise ValueError(f"queue_depth: {self.queue_depth} not in [1, 1000000]")
        if self.chunk_size < 1024:
            raise ValueError(f"chunk_size: {self.chunk_size} bytes is below 1024")
        if not 0.01 <= self.flush_period <= 3600.0:
            raise ValueError(f"flush_period: {self.flush_period} s not in [0.01, 3600]")
        if self.max_bag_size != 0 and self.max_bag_size < 1024:
            raise ValueError(f"max_bag_size: {self.max_bag_size} bytes (0 for no split, else >= 1024)")
        if self.max_bag_duration < 0:
            raise ValueError(f"max_bag_duration: {self.max_bag_duration} s must be >= 0 (0 for no split)")
        for t in self.topics:
            if not t.startswith("/"):
                raise ValueError(f"topics: {t!r} is not an absolute topic name")
        for item in self.custom_data:
            if "=" not in item or not item.split("=", 1)[0].strip():
                raise ValueError(f"custom_data: {item!r} is not KEY=VALUE")
        for f in self.params_files:
            if not os.path.isfile(f):
                raise ValueError(f"params_files: {f!r} is not a file")

    def custom_data_dict(self) -> dict[str, str]:
        return {k.strip(): v for k, v in (item.split("=", 1) for item in self.custom_data)}


def select_topic(name: str, types: list[str], config: RecorderConfig) -> bool:
    """Whether the recorder takes this topic."""
    if config.topics:
        return name in config.topics
    if name in _ALWAYS_EXCLUDED or name.endswith(_EXCLUDED_SUFFIXES) or "/_action/" in name:
        return False
    if any(t.split("/")[1:2] == ["srv"] for t in types):
        return False
    return name == "/clock" or name.startswith(config.topic_prefix)


def adapt_request_qos(offers: list[QoSProfile], depth: int) -> QoSProfile:
    """The subscription QoS that connects to all offers (rosbag2's adapt_request_to_offers)."""
    reliable = bool(offers) and all(o.reliability == ReliabilityPolicy.RELIABLE for o in offers)
    transient = bool(offers) and all(o.durability == DurabilityPolicy.TRANSIENT_LOCAL for o in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
    )


def import_message_type(type_name: str):
    """The Python class of ``pkg/msg/Type`` (ImportError/AttributeError if not installed)."""
    parts = type_name.split("/")
    if len(parts) != 3:
        raise ImportError(f"message type {type_name!r} is not 'pkg/msg/Type'")
    module = __import__(f"{parts[0]}.{parts[1]}", fromlist=[parts[2]])
    return getattr(module, parts[2])


def _default_output() -> str:
    return "ftquad_" + datetime.datetime.now().strftime("%Y_%m_%d-%H_%M_%S")


class BagRecorder(Node):
    """Records selected topics into an MCAP bag. Call :meth:`close` (or destroy the node) to
    finalize the bag.

    :param config: settings; ``None`` reads them from the node's parameters
    :param kwargs: passed to ``rclpy.node.Node`` (e.g. ``parameter_overrides``)
    """

    def __init__(self, config: RecorderConfig | None = None, node_name: str = "bag_recorder",
                 **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        # Log times are sim time unless the user says otherwise: switch use_sim_time on when it
        # was not given (command line, params file or constructor overrides).
        overrides = getattr(self, "_parameter_overrides", {})
        if "use_sim_time" not in overrides:
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        self.config = config if config is not None else self._declare_config()
        self.bag = BagWriter(
            self.config.output or _default_output(),
            compression=self.config.compression,
            chunk_size=self.config.chunk_size,
            max_file_size=self.config.max_bag_size,
            max_file_duration_ns=int(round(self.config.max_bag_duration * 1e9)),
            overwrite=self.config.overwrite,
            custom_data=self.config.custom_data_dict(),
        )
        self._attach_parameters(overrides)
        # The subscriptions' node: never spun, its queues are drained in batches (drain()).
        # Named after this node as remapped (``ros2 launch ... name=``, ``-r __node:=``); the
        # process's global arguments are not its own: ``__node:=`` would give it this node's name.
        self._queues = Node(f"{self.get_name()}_queues", namespace=self.get_namespace(), context=self.context,
                            parameter_overrides=[], start_parameter_services=False, use_global_arguments=False)
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        self._clock_marks: list[tuple[int, int]] = []  # (received_timestamp, sim time) of /clock, ns
        self._recording: dict[str, Any] = {}
        self._skipped: set[str] = set()
        self._received = 0
        self.received_by_topic: dict[str, int] = {}
        self._closed = False
        self._warned_time_zero = False
        self._tap: PublisherTap | None = None
        self._stamp_clock: StampClock | None = None  # sim time: the node's clock set from the recorded /clock
        self._listeners: dict[str, Callable[[bytes], None]] = {}
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._discovery_timer = self.create_timer(self.config.discovery_period, self.discover, clock=steady)
        self._flush_timer = self.create_timer(min(self.config.flush_period, 0.5) / 2, self._flush, clock=steady)
        self._drain_timer = self.create_timer(DRAIN_PERIOD, self.drain, clock=steady)
        self.get_logger().info(
            f"recording to {self.bag.path} ({self.config.compression} chunks; topics: "
            f"{', '.join(self.config.topics) if self.config.topics else self.config.topic_prefix + '* and /clock'})")
        self.discover()

    # -- parameters ---------------------------------------------------------------------------

    def _declare_config(self) -> RecorderConfig:
        d = RecorderConfig()

        def declare(name: str, default, description: str, **extra):
            if isinstance(default, float):  # also accept an integer (``-p flush_period:=1``)
                extra = {"dynamic_typing": True}
            return self.declare_parameter(
                name, default, ParameterDescriptor(description=description, read_only=True, **extra)).value

        output = declare("output", d.output, "bag directory (default ftquad_<date-time> in the cwd)")
        topics = self.declare_parameter(
            "topics", Parameter.Type.STRING_ARRAY,
            ParameterDescriptor(description="topics to record; empty: every topic_prefix topic and /clock",
                                type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True,
                                dynamic_typing=False)).value
        prefix = declare("topic_prefix", d.topic_prefix, "prefix of automatically recorded topics")
        discovery = declare("discovery_period", d.discovery_period, "graph polling period, s (wall), 0.01..60")
        depth = declare("queue_depth", d.queue_depth, "subscription history depth",
                        integer_range=[IntegerRange(from_value=1, to_value=1_000_000)])
        compression = declare("compression", d.compression, "chunk compression: zstd, lz4 or none")
        chunk = declare("chunk_size", d.chunk_size, "chunk size before compression, bytes",
                        integer_range=[IntegerRange(from_value=1024, to_value=1 << 30)])
        flush = declare("flush_period", d.flush_period,
                        "longest wall time a message waits in an open chunk, s (bounds SIGKILL loss), 0.01..3600")
        size = declare("max_bag_size", d.max_bag_size, "split at this file size, bytes (0: no split)")
        duration = declare("max_bag_duration", d.max_bag_duration, "split at this log-time span, s (0: no split)")
        overwrite = declare("overwrite", d.overwrite, "replace an existing output directory")
        files = self.declare_parameter(
            "params_files", Parameter.Type.STRING_ARRAY,
            ParameterDescriptor(description="files to store in the bag as attachments (params files)",
                                type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True)).value
        custom = self.declare_parameter(
            "custom_data", Parameter.Type.STRING_ARRAY,
            ParameterDescriptor(description="KEY=VALUE entries for metadata.yaml custom_data",
                                type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True)).value
        return RecorderConfig(
            output=str(output), topics=tuple(topics or ()), topic_prefix=str(prefix),
            discovery_period=_number("discovery_period", discovery), queue_depth=int(depth),
            compression=str(compression),
            chunk_size=int(chunk), flush_period=_number("flush_period", flush), max_bag_size=int(size),
            max_bag_duration=_number("max_bag_duration", duration), overwrite=bool(overwrite),
            params_files=tuple(files or ()), custom_data=tuple(custom or ()))

    def _attach_parameters(self, overrides: dict) -> None:
        own = {f.name for f in dataclasses.fields(RecorderConfig)} | {"use_sim_time"}
        foreign = {name: _plain(p.value) for name, p in overrides.items() if name not in own}
        if foreign:
            # Written with ROS's scalar rules (params_yaml), so a string "y" or "3e-1" stays a string
            # and a double a double when the file is read back (ftquad_analyze, --params-file).
            text = dump_params([("/**", dict(sorted(foreign.items())))],
                               header="parameters the recorder was given that are not its own")
            self.bag.add_attachment("ros_parameters.yaml", text.encode(), "application/yaml")
        for path in self.config.params_files:
            with open(path, "rb") as f:
                self.bag.add_attachment(os.path.basename(path), f.read(), "application/yaml")

    # -- recording ----------------------------------------------------------------------------

    @property
    def recorded_topics(self) -> list[str]:
        return list(self._recording)

    @property
    def tapped_topics(self) -> list[str]:
        """Topics recorded from this process's publishers (:meth:`tap`)."""
        return self._tap.topics if self._tap is not None else []

    def listen(self, topic: str, callback: Callable[[bytes], None]) -> None:
        """Also hand every sample of ``topic`` this recorder takes (through DDS or the tap) to
        ``callback(CDR bytes)``, in receive order, as it is written: a node of this process that
        needs the samples too (``ftquad_run``'s collector) then needs no DDS reader of its own."""
        self._listeners[topic] = callback

    @property
    def received(self) -> int:
        """Messages received and written so far."""
        return self._received

    def discover(self) -> None:
        """Subscribe to every selected topic that has a publisher and is not recorded yet."""
        if self._closed:
            return
        tapped = self._tap.topics if self._tap is not None else ()
        for name, types in self.get_topic_names_and_types():
            if name in tapped:
                if name not in self._skipped and self._tap.foreign_publishers(self, name):
                    self._skipped.add(name)  # said once
                    self.get_logger().error(
                        f"{name} has publishers the in-process tap does not cover; their samples are not recorded")
                continue
            if name in self._recording or name in self._skipped or not select_topic(name, types, self.config):
                continue
            if len(types) != 1:
                self.get_logger().warning(f"{name} has several types {types}; not recorded")
                self._skipped.add(name)
                continue
            infos = [i for i in self.get_publishers_info_by_topic(name) if i.topic_type == types[0]]
            if not infos:
                continue  # wait for a publisher: its QoS decides ours
            self._subscribe(name, types[0], [i.qos_profile for i in infos])

    def _subscribe(self, name: str, type_name: str, offers: list[QoSProfile]) -> None:
        try:
            msg_type = import_message_type(type_name)
            self.bag.create_topic(name, type_name, [qos_profile_to_dict(q) for q in offers])
        except (ImportError, AttributeError) as exc:
            self.get_logger().error(f"{name}: message type {type_name} not available ({exc}); not recorded")
            self._skipped.add(name)
            return
        except BagWriterError as exc:
            self.get_logger().error(f"{name}: {exc}; not recorded")
            self._skipped.add(name)
            return
        qos = adapt_request_qos(offers, self.config.queue_depth)
        self._recording[name] = self._queues.create_subscription(msg_type, name, _never_called, qos, raw=True)
        self.get_logger().info(
            f"recording {name} [{type_name}] ({qos.reliability.short_key}, {qos.durability.short_key})")
        if name == "/clock":
            self._clock_from_recording()

    def _clock_from_recording(self) -> None:
        """In sim time, with ``/clock`` recorded: the node's clock follows the recorded samples
        (set at each batch, :meth:`drain`) instead of rclpy's typed ``/clock`` subscription, which
        would wake this process once per tick to set it (:class:`ftquad_msgs_py.sim_clock.StampClock`;
        rclpy keeps its subscription if its time source is not laid out as in Jazzy)."""
        if self._sim_time and self._stamp_clock is None:
            self._stamp_clock = StampClock(self)

    def drain(self) -> int:
        """Write every sample waiting in the subscriptions' queues, in receive order; how many."""
        if self._closed:
            return 0
        batch: list[tuple[int, int, str, bytes]] = []
        for name, sub in self._recording.items():
            for data, received in _take_all(sub):
                if name == "/clock":
                    self._clock_marks.append((received, clock_ns(data)))
                batch.append((received, len(batch), name, data))
        tapped: list[tuple[str, bytes, int]] = []
        if self._tap is not None:
            tapped, marks = self._tap.take()
            self._clock_marks.extend(marks)
        if not batch and not tapped:
            return 0
        if self._stamp_clock is not None and self._clock_marks:
            self._stamp_clock.advance(max(self._clock_marks)[1])
        counts = self.received_by_topic
        listeners = self._listeners
        for name, data, _ in tapped:
            counts[name] = counts.get(name, 0) + 1
            if name in listeners:
                listeners[name](data)
        if not batch:
            del self._clock_marks[:-1]
            return self._write_batch(tapped)
        batch.sort()
        marks = self._clock_marks
        marks.sort()
        fallback = self.get_clock().now().nanoseconds  # the node's clock, when /clock says nothing
        messages: list[tuple[str, bytes, int]] = []
        for received, _, name, data in batch:
            if not self._sim_time:
                log_time = received  # the node's clock is the system clock
            elif name == "/clock":
                log_time = clock_ns(data)
            else:
                i = bisect.bisect_right(marks, (received, 1 << 63)) - 1
                if i >= 0:
                    log_time = marks[i][1]
                elif not marks and "/clock" not in self._recording:
                    log_time = fallback
                else:
                    log_time = 0
                    if not self._warned_time_zero:
                        self._warned_time_zero = True
                        self.get_logger().warning(f"{name}: message before the first /clock; logged at time 0")
            messages.append((name, data, log_time))
            counts[name] = counts.get(name, 0) + 1
            if name in listeners:
                listeners[name](data)
        del marks[:-1]  # the newest /clock stays the reference for the next batch
        if tapped:  # one log-time order for both (a stable sort: each is in order already)
            messages = sorted(tapped + messages, key=_log_time)
        return self._write_batch(messages)

    def _write_batch(self, messages: list[tuple[str, bytes, int]]) -> int:
        """Write ``(topic, data, log time)`` messages whose ``received_by_topic`` counts are in."""
        try:
            self.bag.write_many(messages)
        except BagWriterError as exc:  # count what was not written, write the rest one by one
            written = getattr(exc, "written", 0)
            self.get_logger().error(f"{messages[written][0]}: {exc}", throttle_duration_sec=1.0)
            for name, _, _ in messages[written:]:
                self.received_by_topic[name] -= 1
            self._received += written
            for name, data, log_time in messages[written + 1:]:
                self._write(name, data, log_time)
            return len(messages)
        self._received += len(messages)
        return len(messages)

    def tap(self, nodes: list[Node], topics: list[str]) -> list[str]:
        """Record ``topics`` from the publishers of ``nodes`` (nodes of this process) as they
        publish, instead of through DDS subscriptions (see :mod:`ftquad_msgs_py.bag.publisher_tap`):
        for a process that composes its nodes and this recorder. A tapped topic's samples from
        any other publisher are not recorded (the recorder says so). Returns the topics tapped."""
        if self._tap is None:
            self._tap = PublisherTap(self._sim_time)
        before = set(self._tap.topics)
        for name in self._tap.install(nodes, [t for t in topics if select_topic(t, [], self.config)]):
            if name in before:
                continue
            publisher = self._tap.publishers[name][0]
            if name in self._recording:  # subscribed already: what it holds is written, then it goes
                self.drain()
                self._queues.destroy_subscription(self._recording.pop(name))
            else:
                # What the graph says they offer, as for a subscribed topic (rosbag2 records that);
                # the publishers' own profiles if the graph does not list them yet.
                offers = [i.qos_profile for i in self.get_publishers_info_by_topic(name)] or \
                    [p.qos_profile for p in self._tap.publishers[name]]
                try:
                    self.bag.create_topic(name, _type_name(publisher.msg_type),
                                          [qos_profile_to_dict(q) for q in offers])
                except BagWriterError as exc:
                    self.get_logger().error(f"{name}: {exc}; not recorded")
                    continue
            self.get_logger().info(f"recording {name} from this process's publishers (tapped)")
            if name == "/clock":
                self._clock_from_recording()
        return self._tap.topics

    def _write(self, topic: str, data: bytes, log_time: int) -> None:
        try:
            self.bag.write(topic, data, log_time)
        except BagWriterError as exc:
            self.get_logger().error(f"{topic}: {exc}", throttle_duration_sec=1.0)
            return
        self._received += 1
        self.received_by_topic[topic] = self.received_by_topic.get(topic, 0) + 1

    def _flush(self) -> None:
        if not self._closed:
            self.bag.flush_if_older(self.config.flush_period)

    def close(self) -> None:
        """Stop recording and finalize the bag (idempotent)."""
        if self._closed:
            return
        if self._tap is not None:
            self._tap.uninstall()
        self.drain()
        self._closed = True
        for sub in self._recording.values():
            self._queues.destroy_subscription(sub)
        try:
            self.bag.close()
        except BagWriterError as exc:  # e.g. the bag directory was removed or the disk is full
            self._say(f"bag {self.bag.path} not finalized: {exc}", error=True)
            return
        counts = ", ".join(f"{n} {t.message_count}" for n, t in self.bag.topics.items())
        self._say(f"bag {self.bag.path} closed: {self.bag.message_count} messages ({counts})")

    def _say(self, text: str, error: bool = False) -> None:
        if self.context.ok():
            (self.get_logger().error if error else self.get_logger().info)(text)
        else:  # after SIGINT the context is shut down: no /rosout any more
            print(f"[bag_recorder] {'error: ' if error else ''}{text}", file=sys.stderr)

    def destroy_node(self) -> None:
        self.close()
        self._queues.destroy_node()
        super().destroy_node()


def _never_called(_data) -> None:
    """The queue node's subscriptions are never spun (drained by BagRecorder.drain)."""


def _take_all(subscription) -> list[tuple[bytes, int]]:
    """(bytes, received_timestamp ns) of every sample waiting in a raw subscription, oldest first."""
    taken = []
    try:
        with subscription.handle:
            while True:
                got = subscription.handle.take_message(subscription.msg_type, True)
                if got is None:
                    break
                taken.append((got[0], int(got[1]["received_timestamp"])))
    except InvalidHandle:
        pass
    return taken


def _log_time(message: tuple[str, bytes, int]) -> int:
    return message[2]


def _type_name(msg_type) -> str:
    """``pkg/msg/Type`` of a message class."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


def _number(name: str, value: Any) -> float:
    """A float parameter's value (integers accepted); ValueError names the parameter."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name}: expected a number, got {value!r}")
    return float(value)


def _plain(value: Any) -> Any:
    """A parameter value as plain YAML data (arrays as lists)."""
    if isinstance(value, (str, bool, int, float)) or value is None:
        return value
    return [_plain(v) for v in value]


def main(args: list[str] | None = None) -> int:
    """Console entry point: record until SIGINT/SIGTERM, then finalize the bag (destroying the
    node closes it). Both signals stop the spin through rclpy's context shutdown, never by an
    exception raised in the middle of a write."""
    return run_node("bag_recorder", BagRecorder, (BagWriterError, ValueError, ParameterException), args,
                    error_label="error")


if __name__ == "__main__":
    sys.exit(main())
