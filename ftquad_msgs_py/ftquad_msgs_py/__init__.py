"""ftquad's contract, shared by every node: topics, QoS, frames, converters, parameters, bags.

``topics`` names every topic (``TOPICS``, ``markdown_table()``), ``records`` holds the plain
records carried as diagnostic key-values, ``converters`` turns core arrays into messages and back.
``param_schema`` is every node parameter (keys, types, ranges, descriptors, runtime guard),
``params_yaml`` and ``params_file`` read params files as ROS 2 Jazzy does, and ``bag`` writes,
reads, loads, records and plays MCAP bags of these topics.
"""

from .node_main import make_executor, run_node, spin_slice
from .queues import handle_newest, pop_due, take_pending
from .records import (
    ControllerStatusRecord,
    DiagnosisRecord,
    FaultStatusRecord,
    RotorHealthRecord,
    SimStatusRecord,
)
from .topics import BODY_FRAME, LATCHED_QOS, ROTOR_NAMES, STREAM_QOS, TOPICS, WORLD_FRAME, markdown_table, topic

__all__ = [
    "BODY_FRAME",
    "WORLD_FRAME",
    "ROTOR_NAMES",
    "TOPICS",
    "STREAM_QOS",
    "LATCHED_QOS",
    "topic",
    "markdown_table",
    "RotorHealthRecord",
    "DiagnosisRecord",
    "FaultStatusRecord",
    "ControllerStatusRecord",
    "SimStatusRecord",
    "make_executor",
    "run_node",
    "spin_slice",
    "take_pending",
    "handle_newest",
    "pop_due",
]
