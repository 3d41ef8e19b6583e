"""Rotor actuators: thrust limits, health (partial or total loss) and first-order motor lag."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .vehicle import ParameterError

__all__ = ["RotorParams", "saturate"]


@dataclass(frozen=True)
class RotorParams:
    """Per-rotor actuator limits.

    Attributes:
        thrust_min: lowest thrust a rotor produces, N (−inf allowed: unbounded, as in the seed).
        thrust_max: highest thrust, N (+inf allowed).
        time_constant: first-order motor lag τ_m, s (0: the rotor follows its command instantly).
    """

    thrust_min: float = -math.inf
    thrust_max: float = math.inf
    time_constant: float = 0.0

    def __post_init__(self):
        for name in ("thrust_min", "thrust_max", "time_constant"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
                raise ParameterError(f"rotors.{name}: expected a number, got {value!r}")
        if not self.thrust_min < self.thrust_max:
            raise ParameterError(
                f"rotors.thrust_min/thrust_max: need thrust_min < thrust_max, got "
                f"[{self.thrust_min}, {self.thrust_max}] N"
            )
        if not (0.0 <= self.time_constant < math.inf):
            raise ParameterError(f"rotors.time_constant: must be in [0, inf) s, got {self.time_constant!r}")

    @property
    def bounded(self) -> bool:
        return math.isfinite(self.thrust_min) or math.isfinite(self.thrust_max)

    @classmethod
    def from_params(cls, params: Mapping) -> RotorParams:
        """From ``rotors.thrust_min``, ``rotors.thrust_max`` (null or ±inf: unbounded), ``rotors.time_constant``."""

        def number(key: str, default: float) -> float:
            value = params.get(key, default)
            if value is None or (isinstance(value, str) and value.strip().lower() in ("inf", "+inf", "-inf", "")):
                if isinstance(value, str) and value.strip().startswith("-"):
                    return -math.inf
                return default
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f"{key}: expected a number (N or s), got {value!r}")
            return float(value)

        return cls(
            thrust_min=number("rotors.thrust_min", -math.inf),
            thrust_max=number("rotors.thrust_max", math.inf),
            time_constant=number("rotors.time_constant", 0.0),
        )


def saturate(command: np.ndarray, rotors: RotorParams) -> tuple[np.ndarray, np.ndarray]:
    """Clip rotor thrust commands (..., 4) to [thrust_min, thrust_max].

    Returns the clipped commands and a boolean mask (..., 4) of the entries that were clipped,
    so callers count saturation instead of hiding it.
    """
    clipped = np.clip(command, rotors.thrust_min, rotors.thrust_max)
    return clipped, clipped != command
