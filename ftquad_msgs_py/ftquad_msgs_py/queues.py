"""Drop stale work: take every message already waiting in a subscription's queue at once.

An rclpy executor hands a subscription's callback one message per wait of the executor. A node
that answers a stream more slowly than it arrives (a paced plant whose follower cannot keep up,
a follower slowed by the machine) then works through a backlog of up to the subscription's depth
(1000 samples, 2 s at 2 ms ticks) in arrival order: every answer is as late as the backlog is
long, and since each wait takes one message again, the backlog never drains. A real-time
consumer instead calls :func:`take_pending` from its callback, gets the rest of the backlog in
the same call, and acts on the newest sample only.

The streams keep their depth (late observers and lockstep need every sample): the consumer, not
the QoS, decides what is stale. Works with rclpy's SingleThreadedExecutor and EventsExecutor (an
event whose message was taken here finds the queue empty and is skipped).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.exceptions import InvalidHandle

__all__ = ["take_pending", "handle_newest", "pop_due"]


def take_pending(subscription: Any, limit: int = 10_000,
                 convert: Callable[[Any], Any] | None = None) -> list[Any]:
    """The messages waiting in ``subscription``'s queue, oldest first (taken: the executor will not
    deliver them again). Empty if none is waiting or the subscription was destroyed.

    Args:
        subscription: an ``rclpy.subscription.Subscription`` (a raw one gives bytes).
        limit: at most this many messages (a bound on the time spent here, never reached with a
            finite queue depth).
        convert: applied to each message taken (e.g. a raw subscription's bytes to a view); a
            message it maps to None is dropped.
    """
    taken: list[Any] = []
    try:
        with subscription.handle:
            while len(taken) < limit:
                info = subscription.handle.take_message(subscription.msg_type, subscription.raw)
                if info is None:
                    break
                item = info[0] if convert is None else convert(info[0])
                if item is not None:
                    taken.append(item)
    except InvalidHandle:
        pass
    return taken


def handle_newest(first: Any, subscription: Any, handle: Callable[[Any], bool],
                  convert: Callable[[Any], Any] | None = None) -> int:
    """Offer ``first`` and the messages waiting behind it to ``handle``, newest first, until one is
    taken (``handle`` returns True): a refused newest message falls back on the one before it.
    ``convert``: as for :func:`take_pending`, for the messages waiting (``first`` is given converted).

    Returns how many older messages were skipped behind the one taken (0 if none was taken).
    """
    batch = [first, *take_pending(subscription, convert=convert)]
    for i in range(len(batch) - 1, -1, -1):
        if handle(batch[i]):
            return i
    return 0


def pop_due(store: dict[int, Any], stamp: int) -> tuple[int, Any] | None:
    """Events kept by the stamp they are in force from (paced health and diagnosis): the
    ``(stamp, value)`` of the newest one in force at ``stamp``, every one in force removed (later
    ones keep waiting for their tick); None if none is."""
    due = [k for k in store if k <= stamp]
    if not due:
        return None
    newest = max(due)
    value = store[newest]
    for k in due:
        del store[k]
    return newest, value
