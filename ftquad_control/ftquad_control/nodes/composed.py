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

import sys

from ftquad_msgs_py.node_main import run_node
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
    """As :func:`ftquad_msgs_py.run_node` (signals, exit status, shutdown watchdog), for the two nodes."""
    return run_node(NAME, build_nodes, RosParameterError, args=args,
                    description="ftquad fault_manager + path_follower in one process")


if __name__ == "__main__":
    sys.exit(main())
