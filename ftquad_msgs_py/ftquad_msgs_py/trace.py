"""Opt-in timing trace of the per-tick exchange, for ``bench/bench_paced.py``: where a tick's time goes.

With ``FTQUAD_TRACE_DIR`` set, a node records ``(event, stamp_ns, wall_ns)`` per tick with
``time.monotonic_ns()`` (CLOCK_MONOTONIC, the same clock in every process of the machine) and
writes them to ``<dir>/<node>_<pid>.npy`` at exit; unset (the default) every call is a no-op
costing one attribute test. Events are small integers (``EVENTS``) so a record is three int64.
"""

from __future__ import annotations

import atexit
import os
import time

import numpy as np

__all__ = ["EVENTS", "Tracer", "tracer"]

#: Event codes: what happened to the message of tick ``stamp``.
EVENTS = {
    "odom_sent": 0,  # plant: odometry of the tick published
    "odom_in": 1,  # follower / fault manager: odometry callback entered
    "cmd_sent": 2,  # follower: rotor command published
    "cmd_in": 3,  # plant: rotor command taken (callback or at a deadline)
    "deadline": 4,  # plant: the tick's step taken (paced: at its deadline); stamp = the tick stepped
    "late": 5,  # plant: that step held an older command
    "diag_sent": 6,  # fault manager: diagnosis published
    "diag_in": 7,  # follower: diagnosis received
    "step_start": 8,  # follower: law step started
}


class Tracer:
    """Collects events in memory; ``enabled`` is False unless ``FTQUAD_TRACE_DIR`` is set."""

    def __init__(self, node: str, directory: str | None = None):
        self.directory = directory if directory is not None else os.environ.get("FTQUAD_TRACE_DIR")
        self.enabled = bool(self.directory)
        self.node = node
        self._rows: list[tuple[int, int, int]] = []
        if self.enabled:
            atexit.register(self.dump)

    def __call__(self, event: str, stamp: int) -> None:
        if self.enabled:
            self._rows.append((EVENTS[event], stamp, time.monotonic_ns()))

    def dump(self) -> str | None:
        if not self.enabled or not self._rows:
            return None
        os.makedirs(self.directory, exist_ok=True)
        path = os.path.join(self.directory, f"{self.node}_{os.getpid()}.npy")
        np.save(path, np.asarray(self._rows, dtype=np.int64))
        self._rows = []
        return path


def tracer(node: str) -> Tracer:
    """The tracer of ``node`` (disabled unless ``FTQUAD_TRACE_DIR`` is set)."""
    return Tracer(node)
