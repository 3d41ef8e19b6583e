"""Helpers shared by the command-line tools: ``--set key=value`` overrides and error reporting."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

__all__ = ["parse_overrides", "fail"]


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``["sim.duration=1e6", "path.type=circle"]`` → ``{"sim.duration": 1000000.0, "path.type": "circle"}``.

    Each value is read as ROS reads ``-p KEY:=VALUE`` (:func:`ftquad_control.scenario.parse_override`:
    ``1e6`` is a double, ``[1, 2]`` an integer list); keys must be scenario parameters. Raises
    ScenarioError (a ValueError) naming the item.
    """
    from ftquad_control.scenario import parse_override

    out: dict[str, Any] = {}
    for item in items or ():
        key, value = parse_override(item)
        out[key] = value
    return out


def fail(message: str, code: int = 2) -> int:
    """Print an expected error for a user (no traceback) and return the exit code."""
    print(f"error: {message}", file=sys.stderr)
    return code
