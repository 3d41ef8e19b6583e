"""Derivatives of the position up to snap along the dynamically extended model.

Extended state x = (φ, θ, ψ, p, q, r, x, y, z, ẋ, ẏ, ż, τf, τ̇f) (MISSION.md), inputs
(u_d, w) with u_d = τ̈f and w the independent torques of a :class:`~ftquad_sim.mixing.TorqueMap`.
With c = R e3 and Ṙ = R [ω]×:

    y⁽¹⁾ = v
    y⁽²⁾ = g e3 − (k_t/m) v − (τf/m) R e3
    y⁽³⁾ = −(k_t/m) y⁽²⁾ − (1/m) (τ̇f R e3 + τf R (ω × e3))
    y⁽⁴⁾ = −(k_t/m) y⁽³⁾ − (1/m) (τ̈f R e3 + 2 τ̇f R (ω × e3) + τf R (ω × (ω × e3)) + τf R (ω̇ × e3))

y⁽⁴⁾ is affine in the inputs: y⁽⁴⁾ = snap_drift(x) + G(x) (u_d, w), with
G = [−R e3/m, −(τf/m) R S I⁻¹ B] and S v = v × e3 = (v2, −v1, 0). ``snap_drift`` is L_f⁴ h of
the extended model (u_d = 0, w = 0, but the torque c·τf that the failed rotor's geometry ties to
the thrust stays in the drift).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ftquad_sim.dynamics import body_rate_derivative, rotation_matrix
from ftquad_sim.mixing import TorqueMap
from ftquad_sim.vehicle import VehicleParams

__all__ = ["PositionDerivatives", "position_derivatives"]


@dataclass
class PositionDerivatives:
    """Position derivatives for a batch of N extended states.

    Attributes:
        y: (5, N, 3) position, velocity, acceleration, jerk and drift snap (m, m/s, ... m/s⁴).
        input_matrix: G, (N, 3, 1 + k): ∂y⁽⁴⁾/∂(u_d, w).
        rotation: R, (N, 3, 3).
        omega_dot_drift: ω̇ with w = 0, (N, 3), rad/s².
        omega_dot_input: ∂ω̇/∂w = I⁻¹ B, (3, k).
    """

    y: np.ndarray
    input_matrix: np.ndarray
    rotation: np.ndarray
    omega_dot_drift: np.ndarray
    omega_dot_input: np.ndarray


def _cross_e3(v: np.ndarray) -> np.ndarray:
    """v × e3 = (v2, −v1, 0) for v (..., 3)."""
    out = np.zeros_like(v)
    out[..., 0] = v[..., 1]
    out[..., 1] = -v[..., 0]
    return out


def _rotate(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R v for R (N, 3, 3), v (N, 3)."""
    return (R * v[:, None, :]).sum(axis=2)


def position_derivatives(x: np.ndarray, vehicle: VehicleParams, torque_map: TorqueMap) -> PositionDerivatives:
    """Compute y⁽⁰…⁴⁾ (drift) and G for extended states x of shape (N, 14)."""
    x = np.atleast_2d(x)
    n = x.shape[0]
    m, kt = vehicle.mass, vehicle.translational_drag
    R = rotation_matrix(x[:, 0], x[:, 1], x[:, 2])
    omega = x[:, 3:6]
    p, q, r = x[:, 3], x[:, 4], x[:, 5]
    thrust, thrust_rate = x[:, 12:13], x[:, 13:14]
    c = R[:, :, 2]  # R e3
    # ω × e3 = (q, −p, 0) and ω × (ω × e3) = (p r, q r, −p² − q²)
    w_e3 = np.zeros((n, 3))
    w_e3[:, 0], w_e3[:, 1] = q, -p
    ww_e3 = np.empty((n, 3))
    ww_e3[:, 0], ww_e3[:, 1], ww_e3[:, 2] = p * r, q * r, -(p * p + q * q)
    omega_dot0 = body_rate_derivative(omega, thrust * torque_map.c, vehicle)
    R_w_e3 = _rotate(R, w_e3)
    R_rest = _rotate(R, ww_e3 + _cross_e3(omega_dot0))

    ys = np.empty((5, n, 3))
    ys[0] = x[:, 6:9]
    ys[1] = x[:, 9:12]
    ys[2] = -(kt / m) * ys[1] - (thrust / m) * c
    ys[2, :, 2] += vehicle.gravity
    ys[3] = -(kt / m) * ys[2] - (thrust_rate * c + thrust * R_w_e3) / m
    ys[4] = -(kt / m) * ys[3] - (2.0 * thrust_rate * R_w_e3 + thrust * R_rest) / m

    omega_dot_input = torque_map.B / vehicle.inertia[:, None]  # (3, k)
    S_wdot = np.zeros((3, omega_dot_input.shape[1]))
    S_wdot[0], S_wdot[1] = omega_dot_input[1], -omega_dot_input[0]
    G = np.empty((n, 3, 1 + omega_dot_input.shape[1]))
    G[:, :, 0] = -c / m
    G[:, :, 1:] = -(thrust[:, :, None] / m) * (R @ S_wdot)
    return PositionDerivatives(
        y=ys,
        input_matrix=G,
        rotation=R,
        omega_dot_drift=omega_dot0,
        omega_dot_input=omega_dot_input,
    )
