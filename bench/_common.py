"""Shared helpers of the bench scripts: timing, machine notes, printing a figure with its command.

Every script prints each figure as

    FIGURE  <name>: <value> <unit>  (target <target>: met / NOT met)
        reproduce: <command>

Timings take the best of several repeats (the least-disturbed run on a noisy machine), and every
ratio is measured inside one script run, interleaving the two sides.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def command(script: str, *args: str) -> str:
    """The shell command that reproduces a figure (from the repository root)."""
    return " ".join([".venv/bin/python", f"bench/{script}", *args])


def machine() -> str:
    load = os.getloadavg()
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        cores = os.cpu_count()
    return (f"{platform.processor() or platform.machine()}, {cores} cores, python {sys.version.split()[0]}, "
            f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")


def header(title: str) -> None:
    print(f"# {title}")
    print(f"#   machine: {machine()}")
    print(f"#   {time.strftime('%Y-%m-%d %H:%M:%S')}")


def figure(name: str, value: float, unit: str, target: str | None = None, met: bool | None = None,
           reproduce: str | None = None, note: str | None = None) -> None:
    status = ""
    if target is not None:
        status = f"  (target {target}: {'met' if met else 'NOT met'})"
    print(f"FIGURE  {name}: {value:.4g} {unit}{status}")
    if note:
        print(f"    {note}")
    if reproduce:
        print(f"    reproduce: {reproduce}")


def best_time(fn: Callable[[], object], repeats: int = 5, min_time: float = 0.2) -> tuple[float, int]:
    """(seconds per call, calls per repeat): the best of ``repeats`` loops of ≈ min_time each."""
    fn()
    calls, elapsed = 1, 0.0
    while elapsed < min_time / 4 and calls < 1 << 22:  # calibrate the loop length
        calls *= 2
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        elapsed = time.perf_counter() - start
    calls = max(1, int(calls * min_time / max(elapsed, 1e-9)))
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - start) / calls)
    return best, calls


def ros_environment() -> None:
    """Loopback discovery, a private domain and a writable log dir, unless the caller set them."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", "91")
    os.environ.setdefault("ROS_LOG_DIR", str(ROOT / "runs" / "ros_logs"))
    Path(os.environ["ROS_LOG_DIR"]).mkdir(parents=True, exist_ok=True)
