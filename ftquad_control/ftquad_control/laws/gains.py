"""Linear auxiliary controllers for the integrator chains, set by closed-loop poles."""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from ftquad_sim.vehicle import ParameterError

__all__ = ["chain_gains", "Gains"]


def chain_gains(poles: Sequence[float], field: str) -> np.ndarray:
    """Gains k_0..k_{n−1} so that e⁽ⁿ⁾ = −Σ k_i e⁽ⁱ⁾ has the given real poles (1/s).

    Raises ParameterError naming ``field`` unless every pole is real, finite and < 0.
    """
    try:
        p = np.asarray(poles, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{field}: expected a list of negative numbers (1/s), got {poles!r}") from None
    if p.ndim != 1 or not np.all(np.isfinite(p)) or not np.all(p < 0):
        raise ParameterError(f"{field}: every pole must be a finite number < 0 (1/s), got {list(np.atleast_1d(p))}")
    coefficients = np.real(np.poly(p))  # [1, a_{n-1}, ..., a_0]
    return coefficients[1:][::-1].copy()


@dataclass(frozen=True)
class Gains:
    """Pole sets of the three kinds of chains and the yaw reference of the nominal law.

    Attributes:
        transversal_poles: 4 poles of each ξ chain (α_j to its 3rd derivative), 1/s.
        tangential_poles: 3 poles of the speed-error chain (π̇ − v_d and 2 derivatives), 1/s.
        yaw_poles: 2 poles of the ψ chain (nominal law only), 1/s.
        yaw_reference: ψ held by the nominal law, rad.
        fault_transversal_poles, fault_tangential_poles: the same chains' poles in the three-rotor laws
            (after a failure), 1/s; None: the same as with four rotors, as in the seed.
    """

    transversal_poles: tuple[float, ...] = (-2.0, -2.5, -3.0, -3.5)
    tangential_poles: tuple[float, ...] = (-1.5, -2.0, -2.5)
    yaw_poles: tuple[float, ...] = (-2.0, -3.0)
    yaw_reference: float = 0.0
    fault_transversal_poles: tuple[float, ...] | None = None
    fault_tangential_poles: tuple[float, ...] | None = None

    def __post_init__(self):
        for name, n in (("transversal_poles", 4), ("tangential_poles", 3), ("yaw_poles", 2),
                        ("fault_transversal_poles", 4), ("fault_tangential_poles", 3)):
            value = getattr(self, name)
            if value is None and name.startswith("fault_"):
                continue
            if len(value) != n:
                raise ParameterError(f"controller.{name}: expected {n} poles, got {len(value)}")
            chain_gains(value, f"controller.{name}")
        if not math.isfinite(self.yaw_reference):
            raise ParameterError(f"controller.yaw_reference: must be finite (rad), got {self.yaw_reference}")

    @functools.cached_property
    def transversal(self) -> np.ndarray:
        return chain_gains(self.transversal_poles, "controller.transversal_poles")

    @functools.cached_property
    def tangential(self) -> np.ndarray:
        return chain_gains(self.tangential_poles, "controller.tangential_poles")

    @functools.cached_property
    def yaw(self) -> np.ndarray:
        return chain_gains(self.yaw_poles, "controller.yaw_poles")

    @functools.cached_property
    def fault_transversal(self) -> np.ndarray:
        """The transversal gains of the three-rotor laws (``transversal`` unless fault poles are set)."""
        poles = self.fault_transversal_poles
        return self.transversal if poles is None else chain_gains(poles, "controller.fault_transversal_poles")

    @functools.cached_property
    def fault_tangential(self) -> np.ndarray:
        """The tangential gains of the three-rotor laws (``tangential`` unless fault poles are set)."""
        poles = self.fault_tangential_poles
        return self.tangential if poles is None else chain_gains(poles, "controller.fault_tangential_poles")

    def after_failure(self) -> Gains:
        """The gains a three-rotor law flies with: the fault poles as its transversal and tangential poles."""
        return Gains(
            transversal_poles=self.fault_transversal_poles or self.transversal_poles,
            tangential_poles=self.fault_tangential_poles or self.tangential_poles,
            yaw_poles=self.yaw_poles,
            yaw_reference=self.yaw_reference,
        )

    @classmethod
    def from_params(cls, params: Mapping) -> Gains:
        kwargs = {}
        for name in ("transversal_poles", "tangential_poles", "yaw_poles", "fault_transversal_poles",
                     "fault_tangential_poles"):
            key = f"controller.{name}"
            if key in params:
                value = params[key]
                if not isinstance(value, (list, tuple)) or not all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
                ):
                    raise ParameterError(f"{key}: expected a list of negative numbers (1/s), got {value!r}")
                kwargs[name] = tuple(float(v) for v in value)
        if "controller.yaw_reference" in params:
            value = params["controller.yaw_reference"]
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ParameterError(f"controller.yaw_reference: expected a finite number (rad), got {value!r}")
            kwargs["yaw_reference"] = float(value)
        return cls(**kwargs)
