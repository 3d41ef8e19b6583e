"""Rotor mixing of the seed's eq. (2) and its reduced forms with one rotor failed (eq. 3).

Wrench order is (τf, τp, τq, τr): total thrust (N) along −z_body and body torques (N·m) about
x, y, z (FRD). Rotor numbering as the seed: M1, M3 spin one way, M2, M4 the other; in FRD M3 sits
at +x, M1 at −x, M2 at +y, M4 at −y, so

    τf = f1 + f2 + f3 + f4,  τp = l (f4 − f2),  τq = l (f3 − f1),  τr = d (f1 − f2 + f3 − f4).

With rotor i failed only three of the four wrench components can be chosen; the fourth is a
fixed linear function of the others (:class:`TorqueMap`). For M2 this is the seed's
τp = l f4 = (l/2)(τf − τr/d).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .vehicle import ParameterError, VehicleParams

__all__ = ["ROTOR_NAMES", "mixer_matrix", "wrench_from_thrusts", "thrusts_from_wrench", "TorqueMap"]

ROTOR_NAMES = ("m1", "m2", "m3", "m4")
TORQUE_NAMES = ("tau_p", "tau_q", "tau_r")


def mixer_matrix(vehicle: VehicleParams) -> np.ndarray:
    """The 4×4 matrix M of eq. (2): wrench = M @ f."""
    arm, d = vehicle.arm_length, vehicle.drag_thrust_ratio
    return np.array(
        [
            [1.0, 1.0, 1.0, 1.0],
            [0.0, -arm, 0.0, arm],
            [-arm, 0.0, arm, 0.0],
            [d, -d, d, -d],
        ]
    )


def wrench_from_thrusts(thrusts: np.ndarray, vehicle: VehicleParams) -> np.ndarray:
    """Wrench (τf, τp, τq, τr) from rotor thrusts f (N), shape (..., 4) → (..., 4)."""
    return np.asarray(thrusts) @ mixer_matrix(vehicle).T


@dataclass(frozen=True)
class TorqueMap:
    """How the body torques depend on the chosen inputs: τ = c·τf + B·w.

    Nominal: w = (τp, τq, τr), c = 0, B = I. Rotor i failed: w = (τa, τr) with τa the torque the
    remaining rotors still set independently (τq for M2/M4, τp for M1/M3), and the third torque
    is the fixed combination in ``c`` and ``B`` (eq. 3 for M2).

    Attributes:
        failed_rotor: 1..4, or None for four healthy rotors.
        c: torque per unit total thrust, shape (3,), m.
        B: torque per unit input, shape (3, k) with k = 3 (nominal) or 2.
        input_indices: which torques (0 = τp, 1 = τq, 2 = τr) the inputs w are.
        thrusts_from_inputs: rotor thrusts per (τf, *w), shape (4, 1 + k); rotor i's row is 0.
    """

    failed_rotor: int | None
    c: np.ndarray
    B: np.ndarray
    input_indices: tuple[int, ...]
    thrusts_from_inputs: np.ndarray

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(TORQUE_NAMES[i] for i in self.input_indices)

    @property
    def dependent_index(self) -> int | None:
        missing = set(range(3)) - set(self.input_indices)
        return missing.pop() if missing else None

    @classmethod
    def build(cls, vehicle: VehicleParams, failed_rotor: int | None = None) -> TorqueMap:
        M = mixer_matrix(vehicle)
        if failed_rotor is None:
            return cls(None, np.zeros(3), np.eye(3), (0, 1, 2), np.linalg.inv(M))
        if failed_rotor not in (1, 2, 3, 4):
            raise ParameterError(f"failed_rotor: expected 1, 2, 3 or 4, got {failed_rotor!r}")
        alive = [i for i in range(4) if i != failed_rotor - 1]
        for independent in (0, 1):  # τp or τq, together with τf and τr
            rows = [0, 1 + independent, 3]
            A = M[np.ix_(rows, alive)]
            if abs(np.linalg.det(A)) > 1e-12:
                break
        else:  # pragma: no cover - impossible for the plus configuration
            raise ParameterError(f"failed_rotor: no invertible three-rotor mixing for M{failed_rotor}")
        A_inv = np.linalg.inv(A)  # alive thrusts from (τf, τa, τr)
        torque_from_inputs = M[1:, alive] @ A_inv  # (3, 3): torques from (τf, τa, τr)
        thrusts = np.zeros((4, 3))
        thrusts[alive] = A_inv
        return cls(
            failed_rotor,
            torque_from_inputs[:, 0].copy(),
            torque_from_inputs[:, 1:].copy(),
            (independent, 2),
            thrusts,
        )

    def torques(self, total_thrust: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Body torques (..., 3), N·m, from τf (...,) and the inputs w (..., k)."""
        return np.asarray(total_thrust)[..., None] * self.c + np.asarray(inputs) @ self.B.T

    def rotor_thrusts(self, total_thrust: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Rotor thrusts (..., 4), N, realizing τf and the inputs w (the failed rotor gets 0)."""
        stacked = np.concatenate([np.asarray(total_thrust)[..., None], np.asarray(inputs)], axis=-1)
        return stacked @ self.thrusts_from_inputs.T


def thrusts_from_wrench(wrench: np.ndarray, vehicle: VehicleParams) -> np.ndarray:
    """Rotor thrusts f (..., 4), N, that give the wrench (..., 4) with all four rotors."""
    return np.asarray(wrench) @ np.linalg.inv(mixer_matrix(vehicle)).T
