"""bag_player: republish a bag's messages with their original timing.

Messages go out in log-time order, spaced as they were recorded (divided by ``rate``), as the
exact stored CDR bytes, on publishers whose QoS is the one the original publishers offered
(reliability and durability, so a latched topic such as the path is latched again). With
``clock`` (the default) the bag's own ``/clock`` messages are republished, so nodes running with
``use_sim_time`` follow the recorded sim time; a bag without ``/clock`` gets one synthesized from
the log times. The player itself paces on the wall clock (steady time).

Parameters (read once at start; read-only afterwards):

- ``bag`` (string, required): bag directory, its metadata.yaml, or one .mcap file
- ``rate`` (float, 1.0): playback speed factor (2.0 = twice as fast), in (0, 1000]
- ``start_offset`` (s, 0.0): skip the first seconds of the bag (log time, from its first message)
- ``topics`` (string[]): topics to play; ``[]`` = all (``/clock`` is always played with ``clock``)
- ``loop`` (bool, false): start over at the end
- ``clock`` (bool, true): publish ``/clock`` from the bag
- ``delay`` (s, 0.5): wall time to wait before the first message (lets subscribers connect)
- ``queue_depth`` (int, 1000): publisher history depth
"""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, ParameterType
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ftquad_msgs_py.bag.reader import BagError, BagReader
from ftquad_msgs_py.bag.recorder_node import _number, import_message_type
from ftquad_msgs_py.node_main import run_node

__all__ = ["BagPlayer", "PlayerConfig", "adapt_offer_qos", "main"]

_CLOCK = "/clock"
_CLOCK_TYPE = "rosgraph_msgs/msg/Clock"


@dataclass
class PlayerConfig:
    """Player settings (see the module doc for each)."""

    bag: str = ""
    rate: float = 1.0
    start_offset: float = 0.0
    topics: tuple[str, ...] = ()
    loop: bool = False
    clock: bool = True
    delay: float = 0.5
    queue_depth: int = 1000

    def __post_init__(self) -> None:
        if not self.bag:
            raise ValueError("bag: no bag given (set the 'bag' parameter to a bag directory or .mcap file)")
        if not 0.0 < self.rate <= 1000.0:
            raise ValueError(f"rate: {self.rate} not in (0, 1000]")
        if self.start_offset < 0:
            raise ValueError(f"start_offset: {self.start_offset} s must be >= 0")
        if not 0.0 <= self.delay <= 3600.0:
            raise ValueError(f"delay: {self.delay} s not in [0, 3600]")
        if not 1 <= self.queue_depth <= 1_000_000:
            raise ValueError(f"queue_depth: {self.queue_depth} not in [1, 1000000]")


def adapt_offer_qos(profiles: list[dict[str, Any]], depth: int) -> QoSProfile:
    """The QoS to offer when replaying (rosbag2's adapt_offer_to_recorded_offers, by the policies
    that decide compatibility): the recorded reliability and durability when all offers agree,
    else reliable + volatile."""
    reliability = {p.get("reliability") for p in profiles}
    durability = {p.get("durability") for p in profiles}
    rel = ReliabilityPolicy.BEST_EFFORT if reliability == {"best_effort"} else ReliabilityPolicy.RELIABLE
    dur = DurabilityPolicy.TRANSIENT_LOCAL if durability == {"transient_local"} else DurabilityPolicy.VOLATILE
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=rel, durability=dur)


