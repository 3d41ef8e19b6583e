"""Relaxed-hover ("coning") equilibria of a quadrotor with one rotor failed.

Why this module exists. With rotor i dead, the rotor opposite it (M4 for M2, M2 for M4, M3 for M1,
M1 for M3) is the only one that sets the one-sided torque: for M2, τp = l·f4 ≥ 0. On the seed's
path-following manifold Γ* the position is on the path at every instant, so the thrust vector
τf·R e3 is fixed by the path and the speed profile; along a straight line at constant speed (or in
hover) it is constant, the body z axis is fixed in the world, ω is parallel to body z (p = q = 0) and
Euler's equation leaves τp = 0: **the seed's law must command f_opp = 0 exactly there, whatever the
spin rate** (``test_coning.py`` checks this on the law itself). A real rotor cannot go below 0, so
the seed's equilibrium sits on the thrust limit, and no law that keeps Γ* invariant can keep
f_opp ≥ δ > 0 in hover.

A constant f_opp = δ > 0 is possible only off Γ*: the body spins about an axis n that is constant in
the body frame, tilted from body z by ε, and vertical in the world (relaxed hover, Mueller and
D'Andrea, ICRA 2014). The gyroscopic torque ω × Iω then balances the constant one-sided torque,
the thrust axis precesses about the vertical, and the centre of mass runs a circle of radius
ρ ≈ τf sin ε / (m |ω|²). This module solves that equilibrium exactly (Newton on Euler's equation)
so that the feasible controller of issue 9 can aim for it, and so that its cost in path error (ρ)
is known in advance.

Units: N, N·m, rad, rad/s, m. Body FRD, world NED (the project's conventions).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from ftquad_sim.dynamics import rotation_matrix
from ftquad_sim.mixing import mixer_matrix
from ftquad_sim.vehicle import ParameterError, VehicleParams

__all__ = ["OPPOSITE_ROTOR", "ConingEquilibrium", "ConingSettings", "coning_equilibrium", "coning_attitude",
           "coning_reference", "bias_torque_direction"]

#: The rotor on the other end of the failed rotor's arm (same spin direction as the failed one).
OPPOSITE_ROTOR = {1: 3, 2: 4, 3: 1, 4: 2}


@dataclass(frozen=True)
class ConingEquilibrium:
    """A steady spin of the three-rotor vehicle with the opposite rotor held at ``bias``.

    Attributes:
        failed_rotor: 1..4.
        bias: thrust of the opposite rotor, N.
        rotor_thrusts: (4,) rotor thrusts, N (failed rotor 0, the two adjacent rotors equal).
        total_thrust: τf, N, such that its mean vertical component τf·cos ε balances m g.
        body_rates: (3,) constant body rates ω̄ = (p, q, r), rad/s, solving
            0 = −ω × Iω − k_r ω + τ(f).
        spin_rate: |ω̄|, rad/s (about the vertical spin axis).
        tilt: ε, angle between body z and the spin axis, rad.
        orbit_radius: ρ, radius of the circle the centre of mass runs, m (translational drag
            included: ρ = τf sin ε / (m |ω| √(|ω|² + (k_t/m)²))).
    """

    failed_rotor: int
    bias: float
    rotor_thrusts: np.ndarray
    total_thrust: float
    body_rates: np.ndarray
    spin_rate: float
    tilt: float
    orbit_radius: float

    @property
    def spin_axis(self) -> np.ndarray:
        """Unit spin axis n = ω̄/|ω̄| in the body frame."""
        return self.body_rates / self.spin_rate


def _body_rates(vehicle: VehicleParams, torque: np.ndarray) -> np.ndarray:
    """Solve −ω × Iω − k_r ω + τ = 0 for ω by Newton's method from the drag-only solution τ/k_r."""
    inertia = vehicle.inertia
    k_r = vehicle.rotational_drag
    omega = torque / k_r
    for _ in range(50):
        momentum = inertia * omega
        residual = -np.cross(omega, momentum) - k_r * omega + torque
        if np.max(np.abs(residual)) <= 1e-14 * (1.0 + np.max(np.abs(torque))):
            return omega
        # d(ω × Iω)/dω = [ω]× diag(I) − [Iω]×
        def skew(v: np.ndarray) -> np.ndarray:
            return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])

        jacobian = -(skew(omega) @ np.diag(inertia) - skew(momentum)) - k_r * np.eye(3)
        omega = omega - np.linalg.solve(jacobian, residual)
    raise ParameterError("coning: Euler's equation has no steady spin for this bias (Newton did not converge)")


