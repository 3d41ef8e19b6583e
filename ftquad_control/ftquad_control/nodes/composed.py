"""``ftquad_nodes``: the fault manager and the path follower in one process, one executor.

The same two nodes as ``ros2 run ftquad_control path_follower`` and ``ros2 run ftquad_sim
fault_manager`` (same names, topics, services, parameters and results: a lockstep run is bit for
bit the same), spun by one executor. A tick then wakes two processes instead of three: the
plant's odometry wakes this one once, and the diagnosis reaches the follower inside it (issue 13,
the real-time loop; on a 2-core machine every process woken per tick counts).

    ros2 run ftquad_control ftquad_nodes --ros-args --params-file config/paper.yaml
    ros2 launch ftquad_control ftquad.launch.py params_file:=... composed:=true

Both nodes read the same command line: do not rename them with ``-r __node:=...`` (that would give
both the same name); ``--executor events|single`` as for every node. It runs until Ctrl-C / SIGTERM
(exit status 0), or exits with status 2 if the parameters are invalid.
"""

from __future__ import annotations

import argparse
import atexit
import signal
import sys

from ftquad_msgs_py.node_main import (
    EXECUTORS,
    _arm_shutdown_watchdog,
    _disarm_shutdown_watchdog,
    _StopRequest,
    make_executor,
)
from ftquad_msgs_py.param_schema import RosParameterError

__all__ = ["NAME", "build_nodes", "main"]

NAME = "ftquad_nodes"


def build_nodes(**kwargs) -> list:
    """The path follower and the fault manager, built with the same keyword arguments. The follower
    first, so its odometry reader is the older one (a paced follower's command is on the tick's
    critical path, the fault manager's events are not; which reader the middleware serves first is
    its business); on a cold cache it compiles its kernels for a minute, and says so (the plant waits)."""
    from ftquad_sim.nodes.fault_manager_node import FaultManagerNode

    from ftquad_control.nodes.path_follower_node import PathFollowerNode

    nodes = [PathFollowerNode(**kwargs)]
    try:
        nodes.append(FaultManagerNode(**kwargs))
    except BaseException:
        nodes[0].destroy_node()
        raise
    return nodes


def main(args: list[str] | None = None) -> int:
    """As :func:`ftquad_msgs_py.run_node` (signals, exit status, shutdown watchdog), for two nodes."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.utilities import remove_ros_args

    argv = list(sys.argv if args is None else args)
    parser = argparse.ArgumentParser(prog=NAME, description="ftquad fault_manager + path_follower in one process "
                                                            "(ROS 2 arguments after --ros-args)")
    parser.add_argument("--executor", choices=EXECUTORS, default=None,
                        help="events (EventsExecutor, default) or single (SingleThreadedExecutor)")
    own = parser.parse_args(remove_ros_args(args=argv)[1:])
    stop = _StopRequest()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, stop.on_signal)
    rclpy.init(args=argv)
    nodes: list = []
    code = 0
    executor = None
    try:
        executor = make_executor(own.executor)
        nodes = build_nodes()
        for node in nodes:
            executor.add_node(node)
        stop.spinning = True
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except RosParameterError as exc:
        print(f"{NAME}: invalid parameters: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok() and not stop.requested:
            raise
    finally:
        failing = sys.exc_info()[0] not in (None, KeyboardInterrupt, ExternalShutdownException)
        status = 1 if failing else code
        _arm_shutdown_watchdog(status)
        if executor is not None:
            try:
                executor.shutdown()
            except Exception:  # noqa: BLE001 - shutting down anyway
                pass
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
        _disarm_shutdown_watchdog()
        atexit.register(_arm_shutdown_watchdog, status)
    return code


if __name__ == "__main__":
    sys.exit(main())
