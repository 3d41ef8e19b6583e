"""The ``main`` shared by the ftquad nodes: init, build the node, spin, clean up.

Every node executable accepts, before ``--ros-args``, ``--executor single`` (default: rclpy's
``SingleThreadedExecutor``) or ``--executor events`` (rclpy's experimental C++
``EventsExecutor``, about twice as fast per callback; the environment variable
``FTQUAD_EXECUTOR`` sets the default). A node whose parameters are invalid prints the reason
and exits with status 2.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable

__all__ = ["EXECUTORS", "make_executor", "run_node"]

EXECUTORS = ("single", "events")


def make_executor(kind: str | None = None, context=None):
    """An executor by name ("single" or "events"; None: ``$FTQUAD_EXECUTOR`` or "single")."""
    kind = kind or os.environ.get("FTQUAD_EXECUTOR") or "single"
    if kind not in EXECUTORS:
        raise ValueError(f"executor: expected one of {', '.join(EXECUTORS)}, got {kind!r}")
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        # It calls faulthandler.enable(), which needs a real stderr (pytest's capture has none).
        saved = sys.stderr
        try:
            sys.stderr.fileno()
        except (AttributeError, OSError, ValueError):
            sys.stderr = sys.__stderr__
        try:
            return EventsExecutor(context=context)
        finally:
            sys.stderr = saved
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor(context=context)


def run_node(name: str, factory: Callable[[], object], parameter_error: type[Exception],
             args: list[str] | None = None, done: Callable[[object], bool] | None = None,
             exit_code: Callable[[object], int] | None = None) -> int:
    """Run one node until Ctrl-C / SIGTERM (or until ``done(node)``); return the exit status.

    Args:
        name: executable name, for messages.
        factory: builds the node (after ``rclpy.init``).
        parameter_error: the exception type meaning "invalid parameters" (exit status 2).
        args: command line (default ``sys.argv``).
        done: optional predicate; the node is spun until it holds.
        exit_code: status when ``done`` ended the spin (default 0).
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.utilities import remove_ros_args

    argv = list(sys.argv if args is None else args)
    parser = argparse.ArgumentParser(prog=name, description=f"ftquad {name} node (ROS 2 arguments after --ros-args)")
    parser.add_argument("--executor", choices=EXECUTORS, default=None,
                        help="single (SingleThreadedExecutor, default) or events (EventsExecutor)")
    own = parser.parse_args(remove_ros_args(args=argv)[1:])
    rclpy.init(args=argv)
    node = None
    code = 0
    executor = None
    try:
        executor = make_executor(own.executor)
        node = factory()
        executor.add_node(node)
        # spin_once in a loop rather than spin(): the EventsExecutor's spin() of this rclpy
        # does not return on SIGINT and never ran callbacks in a separate process.
        while rclpy.ok() and not (done is not None and done(node)):
            executor.spin_once(timeout_sec=0.1)
        if done is not None and rclpy.ok():
            deadline = time.monotonic() + 0.5  # let latched messages reach late subscribers
            while rclpy.ok() and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.05)
            code = exit_code(node) if exit_code else 0
    except parameter_error as exc:
        print(f"{name}: invalid parameters: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if executor is not None:
            try:
                executor.shutdown()
            except Exception:  # noqa: BLE001 - shutting down anyway
                pass
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