def coning_equilibrium(vehicle: VehicleParams, failed_rotor: int, bias: float) -> ConingEquilibrium:
    """The relaxed-hover equilibrium with rotor ``failed_rotor`` dead and its opposite rotor at ``bias`` N.

    The two adjacent rotors share the rest of the thrust equally (no two-sided torque), so the
    equilibrium is the one a feasible law reaches when it leaves the two-sided torque free for
    control. τf is found by fixed point so that τf cos ε = m g (ε depends on τf through the spin).
    ``bias = 0`` gives the seed's equilibrium: ω̄ = (0, 0, ±d τf / k_r), ε = 0, ρ = 0.

    Raises ParameterError naming the argument for a rotor outside 1..4 or a bias outside [0, m g).
    """
    if failed_rotor not in OPPOSITE_ROTOR:
        raise ParameterError(f"failed_rotor: expected 1, 2, 3 or 4, got {failed_rotor!r}")
    weight = vehicle.hover_thrust
    if not (isinstance(bias, (int, float)) and math.isfinite(bias) and 0.0 <= bias < weight):
        raise ParameterError(f"bias: expected a thrust in [0, {weight:.4g}) N (below m g), got {bias!r}")
    opposite = OPPOSITE_ROTOR[failed_rotor]
    torque_rows = mixer_matrix(vehicle)[1:]
    total = weight
    for _ in range(100):
        thrusts = np.full(4, (total - bias) / 2.0)
        thrusts[failed_rotor - 1] = 0.0
        thrusts[opposite - 1] = bias
        omega = _body_rates(vehicle, torque_rows @ thrusts)
        spin = float(np.linalg.norm(omega))
        cos_tilt = abs(omega[2]) / spin
        updated = weight / cos_tilt
        if abs(updated - total) <= 1e-13 * weight:
            total = updated
            break
        total = updated
    else:  # pragma: no cover - the map is a contraction for any physical vehicle
        raise ParameterError("coning: the thrust balance τf cos ε = m g did not converge")
    thrusts = np.full(4, (total - bias) / 2.0)
    thrusts[failed_rotor - 1] = 0.0
    thrusts[opposite - 1] = bias
    omega = _body_rates(vehicle, torque_rows @ thrusts)
    spin = float(np.linalg.norm(omega))
    tilt = math.acos(min(1.0, abs(omega[2]) / spin))
    drag_rate = vehicle.translational_drag / vehicle.mass
    radius = total * math.sin(tilt) / (vehicle.mass * spin * math.hypot(spin, drag_rate))
    return ConingEquilibrium(failed_rotor, float(bias), thrusts, float(total), omega, spin, tilt, radius)


def coning_attitude(equilibrium: ConingEquilibrium, yaw: float = 0.0) -> np.ndarray:
    """ZYX Euler angles (φ, θ, ψ), rad, of a body whose spin axis points along world +z (NED down).

    The body z axis is then tilted by ε from the vertical; ``yaw`` rotates the whole body about the
    vertical (the phase of the precession).
    """
    n = equilibrium.spin_axis * math.copysign(1.0, equilibrium.body_rates[2])  # the axis nearest body +z
    # Rotation taking n (body) to e3 (world): about axis n × e3 by the angle between them.
    axis = np.cross(n, [0.0, 0.0, 1.0])
    s = float(np.linalg.norm(axis))
    c = float(n[2])
    if s < 1e-15:
        rotation = np.eye(3)
    else:
        k = axis / s
        K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
        rotation = np.eye(3) + s * K + (1.0 - c) * (K @ K)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rotation = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]]) @ rotation
    theta = -math.asin(max(-1.0, min(1.0, rotation[2, 0])))
    phi = math.atan2(rotation[2, 1], rotation[2, 2])
    psi = math.atan2(rotation[1, 0], rotation[0, 0])
    return np.array([phi, theta, psi])


