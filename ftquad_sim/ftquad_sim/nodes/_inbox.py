"""An inbox: a hidden node that no executor spins, for subscriptions a node drains itself.

A subscription on a spun node costs a callback per message, and a wake-up of the process when the
message arrives while it sleeps. For a per-tick stream the node only needs at the moment it does
something else (the plant reads the follower's status when the tick's command arrives, the paced
fault manager the commands when it processes a state), the messages can instead wait in the
subscription's queue and be taken in one go (:func:`ftquad_msgs_py.take_pending`): the same
messages, no wake-up of their own (issue 13).

The inbox node is named ``_<owner>_inbox``: hidden from ``ros2 node list`` (leading underscore),
and it takes no command-line arguments (a ``-r __node:=...`` remap meant for its owner would
otherwise rename it too). The owner destroys it with itself.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from rclpy.node import Node

__all__ = ["POLL_BUDGET", "inbox_node", "poll"]


def inbox_node(owner: Node) -> Node:
    """A hidden, never-spun node in ``owner``'s context and namespace (see the module docstring)."""
    return Node(f"_{owner.get_name()}_inbox", context=owner.context, namespace=owner.get_namespace(),
                use_global_arguments=False, enable_rosout=False, start_parameter_services=False,
                parameter_overrides=[])


#: How long a callback polls an inbox for a message it needs now (see :func:`poll`), s of wall time.
POLL_BUDGET = 0.020
POLL_INTERVAL = 0.0001


def poll(take: Callable[[], None], done: Callable[[], bool], budget: float = POLL_BUDGET,
         interval: float = POLL_INTERVAL) -> bool:
    """Call ``take`` (read the inbox) until ``done()``, sleeping ``interval`` s between tries, for at
    most ``budget`` s; True if done. For the rare message that arrives just after the one that needs
    it (sent before it by another process): no timer (the EventsExecutor's timer cancel and reset
    have known bugs), and past the budget the caller's watchdog or the plant's resend reads the inbox
    again, so waiting longer only costs time, never a tick."""
    deadline = time.monotonic() + budget
    while True:
        take()
        if done():
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(interval)
