"""Vehicle parameters of the seed's quadrotor model (eq. 1) and rotor mixing constants (eq. 2)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields

import numpy as np

__all__ = ["VehicleParams", "ParameterError"]


class ParameterError(ValueError):
    """A parameter outside its accepted range; the message names the field and the range."""


@dataclass(frozen=True)
class VehicleParams:
    """Rigid-body, drag and rotor-geometry constants.

    Defaults are the seed's Section VII vehicle; the drag and yaw-torque constants the seed does
    not give are chosen in ``config/paper.yaml`` and documented in the README.

    Attributes:
        mass: m, kg.
        inertia_x, inertia_y, inertia_z: principal moments I_x, I_y, I_z, kg·m².
        arm_length: l, centre of mass to each rotor, m.
        drag_thrust_ratio: d, rotor yaw torque per unit thrust, m (N·m per N).
        translational_drag: k_t, linear drag force per velocity, N·s/m.
        rotational_drag: k_r, linear drag torque per body rate, N·m·s/rad.
        gravity: g, m/s² (world NED: gravity along +z).
    """

    mass: float = 4.493
    inertia_x: float = 0.177
    inertia_y: float = 0.177
    inertia_z: float = 0.344
    arm_length: float = 0.1
    drag_thrust_ratio: float = 0.016
    translational_drag: float = 0.12
    rotational_drag: float = 0.074
    gravity: float = 9.8

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f"vehicle.{f.name}: expected a number, got {value!r}")
            if not math.isfinite(value):
                raise ParameterError(f"vehicle.{f.name}: must be finite, got {value!r}")
            lower_inclusive = f.name in ("translational_drag", "rotational_drag")
            if value < 0 or (value == 0 and not lower_inclusive):
                bound = "≥ 0" if lower_inclusive else "> 0"
                raise ParameterError(f"vehicle.{f.name}: must be {bound}, got {value!r}")
        ix, iy, iz = self.inertia_x, self.inertia_y, self.inertia_z
        for name, own, others in (("inertia_x", ix, iy + iz), ("inertia_y", iy, ix + iz), ("inertia_z", iz, ix + iy)):
            if own > others:
                raise ParameterError(
                    f"vehicle.inertia_*: ({ix}, {iy}, {iz}) kg·m² violate the triangle inequality of a rigid body "
                    f"({name} must be ≤ the sum of the other two, {others:.6g} kg·m²)"
                )

    @property
    def inertia(self) -> np.ndarray:
        """diag(I_x, I_y, I_z) as a vector, kg·m²."""
        return np.array([self.inertia_x, self.inertia_y, self.inertia_z])

    @property
    def hover_thrust(self) -> float:
        """Total thrust m·g that balances gravity, N."""
        return self.mass * self.gravity

    @classmethod
    def from_params(cls, params: Mapping) -> VehicleParams:
        """From flattened params ``vehicle.<field>``; missing fields keep their defaults."""
        kwargs = {}
        for f in fields(cls):
            key = f"vehicle.{f.name}"
            if key in params:
                value = params[key]
                if isinstance(value, int) and not isinstance(value, bool):
                    value = float(value)
                kwargs[f.name] = value
        return cls(**kwargs)
