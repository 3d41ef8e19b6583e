"""The nominal four-rotor path-following law (the seed's ref. [5]).

Inputs u = (u_d, τp, τq, τr), outputs (α1, α2, π, ψ) with vector relative degree {4, 4, 4, 2}:
the first three rows of D are [dα1; dα2; dπ]·G as for the three-rotor law, the fourth is the
input row of ψ̈ = (q̇ sin φ + ṙ cos φ)/cos θ + (terms without inputs). The chains are closed by
linear controllers (transversal, speed error, and yaw to a constant reference).
"""

from __future__ import annotations

import numpy as np
from ftquad_sim.mixing import TorqueMap
from ftquad_sim.vehicle import VehicleParams

from ftquad_control.geometry.paths import Path
from ftquad_control.geometry.speed_profile import SpeedProfile

from .gains import Gains
from .position_derivatives import position_derivatives
from .transverse_feedback import (
    LawOutput,
    Linearization,
    SingularityLimits,
    path_outputs,
    sanitize,
    singularity_status,
    solve_feedback,
    tangential_input,
    transversal_input,
    wrench_and_thrusts,
)

__all__ = ["NominalLaw", "wrap_angle"]


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angle wrapped into [−π, π), rad."""
    return np.mod(np.asarray(angle) + np.pi, 2 * np.pi) - np.pi


class NominalLaw:
    """Path following with four healthy rotors and ψ held at ``gains.yaw_reference``."""

    def __init__(
        self,
        vehicle: VehicleParams,
        path: Path,
        speed: SpeedProfile,
        gains: Gains,
        limits: SingularityLimits | None = None,
    ):
        self.vehicle = vehicle
        self.path = path
        self.speed = speed
        self.gains = gains
        self.limits = limits or SingularityLimits()
        self.torque_map = TorqueMap.build(vehicle, None)
        self.failed_rotor = None
        self.input_names = ("u_d",) + self.torque_map.input_names

    def linearize(self, x: np.ndarray, lam_guess: np.ndarray | None = None) -> Linearization:
        """Coordinates, drift terms and the 4×4 D at extended states x (N, 14)."""
        raw = np.atleast_2d(np.asarray(x, dtype=float))
        with np.errstate(all="ignore"):  # overflow or 0/0 at extreme states: the status flags it
            return self._linearize(raw, sanitize(raw), lam_guess)

    def _linearize(self, raw: np.ndarray, x: np.ndarray, lam_guess: np.ndarray | None) -> Linearization:
        derivs = position_derivatives(x, self.vehicle, self.torque_map)
        out = path_outputs(self.path, derivs, lam_guess)
        n = x.shape[0]
        phi, theta = x[:, 0], x[:, 1]
        p, q, r = x[:, 3], x[:, 4], x[:, 5]
        s1, c1, c2, t2 = np.sin(phi), np.cos(phi), np.cos(theta), np.tan(theta)
        phi_dot = p + (q * s1 + r * c1) * t2
        theta_dot = q * c1 - r * s1
        psi_dot = (q * s1 + r * c1) / c2
        qd, rd = derivs.omega_dot_drift[:, 1], derivs.omega_dot_drift[:, 2]
        psi_ddot_drift = (qd * s1 + rd * c1) / c2 + phi_dot * (q * c1 - r * s1) / c2 + psi_dot * t2 * theta_dot
        D = np.zeros((n, 4, 4))
        D[:, :3, :] = np.einsum("nij,njk->nik", out.gradients, derivs.input_matrix)
        wdot = derivs.omega_dot_input  # (3, 3)
        D[:, 3, 1:] = (s1 / c2)[:, None] * wdot[1] + (c1 / c2)[:, None] * wdot[2]
        status = singularity_status(raw, out, D, self.vehicle, self.limits, check_roll=True)
        return Linearization(
            xi=out.xi,
            eta=out.eta,
            zeta=np.stack([x[:, 2], psi_dot], axis=1),
            mu=np.zeros((n, 0)),
            mu_dot=np.zeros((n, 0)),
            drift=np.concatenate([out.drift, psi_ddot_drift[:, None]], axis=1),
            decoupling=D,
            det=np.linalg.det(D),
            input_names=self.input_names,
            lam=out.lam,
            tube_margin=out.tube_margin,
            distance=out.distance,
            status=status,
        )

    def auxiliary(self, lin: Linearization) -> np.ndarray:
        """(v^ξ1, v^ξ2, v^η, v^ψ), shape (N, 4)."""
        k = self.gains.yaw
        v_psi = -k[0] * wrap_angle(lin.zeta[:, 0] - self.gains.yaw_reference) - k[1] * lin.zeta[:, 1]
        return np.concatenate(
            [
                transversal_input(lin.xi, self.gains),
                tangential_input(lin.eta, self.speed, self.gains)[:, None],
                v_psi[:, None],
            ],
            axis=1,
        )

    def control(self, x: np.ndarray, lam_guess: np.ndarray | None = None) -> LawOutput:
        lin = self.linearize(x, lam_guess)
        xs = sanitize(x)
        inputs = solve_feedback(lin.decoupling, lin.drift, self.auxiliary(lin), lin.status, xs[:, 13])
        wrench, thrusts = wrench_and_thrusts(xs, inputs, self.torque_map)
        return LawOutput(inputs=inputs, wrench=wrench, rotor_thrusts=thrusts, linearization=lin)
