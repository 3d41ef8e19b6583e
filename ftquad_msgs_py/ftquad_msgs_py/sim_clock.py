"""A node's sim time taken from the stamps it is given, instead of from rclpy's ``/clock`` reader.

With ``use_sim_time`` rclpy subscribes every node to ``/clock`` and runs a Python callback per
sample to set the node's clock. The plant publishes ``/clock`` once per control tick, right after
that tick's odometry with the same stamp, so a node that takes every odometry already knows the
time ``/clock`` would tell it; the extra reader costs the plant one more delivery and the node one
more callback per tick (bench/bench_protocol.py). :class:`StampClock` drops that reader and sets
the node's clock from the stamps the node hands it. ``/clock`` itself is unchanged for everyone
else (``ros2 bag record``, RViz, any other use_sim_time node).

It reaches into rclpy's ``TimeSource`` (``Node._time_source``: ``_clock_sub``,
``_associated_clocks``, ``_last_time_set``, as laid out in Jazzy). If that layout differs, it
leaves rclpy's subscription in place and does nothing: the node is then as fast as before, never
wrong. If ``use_sim_time`` is switched on again at run time, rclpy subscribes anew and both set the
same time.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from rclpy.clock_type import ClockType
from rclpy.time import Time

if TYPE_CHECKING:
    from rclpy.node import Node

__all__ = ["StampClock"]


class StampClock:
    """Set a use_sim_time node's clocks from stamps (ns of sim time) instead of ``/clock``.

    ``active`` says whether rclpy's ``/clock`` subscription was dropped (False: the node was not
    in sim time, or rclpy's time source is not laid out as expected; :meth:`advance` then does
    nothing and rclpy keeps setting the clock)."""

    def __init__(self, node: Node) -> None:
        source = getattr(node, "_time_source", None)
        subscription = getattr(source, "_clock_sub", None)
        clocks = getattr(source, "_associated_clocks", None)
        self.active = (subscription is not None and isinstance(clocks, set)
                       and hasattr(source, "_last_time_set"))
        self._source = source if self.active else None
        if self.active:
            node.destroy_subscription(subscription)
            source._clock_sub = None

    def advance(self, ns: int) -> None:
        """The node's time is now ``ns`` (sim time, ns), as a ``/clock`` sample of it would set it."""
        source = self._source
        if source is None:
            return
        now = Time(nanoseconds=ns, clock_type=ClockType.ROS_TIME)
        source._last_time_set = now  # what rclpy hands a clock attached later
        for clock in source._associated_clocks:
            clock.set_ros_time_override(now)
