"""What both path-following laws share: the linearization in the coordinates of eq. (12).

For the outputs α = s∘h (transversal) and π = ϖ∘h (tangential), relative degree 4 each:

    ξ_j = (α_j, L_f α_j, L_f² α_j, L_f³ α_j),  η = (π, L_f π, L_f² π, L_f³ π)
    ξ_j⁽⁴⁾ = L_f⁴ α_j + dα_j · G (u_d, w),     η⁽⁴⁾ = L_f⁴ π + dπ · G (u_d, w)

where G is the input matrix of the position snap (:mod:`position_derivatives`); so the rows of the
decoupling matrix D (eq. 10) for these outputs are [dα1; dα2; dπ] · G. The auxiliary inputs are the
linear controllers of Section V: v^ξ_j = −Σ k_i ξ_j,i and a speed-error chain for η.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
from ftquad_sim.mixing import TorqueMap
from ftquad_sim.vehicle import VehicleParams

from ftquad_control.geometry.jets import Jet
from ftquad_control.geometry.paths import Path
from ftquad_control.geometry.speed_profile import SpeedProfile

from .gains import Gains
from .position_derivatives import PositionDerivatives

__all__ = ["LawStatus", "SingularityLimits", "Linearization", "LawOutput", "PathOutputs", "path_outputs"]


class LawStatus(enum.IntFlag):
    """Why a law could not apply its feedback at a state (0: it could)."""

    OK = 0
    LOW_THRUST = 1
    ATTITUDE_SINGULAR = 2
    OUTSIDE_TUBE = 4
    DECOUPLING_SINGULAR = 8
    NON_FINITE = 16

    def describe(self) -> str:
        if self == LawStatus.OK:
            return "ok"
        texts = {
            LawStatus.LOW_THRUST: "total thrust τf near zero (D ∝ τf²)",
            LawStatus.ATTITUDE_SINGULAR: "Euler-angle singularity (cos θ or cos φ near 0)",
            LawStatus.OUTSIDE_TUBE: "outside the path's tube (ϖ not smooth there)",
            LawStatus.DECOUPLING_SINGULAR: "decoupling matrix D near singular",
            LawStatus.NON_FINITE: "non-finite state or linearization",
        }
        return "; ".join(t for flag, t in texts.items() if flag in self)


@dataclass(frozen=True)
class SingularityLimits:
    """Thresholds below which a law reports a singularity instead of inverting D.

    Attributes:
        min_thrust_fraction: τf / (m g) below this is LOW_THRUST.
        min_cos: |cos θ| (and |cos φ| for the nominal law) below this is ATTITUDE_SINGULAR.
        min_tube_margin: tube margin (1 on the curve, 0 at the focal distance) below this is OUTSIDE_TUBE.
        min_normalized_det: |det D| / Π_i ‖row_i(D)‖ (Hadamard ratio, 1 for orthogonal rows, 0 when
            singular; independent of units and scaling) below this is DECOUPLING_SINGULAR.
    """

    min_thrust_fraction: float = 0.05
    min_cos: float = 0.05
    min_tube_margin: float = 0.1
    min_normalized_det: float = 1e-9


@dataclass
class PathOutputs:
    """ξ, η and their drift 4th derivatives for a batch of N states."""

    xi: np.ndarray  # (N, 2, 4)
    eta: np.ndarray  # (N, 4)
    drift: np.ndarray  # (N, 3): L_f⁴ α1, L_f⁴ α2, L_f⁴ π
    gradients: np.ndarray  # (N, 3, 3): rows dα1, dα2, dπ (w.r.t. position)
    lam: np.ndarray  # (N,)
    tube_margin: np.ndarray  # (N,)
    distance: np.ndarray  # (N,)


def path_outputs(path: Path, derivs: PositionDerivatives, lam_guess: np.ndarray | None) -> PathOutputs:
    """Evaluate the path functions along the position jet (drift snap in the 4th coefficient)."""
    y = derivs.y  # (5, N, 3)
    jets = [Jet.from_derivatives(y[:, :, i]) for i in range(3)]
    ev = path.evaluate(jets, lam_guess, gradients=True)
    grads = ev.gradients
    s = np.moveaxis(ev.s, -1, 0)  # (N, 2, 5)
    pi = ev.pi.T  # (N, 5)
    return PathOutputs(
        xi=s[:, :, :4],
        eta=pi[:, :4],
        drift=np.concatenate([s[:, :, 4], pi[:, 4:5]], axis=1),
        gradients=grads,
        lam=ev.lam,
        tube_margin=ev.tube_margin,
        distance=ev.distance,
    )


def transversal_input(xi: np.ndarray, gains: Gains) -> np.ndarray:
    """v^ξ_j = −Σ_i k_i ξ_j,i, shape (N, 2)."""
    return -xi @ gains.transversal


def tangential_input(eta: np.ndarray, speed: SpeedProfile, gains: Gains) -> np.ndarray:
    """v^η making e = π̇ − v_d(π) obey the chain with the tangential poles, shape (N,).

    e1 = η2 − V, e2 = η3 − V′η2, e3 = η4 − V″η2² − V′η3 (V = v_d(η1), primes d/dπ), and
    ė3 = v^η − (V‴η2³ + 3V″η2η3 + V′η4).
    """
    V = speed.derivatives(eta[:, 0])
    e1 = eta[:, 1] - V[0]
    e2 = eta[:, 2] - V[1] * eta[:, 1]
    e3 = eta[:, 3] - V[2] * eta[:, 1] ** 2 - V[1] * eta[:, 2]
    feedforward = V[3] * eta[:, 1] ** 3 + 3 * V[2] * eta[:, 1] * eta[:, 2] + V[1] * eta[:, 3]
    k = gains.tangential
    return feedforward - k[0] * e1 - k[1] * e2 - k[2] * e3


@dataclass
class Linearization:
    """A law's partially linearized form at a batch of N extended states.

    Attributes:
        xi: ξ of eq. (12), (N, 2, 4): α_j and its first three derivatives.
        eta: η of eq. (12), (N, 4): π (m) and its first three derivatives.
        zeta: extra linearized output chains, (N, 2): ψ and ψ̇ for the nominal law, empty (N, 0)
            for the three-rotor law.
        mu: internal coordinates μ of eq. (13), (N, 2) (three-rotor law; (N, 0) nominal).
        mu_dot: their derivatives along the closed loop, eq. (17), (N, 2).
        drift: L_f⁴ α1, L_f⁴ α2, L_f⁴ π (and L_f² ψ for the nominal law), (N, m).
        decoupling: D(x), (N, m, m), inputs ordered as ``input_names``.
        det: det D, (N,).
        input_names: names of the law's inputs.
        lam: closest-point parameter λ*, (N,).
        tube_margin: (N,), 1 on the path.
        distance: transversal error |y − σ(λ*)|, m, (N,).
        status: per-state LawStatus flags, (N,) int.
        reference: (N, 3, 5) the chains (α1, α2, π) are driven to, with their first four
            derivatives (the coning orbit of the feasible three-rotor law, :mod:`coning`); None when
            the law drives them to the path itself (the seed's law).
    """

    xi: np.ndarray
    eta: np.ndarray
    zeta: np.ndarray
    mu: np.ndarray
    mu_dot: np.ndarray
    drift: np.ndarray
    decoupling: np.ndarray
    det: np.ndarray
    input_names: tuple[str, ...]
    lam: np.ndarray
    tube_margin: np.ndarray
    distance: np.ndarray
    status: np.ndarray
    reference: np.ndarray | None = None


@dataclass
class LawOutput:
    """The feedback (16) at a batch of states, always finite.

    Attributes:
        inputs: (N, m) in ``linearization.input_names`` order: u_d (N/s²) then torques (N·m).
        wrench: (N, 4) (τf, τp, τq, τr) at the current extended state, N and N·m.
        rotor_thrusts: (N, 4) the rotor thrusts realizing the wrench, N (0 for a failed rotor).
        linearization: the coordinates and D at these states.
    """

    inputs: np.ndarray
    wrench: np.ndarray
    rotor_thrusts: np.ndarray
    linearization: Linearization


def singularity_status(
    x: np.ndarray,
    outputs: PathOutputs | None,
    decoupling: np.ndarray | None,
    vehicle: VehicleParams,
    limits: SingularityLimits,
    check_roll: bool,
) -> np.ndarray:
    """LawStatus flags for each state, (N,) int."""
    status = np.zeros(x.shape[0], dtype=np.int64)
    status |= np.where(np.all(np.isfinite(x), axis=1), 0, int(LawStatus.NON_FINITE))
    status |= np.where(x[:, 12] < limits.min_thrust_fraction * vehicle.hover_thrust, int(LawStatus.LOW_THRUST), 0)
    small_cos = np.abs(np.cos(x[:, 1])) < limits.min_cos
    if check_roll:
        small_cos |= np.abs(np.cos(x[:, 0])) < limits.min_cos
    status |= np.where(small_cos, int(LawStatus.ATTITUDE_SINGULAR), 0)
    if outputs is not None:
        status |= np.where(outputs.tube_margin < limits.min_tube_margin, int(LawStatus.OUTSIDE_TUBE), 0)
    if decoupling is not None:
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = np.abs(np.linalg.det(decoupling)) / np.prod(np.linalg.norm(decoupling, axis=2), axis=1)
        singular = ~np.isfinite(ratio) | (ratio < limits.min_normalized_det)
        status |= np.where(singular, int(LawStatus.DECOUPLING_SINGULAR), 0)
    return status


def solve_feedback(
    decoupling: np.ndarray, drift: np.ndarray, auxiliary: np.ndarray, status: np.ndarray, thrust_rate: np.ndarray
) -> np.ndarray:
    """u = D⁻¹(−drift + v) where the status is OK; a bounded fallback elsewhere.

    The fallback holds the torques at zero and brakes the thrust rate (u_d = −τ̇f / 0.2 s), which is
    finite and lets a supervisor take over; the status says why.
    """
    n, m = drift.shape
    inputs = np.zeros((n, m))
    ok = status == 0
    if np.any(ok):
        inputs[ok] = np.linalg.solve(decoupling[ok], (auxiliary[ok] - drift[ok])[..., None])[..., 0]
    non_finite = ~np.all(np.isfinite(inputs), axis=1)
    status[non_finite] |= int(LawStatus.NON_FINITE)
    bad = ~ok | non_finite
    if np.any(bad):
        inputs[bad] = 0.0
        inputs[bad, 0] = -np.nan_to_num(thrust_rate[bad], nan=0.0, posinf=0.0, neginf=0.0) / 0.2
    return inputs


def wrench_and_thrusts(x: np.ndarray, inputs: np.ndarray, torque_map: TorqueMap) -> tuple[np.ndarray, np.ndarray]:
    thrust = np.nan_to_num(x[:, 12])
    torques = torque_map.torques(thrust, inputs[:, 1:])
    wrench = np.concatenate([thrust[:, None], torques], axis=1)
    return wrench, torque_map.rotor_thrusts(thrust, inputs[:, 1:])


def sanitize(x: np.ndarray) -> np.ndarray:
    """Non-finite entries replaced so the math below stays finite; the status flags them."""
    return np.nan_to_num(np.atleast_2d(np.asarray(x, dtype=float)), nan=0.0, posinf=0.0, neginf=0.0)
