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

from rclpy.node import Node

__all__ = ["inbox_node"]


def inbox_node(owner: Node) -> Node:
    """A hidden, never-spun node in ``owner``'s context and namespace (see the module docstring)."""
    return Node(f"_{owner.get_name()}_inbox", context=owner.context, namespace=owner.get_namespace(),
                use_global_arguments=False, enable_rosout=False, start_parameter_services=False,
                parameter_overrides=[])