class BagPlayer(Node):
    """Plays a bag in a background thread (:meth:`start`); :attr:`finished` is set at the end.

    :param config: settings; ``None`` reads them from the node's parameters
    :raises BagError: missing or unreadable bag; ValueError: bad settings
    """

    def __init__(self, config: PlayerConfig | None = None, node_name: str = "bag_player", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.config = config if config is not None else self._declare_config()
        self.reader = BagReader(self.config.bag)
        for warning in self.reader.warnings:
            self.get_logger().warning(warning)
        wanted = set(self.config.topics) if self.config.topics else set(self.reader.recorded_topics())
        unknown = wanted - set(self.reader.topics)
        if unknown:
            raise BagError(f"bag {self.reader.path} has no topic {', '.join(sorted(unknown))}; "
                           f"topics: {', '.join(self.reader.topics)}")
        self._synthesize_clock = self.config.clock and _CLOCK not in self.reader.topics
        if self.config.clock and _CLOCK in self.reader.topics:
            wanted.add(_CLOCK)
        elif not self.config.clock:
            wanted.discard(_CLOCK)
        self._topic_publishers: dict[str, Any] = {}
        for name in sorted(wanted):
            topic = self.reader.topics[name]
            try:
                msg_type = import_message_type(topic.type)
            except (ImportError, AttributeError):
                self.get_logger().error(f"{name}: message type {topic.type} is not installed; not played")
                continue
            qos = adapt_offer_qos(topic.offered_qos_profiles, self.config.queue_depth)
            self._topic_publishers[name] = self.create_publisher(msg_type, name, qos)
        if self._synthesize_clock:
            clock_type = import_message_type(_CLOCK_TYPE)
            self._clock_type = clock_type
            self._topic_publishers[_CLOCK] = self.create_publisher(
                clock_type, _CLOCK, QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
        self.finished = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.published = 0
        self.error: BaseException | None = None
        self.get_logger().info(
            f"playing {self.reader.path} ({self.reader.message_count} messages) at rate {self.config.rate}"
            f"{', looping' if self.config.loop else ''}; topics: {', '.join(sorted(self._topic_publishers))}")

    def _declare_config(self) -> PlayerConfig:
        d = PlayerConfig.__dataclass_fields__

        def declare(name: str, description: str, **extra):
            if isinstance(d[name].default, float):  # also accept an integer (``-p rate:=2``)
                extra = {"dynamic_typing": True}
            return self.declare_parameter(
                name, d[name].default, ParameterDescriptor(description=description, read_only=True, **extra)).value

        bag = declare("bag", "bag directory, metadata.yaml or .mcap file")
        rate = declare("rate", "playback speed factor, in (0, 1000]")
        offset = declare("start_offset", "skip this much of the bag's start, s (log time)")
        topics = self.declare_parameter(
            "topics", Parameter.Type.STRING_ARRAY,
            ParameterDescriptor(description="topics to play; empty: all", read_only=True,
                                type=ParameterType.PARAMETER_STRING_ARRAY)).value
        loop = declare("loop", "start over at the end")
        clock = declare("clock", "publish /clock from the bag (synthesized from log times if absent)")
        delay = declare("delay", "wait before the first message, s (wall)")
        depth = declare("queue_depth", "publisher history depth",
                        integer_range=[IntegerRange(from_value=1, to_value=1_000_000)])
        return PlayerConfig(bag=str(bag), rate=_number("rate", rate), start_offset=_number("start_offset", offset),
                            topics=tuple(topics or ()), loop=bool(loop), clock=bool(clock),
                            delay=_number("delay", delay), queue_depth=int(depth))

    # -- playback -----------------------------------------------------------------------------

    def start(self) -> None:
        """Start playing in a background thread."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="bag_player", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop playing (returns when the thread has ended)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    def destroy_node(self) -> None:
        self.stop()
        super().destroy_node()

    def _run(self) -> None:
        try:
            if self._stop.wait(self.config.delay):
                return
            while not self._stop.is_set():
                self._play_once()
                if not self.config.loop:
                    break
        except BaseException as exc:  # reported by main()
            self.error = exc
        finally:
            self.finished.set()

    def _sleep_until(self, wall: float) -> bool:
        """Wait until monotonic time ``wall``; False if stopped."""
        while True:
            remaining = wall - time.monotonic()
            if remaining <= 0:
                return not self._stop.is_set()
            if self._stop.wait(min(remaining, 0.1)):
                return False

    def _play_once(self) -> None:
        topics = set(self._topic_publishers) - ({_CLOCK} if self._synthesize_clock else set())
        if self.reader.start_ns is None:
            return
        # Bag time start_ns (the bag's first message + start_offset) is wall time wall0.
        start_ns = self.reader.start_ns + int(round(self.config.start_offset * 1e9))
        wall0 = time.monotonic()
        last_clock = -1
        rate = self.config.rate
        for m in self.reader.messages(topics=topics, log_time_order=True):
            if m.log_time < start_ns:
                continue
            if not self._sleep_until(wall0 + (m.log_time - start_ns) * 1e-9 / rate):
                return
            if self._synthesize_clock and m.log_time != last_clock:
                clock = self._clock_type()
                clock.clock.sec, clock.clock.nanosec = divmod(m.log_time, 1_000_000_000)
                self._topic_publishers[_CLOCK].publish(clock)
                last_clock = m.log_time
            self._topic_publishers[m.topic].publish(m.data)
            self.published += 1


def _started() -> BagPlayer:
    player = BagPlayer()
    player.start()
    return player


def _playback_result(player: BagPlayer) -> int:
    """0, or the playing thread's error re-raised (a BagError is reported by run_node, status 2)."""
    if player.error is not None:
        raise player.error
    return 0


def main(args: list[str] | None = None) -> int:
    """Console entry point: play the bag, exit at its end (or on SIGINT/SIGTERM; destroying the
    node stops the playing thread)."""
    return run_node("bag_player", _started, (BagError, ValueError, ParameterException), args,
                    done=lambda player: player.finished.is_set(), exit_code=_playback_result, error_label="error")


if __name__ == "__main__":
    sys.exit(main())
