"""Helpers shared by the command-line tools: ``--set key=value`` overrides and error reporting."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

import yaml

__all__ = ["parse_overrides", "fail"]


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``["sim.duration=10", "path.type=circle"]`` → {"sim.duration": 10, "path.type": "circle"} (YAML values)."""
    out: dict[str, Any] = {}
    for item in items or ():
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--set {item!r}: expected KEY=VALUE, e.g. --set sim.duration=10")
        try:
            out[key.strip()] = yaml.safe_load(text)
        except yaml.YAMLError:
            raise ValueError(f"--set {item!r}: the value is not valid YAML") from None
    return out


def fail(message: str, code: int = 2) -> int:
    """Print an expected error for a user (no traceback) and return the exit code."""
    print(f"error: {message}", file=sys.stderr)
    return code