@dataclass(frozen=True)
class ConingSettings:
    """The coning reference of the feasible three-rotor law (``controller.coning_*``).

    Attributes:
        bias: thrust the rotor opposite the failed one holds on average once the spin is up, N;
            0 disables the reference and leaves the seed's law exactly.
        full_spin: |r| above which the full bias is used, rad/s; below it the bias fades as
            (|r|/full_spin)⁸, so the orbit amplitude (∝ bias/r⁴) stays bounded during spin-up.
    """

    bias: float = 0.0
    full_spin: float = 4.0

    def __post_init__(self):
        if not (math.isfinite(self.bias) and 0.0 <= self.bias <= 10.0):
            raise ParameterError(f"controller.coning_bias: must be in [0, 10] N, got {self.bias!r}")
        if not (math.isfinite(self.full_spin) and 0.1 <= self.full_spin <= 100.0):
            raise ParameterError(f"controller.coning_spin: must be in [0.1, 100] rad/s, got {self.full_spin!r}")

    @property
    def enabled(self) -> bool:
        return self.bias > 0.0


def bias_torque_direction(vehicle: VehicleParams, failed_rotor: int) -> np.ndarray:
    """Body torque (τp, τq) per newton of the opposite rotor's bias, N·m/N, shape (2,).

    The bias raises the opposite rotor by δ and lowers the two adjacent ones by δ/2 each (τf and the
    two-sided torque unchanged), so only the opposite rotor's torque remains: its mixer column.
    """
    thrusts = np.full(4, -0.5)
    thrusts[failed_rotor - 1] = 0.0
    thrusts[OPPOSITE_ROTOR[failed_rotor] - 1] = 1.0
    return mixer_matrix(vehicle)[1:3] @ thrusts


def coning_reference(x: np.ndarray, gradients: np.ndarray, vehicle: VehicleParams, failed_rotor: int,
                     settings: ConingSettings) -> np.ndarray:
    """Reference chains of (α1, α2, π) that make the path outputs follow the coning orbit, (N, 3, 5).

    At spin r the bias torque t = δ·``bias_torque_direction`` is balanced by the gyroscopic and drag
    torques of small body rates (p̄, q̄) (linearized Euler equation about ω = (0, 0, r)):

        [k_r, (I_z − I_y) r; (I_x − I_z) r, k_r] (p̄, q̄) = t.

    The spin axis is then tilted from body z by c = (p̄, q̄)/r, the horizontal thrust τf·c rotates with
    the body, and the centre of mass runs δy = A R (c_x e1 + c_y e2), A = −τf/(m Ω²), Ω² = r² + p̄² + q̄²;
    its k-th derivative rotates c by k quarter turns and scales by r^k (d/dt R e1 = r R e2,
    d/dt R e2 = −r R e1 to first order in the tilt). The references are gradients · δy⁽ᵏ⁾, k = 0..4.

    Args:
        x: extended states (N, 14) (attitude, rates, ..., τf at column 12).
        gradients: (N, 3, 3) rows dα1, dα2, dπ with respect to position.
    """
    n = x.shape[0]
    ref = np.zeros((n, 3, 5))
    if not settings.enabled:
        return ref
    r = x[:, 5]
    fade = np.minimum(1.0, (np.abs(r) / settings.full_spin) ** 8)
    ix, iy, iz, k_r = vehicle.inertia_x, vehicle.inertia_y, vehicle.inertia_z, vehicle.rotational_drag
    # det > 0 always when I_z is the largest inertia; otherwise the balance can be singular at
    # some spin, and there the reference is left out rather than made unbounded.
    full_det = k_r * k_r - (iz - iy) * (ix - iz) * r * r
    active = (fade > 0.0) & (full_det > 1e-6 * k_r * k_r)
    if not np.any(active):
        return ref
    xa, ra = x[active], r[active]
    torque = settings.bias * fade[active, None] * bias_torque_direction(vehicle, failed_rotor)  # (n, 2)
    a12, a21 = (iz - iy) * ra, (ix - iz) * ra
    det = full_det[active]
    p_bar = (k_r * torque[:, 0] - a12 * torque[:, 1]) / det
    q_bar = (k_r * torque[:, 1] - a21 * torque[:, 0]) / det
    cx, cy = p_bar / ra, q_bar / ra
    amplitude = -xa[:, 12] / (vehicle.mass * (ra * ra + p_bar * p_bar + q_bar * q_bar))
    R = rotation_matrix(xa[:, 0], xa[:, 1], xa[:, 2])  # (n, 3, 3)
    offsets = np.empty((xa.shape[0], 5, 3))
    scale = amplitude.copy()
    for k in range(5):
        offsets[:, k] = scale[:, None] * (R[:, :, 0] * cx[:, None] + R[:, :, 1] * cy[:, None])
        cx, cy = -cy, cx
        scale = scale * ra
    ref[active] = np.einsum("nij,nkj->nik", gradients[active], offsets)
    return ref
