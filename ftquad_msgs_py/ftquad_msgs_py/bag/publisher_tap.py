"""Recording the publishers of this process as they publish, without a DDS subscription (issue 13).

rclpy has no intra-process delivery: a recorder in the same process as the nodes still receives
every sample through DDS (the publisher hands a copy to one more reader, and the recorder takes
it back as Python bytes with an info dict), which cost an in-process lockstep run about a tenth
of its speed. A :class:`PublisherTap` wraps the ``publish`` of chosen publishers instead: a
sample is published as before (every subscriber still gets it through DDS) and its CDR bytes are
appended, with their log time, to a list the recorder takes in batches.

Log times are what the recorder's DDS path gives: in sim time, a ``/clock`` sample's own time,
and for any other sample the time of the newest ``/clock`` published before it (0 before the
first; with ``/clock`` tapped too, as a run's recorder does); in system time, the wall time of
the publish. Each tapped ``/clock`` also gives ``(system time, sim time)``, so samples that still
come through DDS (rare topics) get their log times from the same clock.

The tap is for a process that composes its nodes itself (``ftquad_run`` in one process): only
the publishers it is given are recorded on a tapped topic. ``foreign_publishers`` counts the
others the graph shows, so the recorder can say so.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Iterable

__all__ = ["PublisherTap", "clock_ns"]


def clock_ns(data: bytes) -> int:
    """The time of a rosgraph_msgs/Clock sample's CDR bytes, ns (0 if unreadable)."""
    if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
        return 0
    sec, nanosec = struct.unpack_from("<iI" if data[1] else ">iI", data, 4)
    return sec * 1_000_000_000 + nanosec


class PublisherTap:
    """Records what the tapped publishers publish: ``(topic, CDR bytes, log time ns)``.

    :param sim_time: log times in sim time (from the tapped ``/clock``) rather than system time
    """

    def __init__(self, sim_time: bool) -> None:
        self.sim_time = sim_time
        self.samples: list[tuple[str, bytes, int]] = []
        #: (system time ns, sim time ns) of every tapped /clock since the last take()
        self.clock_marks: list[tuple[int, int]] = []
        self.publishers: dict[str, list] = {}  # topic → the publishers tapped on it
        self._sim_now = 0

    @property
    def topics(self) -> list[str]:
        return list(self.publishers)

    @staticmethod
    def tapped(publisher) -> bool:
        """Whether ``publisher`` is tapped (by this or another PublisherTap): its samples are
        recorded as it publishes them, without a subscription."""
        return getattr(publisher, "_ftquad_tapped", False)

    def install(self, nodes: Iterable, topics: Iterable[str]) -> list[str]:
        """Tap every publisher of ``nodes`` on one of ``topics`` (not one tapped already); returns
        the topics tapped."""
        wanted = set(topics)
        for node in nodes:
            for publisher in node.publishers:
                name = publisher.topic_name
                if name in wanted and not self.tapped(publisher):
                    self._wrap(publisher, name)
                    self.publishers.setdefault(name, []).append(publisher)
        return self.topics

    def _wrap(self, publisher, topic: str) -> None:
        from rclpy.serialization import serialize_message

        publish = publisher.publish
        append = self.samples.append
        sim_time = self.sim_time
        if topic == "/clock":
            marks = self.clock_marks.append

            def tapped(msg) -> None:
                publish(msg)
                data = msg if msg.__class__ is bytes else serialize_message(msg)
                now = clock_ns(data)
                self._sim_now = now
                marks((time.time_ns(), now))
                append((topic, data, now if sim_time else time.time_ns()))
        elif sim_time:
            def tapped(msg) -> None:
                publish(msg)
                append((topic, msg if msg.__class__ is bytes else serialize_message(msg), self._sim_now))
        else:
            def tapped(msg) -> None:
                publish(msg)
                append((topic, msg if msg.__class__ is bytes else serialize_message(msg), time.time_ns()))
        publisher.publish = tapped
        publisher._ftquad_tapped = True

    def uninstall(self) -> None:
        """Give the tapped publishers their own ``publish`` back (what waits stays for take())."""
        for publishers in self.publishers.values():
            for publisher in publishers:
                del publisher.publish, publisher._ftquad_tapped
        self.publishers = {}

    def take(self) -> tuple[list[tuple[str, bytes, int]], list[tuple[int, int]]]:
        """The samples and /clock marks since the last take, oldest first."""
        n, m = len(self.samples), len(self.clock_marks)
        samples, marks = self.samples[:n], self.clock_marks[:m]
        del self.samples[:n], self.clock_marks[:m]
        return samples, marks

    def foreign_publishers(self, node, topic: str) -> int:
        """Publishers of ``topic`` in the graph (as ``node`` sees it) that are not tapped."""
        return max(0, node.count_publishers(topic) - len(self.publishers.get(topic, ())))
