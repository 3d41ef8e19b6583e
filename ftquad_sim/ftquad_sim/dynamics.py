"""The seed's 12-state quadrotor model (eq. 1) in its physically consistent form.

State x = (φ, θ, ψ, p, q, r, x, y, z, ẋ, ẏ, ż): ZYX Euler angles (rad), body rates in FRD
(rad/s), position and velocity in world NED (m, m/s). Input: the wrench (τf, τp, τq, τr), N and N·m.

    Ω̇ = W(φ, θ) ω
    I ω̇ = −ω × I ω − k_r ω + τ
    v̇ = g e3 − (k_t/m) v − (τf/m) R(φ, θ, ψ) e3

with R e3 = (C1 S2 C3 + S1 S3, C1 S2 S3 − S1 C3, C1 C2) (MISSION.md fact 1: the seed's eq. (1) has
the x and y terms with the sign opposite to z). All functions take a leading batch dimension.
"""

from __future__ import annotations

import numpy as np

from .vehicle import VehicleParams

__all__ = [
    "rotation_matrix",
    "thrust_direction",
    "euler_rates",
    "body_rate_derivative",
    "state_derivative",
    "rk4_step",
    "hover_state",
]


def rotation_matrix(phi, theta, psi) -> np.ndarray:
    """Body-to-world rotation R = Rz(ψ) Ry(θ) Rx(φ), shape (..., 3, 3)."""
    c1, s1 = np.cos(phi), np.sin(phi)
    c2, s2 = np.cos(theta), np.sin(theta)
    c3, s3 = np.cos(psi), np.sin(psi)
    R = np.empty(np.shape(c1) + (3, 3))
    R[..., 0, 0] = c2 * c3
    R[..., 0, 1] = s1 * s2 * c3 - c1 * s3
    R[..., 0, 2] = c1 * s2 * c3 + s1 * s3
    R[..., 1, 0] = c2 * s3
    R[..., 1, 1] = s1 * s2 * s3 + c1 * c3
    R[..., 1, 2] = c1 * s2 * s3 - s1 * c3
    R[..., 2, 0] = -s2
    R[..., 2, 1] = s1 * c2
    R[..., 2, 2] = c1 * c2
    return R


def thrust_direction(phi, theta, psi) -> np.ndarray:
    """R e3 (the body z axis in world), shape (..., 3); thrust acts along −R e3."""
    c1, s1 = np.cos(phi), np.sin(phi)
    c2, s2 = np.cos(theta), np.sin(theta)
    c3, s3 = np.cos(psi), np.sin(psi)
    out = np.empty(np.shape(c1) + (3,))
    out[..., 0] = c1 * s2 * c3 + s1 * s3
    out[..., 1] = c1 * s2 * s3 - s1 * c3
    out[..., 2] = c1 * c2
    return out


def euler_rates(phi, theta, p, q, r) -> np.ndarray:
    """(φ̇, θ̇, ψ̇) from body rates, shape (..., 3), rad/s. Singular at cos θ = 0."""
    c1, s1 = np.cos(phi), np.sin(phi)
    c2, t2 = np.cos(theta), np.tan(theta)
    out = np.empty(np.broadcast_shapes(np.shape(phi), np.shape(p)) + (3,))
    a = q * s1 + r * c1
    out[..., 0] = p + a * t2
    out[..., 1] = q * c1 - r * s1
    out[..., 2] = a / c2
    return out


def body_rate_derivative(omega: np.ndarray, torque: np.ndarray, vehicle: VehicleParams) -> np.ndarray:
    """ω̇ = I⁻¹(−ω × Iω − k_r ω + τ), shapes (..., 3), rad/s²."""
    ix, iy, iz = vehicle.inertia_x, vehicle.inertia_y, vehicle.inertia_z
    kr = vehicle.rotational_drag
    p, q, r = omega[..., 0], omega[..., 1], omega[..., 2]
    torque = np.asarray(torque)
    out = np.empty(np.broadcast_shapes(omega.shape, torque.shape))
    out[..., 0] = ((iy - iz) * q * r - kr * p + torque[..., 0]) / ix
    out[..., 1] = ((iz - ix) * p * r - kr * q + torque[..., 1]) / iy
    out[..., 2] = ((ix - iy) * p * q - kr * r + torque[..., 2]) / iz
    return out


def state_derivative(x: np.ndarray, wrench: np.ndarray, vehicle: VehicleParams) -> np.ndarray:
    """ẋ of eq. (1) (corrected), x shape (..., 12), wrench (..., 4) → (..., 12)."""
    x = np.asarray(x, dtype=float)
    wrench = np.asarray(wrench, dtype=float)
    out = np.empty(np.broadcast_shapes(x.shape, wrench.shape[:-1] + (12,)))
    phi, theta, psi = x[..., 0], x[..., 1], x[..., 2]
    p, q, r = x[..., 3], x[..., 4], x[..., 5]
    c1, s1 = np.cos(phi), np.sin(phi)
    c2, s2 = np.cos(theta), np.sin(theta)
    c3, s3 = np.cos(psi), np.sin(psi)
    a = q * s1 + r * c1
    out[..., 0] = p + a * s2 / c2
    out[..., 1] = q * c1 - r * s1
    out[..., 2] = a / c2
    out[..., 3:6] = body_rate_derivative(x[..., 3:6], wrench[..., 1:4], vehicle)
    out[..., 6:9] = x[..., 9:12]
    m = vehicle.mass
    drag = vehicle.translational_drag / m
    thrust = wrench[..., 0] / m
    out[..., 9] = -drag * x[..., 9] - thrust * (c1 * s2 * c3 + s1 * s3)
    out[..., 10] = -drag * x[..., 10] - thrust * (c1 * s2 * s3 - s1 * c3)
    out[..., 11] = -drag * x[..., 11] - thrust * (c1 * c2) + vehicle.gravity
    return out


def rk4_step(x: np.ndarray, wrench: np.ndarray, dt: float, vehicle: VehicleParams) -> np.ndarray:
    """One classical Runge–Kutta step of length dt (s) with the wrench held (zero-order hold)."""
    k1 = state_derivative(x, wrench, vehicle)
    k2 = state_derivative(x + 0.5 * dt * k1, wrench, vehicle)
    k3 = state_derivative(x + 0.5 * dt * k2, wrench, vehicle)
    k4 = state_derivative(x + dt * k3, wrench, vehicle)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def hover_state(position=(0.0, 0.0, 0.0), yaw: float = 0.0) -> np.ndarray:
    """Level, motionless state at a position (m) and yaw (rad), shape (12,)."""
    x = np.zeros(12)
    x[2] = yaw
    x[6:9] = position
    return x
