"""The seed's three-rotor path-following law (Sections IV–VI) for any one failed rotor.

Inputs u = (u_d, τa, τr): u_d = τ̈f and the two torques the remaining rotors still set
independently (τq for M2 as in the seed, τp for M1/M3). The third torque is tied to the thrust
(for M2: τp = (l/2)(τf − τr/d), eq. 3 with the factor l/2 the seed drops once). Outputs
(α1, α2, π) have vector relative degree {4, 4, 4}; the feedback is eq. (16),

    u = D⁻¹(x) (−[L_f⁴ α1, L_f⁴ α2, L_f⁴ π] + [v^ξ1, v^ξ2, v^η]),

and the remaining 14 − 12 = 2 coordinates are the internal dynamics μ of eq. (13):
μ1 = ψ and μ2 = n·ω with n ⟂ I⁻¹B (for M2: μ2 = −p/I_z − l r/(2 I_x d), the seed's "L" read as l),
whose differentials annihilate the input directions.
"""

from __future__ import annotations

import numpy as np
from ftquad_sim.mixing import TorqueMap
from ftquad_sim.vehicle import VehicleParams

from ftquad_control.geometry.paths import Path
from ftquad_control.geometry.speed_profile import SpeedProfile

from .coning import ConingSettings, coning_reference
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

__all__ = ["ThreeRotorLaw"]


class ThreeRotorLaw:
    """Fault-tolerant path following with rotor ``failed_rotor`` (1..4) dead.

    Args:
        vehicle: model constants.
        path: the path to follow.
        speed: desired speed along the path.
        gains: closed-loop poles.
        failed_rotor: 1..4 (the seed's case is 2).
        limits: singularity thresholds.
        coning: the coning reference (:mod:`coning`); None or a zero bias is the seed's law exactly.
            With a bias δ > 0 the chains track the relaxed-hover orbit in which the rotor opposite
            the failed one holds δ on average instead of the seed's 0 N (the thrust limit of a real
            rotor); D and the drift are the seed's, only the auxiliary inputs change.
    """

    def __init__(
        self,
        vehicle: VehicleParams,
        path: Path,
        speed: SpeedProfile,
        gains: Gains,
        failed_rotor: int = 2,
        limits: SingularityLimits | None = None,
        coning: ConingSettings | None = None,
    ):
        self.vehicle = vehicle
        self.coning = coning or ConingSettings()
        self.path = path
        self.speed = speed
        self.gains = gains
        self.limits = limits or SingularityLimits()
        self.torque_map = TorqueMap.build(vehicle, failed_rotor)
        self.failed_rotor = failed_rotor
        self.input_names = ("u_d",) + self.torque_map.input_names
        # μ2 = n·ω with n ⟂ both columns of I⁻¹B, scaled by −I_a (a: the independent torque axis)
        # so that for M2 it is the seed's μ2 = −p/I_z − l r/(2 I_x d).
        cols = self.torque_map.B / vehicle.inertia[:, None]
        axis = self.torque_map.input_indices[0]
        self.mu2_normal = -vehicle.inertia[axis] * np.cross(cols[:, 0], cols[:, 1])

    def linearize(self, x: np.ndarray, lam_guess: np.ndarray | None = None) -> Linearization:
        """Coordinates (12)–(13), drift terms, D and internal dynamics at extended states x (N, 14)."""
        raw = np.atleast_2d(np.asarray(x, dtype=float))
        with np.errstate(all="ignore"):  # overflow or 0/0 at extreme states: the status flags it
            return self._linearize(raw, sanitize(raw), lam_guess)

    def _linearize(self, raw: np.ndarray, x: np.ndarray, lam_guess: np.ndarray | None) -> Linearization:
        derivs = position_derivatives(x, self.vehicle, self.torque_map)
        out = path_outputs(self.path, derivs, lam_guess)
        D = np.einsum("nij,njk->nik", out.gradients, derivs.input_matrix)
        status = singularity_status(raw, out, D, self.vehicle, self.limits, check_roll=False)
        phi, theta = x[:, 0], x[:, 1]
        omega = x[:, 3:6]
        mu = np.stack([x[:, 2], omega @ self.mu2_normal], axis=1)
        psi_dot = (omega[:, 1] * np.sin(phi) + omega[:, 2] * np.cos(phi)) / np.cos(theta)
        mu_dot = np.stack([psi_dot, derivs.omega_dot_drift @ self.mu2_normal], axis=1)
        reference = None
        if self.coning.enabled:
            reference = coning_reference(x, out.gradients, self.vehicle, self.failed_rotor, self.coning)
        return Linearization(
            xi=out.xi,
            eta=out.eta,
            zeta=np.zeros((x.shape[0], 0)),
            mu=mu,
            mu_dot=mu_dot,
            drift=out.drift,
            decoupling=D,
            det=np.linalg.det(D),
            input_names=self.input_names,
            lam=out.lam,
            tube_margin=out.tube_margin,
            distance=out.distance,
            status=status,
            reference=reference,
        )

    def auxiliary(self, lin: Linearization) -> np.ndarray:
        """(v^ξ1, v^ξ2, v^η), shape (N, 3).

        With a coning reference ρ (N, 3, 5) the chains are driven to it: v^ξ_j = ρ_j⁽⁴⁾ − Σ k_i (ξ_j,i − ρ_j⁽ⁱ⁾)
        and v^η = ρ_π⁽⁴⁾ + (the speed chain of η − ρ_π).
        """
        if lin.reference is None or not np.any(lin.reference):  # the seed's law, bit for bit
            return np.concatenate(
                [transversal_input(lin.xi, self.gains), tangential_input(lin.eta, self.speed, self.gains)[:, None]],
                axis=1,
            )
        ref = lin.reference
        v_xi = ref[:, :2, 4] + transversal_input(lin.xi - ref[:, :2, :4], self.gains)
        v_eta = ref[:, 2, 4] + tangential_input(lin.eta - ref[:, 2, :4], self.speed, self.gains)
        return np.concatenate([v_xi, v_eta[:, None]], axis=1)

    def control(self, x: np.ndarray, lam_guess: np.ndarray | None = None) -> LawOutput:
        """Feedback (16) at extended states x (N, 14); finite everywhere, see ``linearization.status``."""
        lin = self.linearize(x, lam_guess)
        xs = sanitize(x)
        inputs = solve_feedback(lin.decoupling, lin.drift, self.auxiliary(lin), lin.status, xs[:, 13])
        wrench, thrusts = wrench_and_thrusts(xs, inputs, self.torque_map)
        return LawOutput(inputs=inputs, wrench=wrench, rotor_thrusts=thrusts, linearization=lin)
