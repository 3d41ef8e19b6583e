"""The recovery phase after a rotor failure: a receding-horizon optimal controller (real-time iteration).

Why this module exists. In the first second after a mid-flight failure the vehicle has almost no spin,
so the three-rotor law's one-sided torque has no gyroscopic authority yet; its commands saturate and
the excursion is set by that transient (0.85 m on realistic.yaml, docs/feasible_control.md §6b). The
optimal open-loop recovery from the same state is 2–4× smaller, and the strategy it finds (both
adjacent rotors at f_max for the fastest spin-up, then the pair's difference pitching into the
gyroscopic brake, the opposite rotor near 0 N) is not a law of the seed's form. So for ``duration``
seconds after the announcement the follower hands the rotors to this controller, which re-plans the
live rotors' commands every ``interval`` seconds over a ``horizon``, from the measured state, and then
hands back to the three-rotor law.

The problem solved at each re-plan, over n = horizon/interval intervals with the commands u_k held
(zero-order hold) through the motor lag:

    min  Σ_k h (w_d |p_k − σ(λ*(p_k))|² + w_v |v_k − v_d t_k|² + w_ω (p_k² + q_k²)) + w_s Σ_k |u_k − u_{k−1}|²
    s.t. (x, f)_{k+1} = Φ((x, f)_k, u_k)   (RK4 of the plant's eq. (1) and rotor lag, ``substep`` s)
         f_min ≤ u_k ≤ f_max, the failed rotor at f_min

with λ*(p) the closest point, t_k the unit tangent there and v_d the speed profile. It is solved by a
real-time iteration (Diehl et al. 2005): each re-plan linearizes once (the exact derivatives of Φ's RK4
steps, all intervals batched), condenses by single shooting and solves the box-constrained Gauss–Newton QP
exactly (projected Newton, :func:`box_qp`), warm-started from the previous plan shifted by one
interval. Every command it returns is within [f_min, f_max] by construction (the QP's bounds).

The model assumes the announced rotor dead (health 0): the follower is told which rotor failed, not
how much of it is left; a residual thrust acts as a disturbance the re-plans absorb. The rotors' lag
states are the controller's own estimate, its past commands run through the lag model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from ftquad_sim.dynamics import state_derivative
from ftquad_sim.mixing import mixer_matrix
from ftquad_sim.rotors import RotorParams
from ftquad_sim.vehicle import ParameterError, VehicleParams

from ftquad_control.geometry.paths import Path
from ftquad_control.geometry.speed_profile import SpeedProfile

__all__ = ["RECOVERY_KEYS", "RecoverySettings", "RecoveryMPC", "box_qp", "extended_jacobian", "interval_map",
           "rotor_bounds"]

STATE = 16  # the 12-state of eq. (1), then the four rotors' thrusts (lag states), N


#: RecoverySettings field → its params-file key
RECOVERY_KEYS = {name: f"controller.recovery_{name}" for name in (
    "duration", "horizon", "interval", "substep", "distance_weight", "velocity_weight", "rate_weight", "slew_weight",
    "tilt_weight", "distance_scale", "step_limit")}


@dataclass(frozen=True)
class RecoverySettings:
    """The recovery phase (``controller.recovery_*`` in a params file).

    Attributes:
        duration: how long after the announcement the recovery flies, s (0: no recovery phase, the
            three-rotor law at once as the seed).
        horizon: planning horizon, s.
        interval: re-plan interval and command hold, s (a multiple of the control period).
        substep: RK4 step of the prediction model, s.
        distance_weight: w_d, 1/(m²·s).
        velocity_weight: w_v, s/m² (per (m/s)² per s).
        rate_weight: w_ω, per (rad/s)² per s.
        slew_weight: w_s, per N².
    """

    duration: float = 0.0
    horizon: float = 1.2
    interval: float = 0.03
    substep: float = 0.01
    distance_weight: float = 300.0
    velocity_weight: float = 0.3
    rate_weight: float = 0.1
    slew_weight: float = 1e-4
    tilt_weight: float = 0.0
    distance_scale: float = 1e9
    step_limit: float = 1e9

    def __post_init__(self):
        ranges = {"duration": (0.0, 60.0), "horizon": (1e-3, 10.0), "interval": (1e-3, 1.0),
                  "substep": (1e-4, 0.1), "distance_weight": (0.0, 1e9), "velocity_weight": (0.0, 1e9),
                  "rate_weight": (0.0, 1e9), "slew_weight": (0.0, 1e9), "tilt_weight": (0.0, 1e9),
                  "distance_scale": (1e-3, 1e9), "step_limit": (1e-3, 1e9)}
        for name, (lo, hi) in ranges.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (lo <= value <= hi):
                raise ParameterError(f"{RECOVERY_KEYS[name]}: expected a number in [{lo:g}, {hi:g}], "
                                     f"got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.horizon < self.interval:
            raise ParameterError(f"controller.recovery_horizon: must be at least the interval "
                                 f"({self.interval:g} s), got {self.horizon:g} s")

    @property
    def enabled(self) -> bool:
        return self.duration > 0.0

    @property
    def steps(self) -> int:
        """n, the number of intervals in the horizon."""
        return max(1, int(round(self.horizon / self.interval)))


def _extended_derivative(z: np.ndarray, u: np.ndarray, vehicle: VehicleParams, mixer_t: np.ndarray,
                         health: np.ndarray, time_constant: float) -> np.ndarray:
    """ż (..., 16) of the extended state: eq. (1) with the wrench of the rotors' thrusts times their health,
    and the lag ḟ = (u − f)/τ_m (τ_m = 0: the thrust is the command u, ḟ = 0)."""
    thrust = z[..., 12:16] if time_constant > 0.0 else u
    out = np.empty(np.broadcast_shapes(z.shape, u.shape[:-1] + (STATE,)))
    out[..., :12] = state_derivative(z[..., :12], (thrust * health) @ mixer_t, vehicle)
    out[..., 12:16] = (u - z[..., 12:16]) / time_constant if time_constant > 0.0 else 0.0
    return out


def extended_jacobian(z: np.ndarray, u: np.ndarray, vehicle: VehicleParams, mixer_t: np.ndarray,
                      health: np.ndarray, time_constant: float) -> tuple[np.ndarray, np.ndarray]:
    """∂ż/∂z (..., 16, 16) and ∂ż/∂u (..., 16, 4) of :func:`_extended_derivative`, analytic."""
    shape = np.broadcast_shapes(z.shape[:-1], u.shape[:-1])
    jz = np.zeros(shape + (STATE, STATE))
    ju = np.zeros(shape + (STATE, 4))
    phi, theta, psi = z[..., 0], z[..., 1], z[..., 2]
    p, q, r = z[..., 3], z[..., 4], z[..., 5]
    c1, s1, c2, s2, c3, s3 = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    a, b = q * s1 + r * c1, q * c1 - r * s1  # b = ∂a/∂φ, −a = ∂b/∂φ
    t2, sec = s2 / c2, 1.0 / c2
    jz[..., 0, 0], jz[..., 0, 1], jz[..., 0, 3] = b * t2, a * sec * sec, 1.0
    jz[..., 0, 4], jz[..., 0, 5] = s1 * t2, c1 * t2
    jz[..., 1, 0], jz[..., 1, 4], jz[..., 1, 5] = -a, c1, -s1
    jz[..., 2, 0], jz[..., 2, 1], jz[..., 2, 4], jz[..., 2, 5] = b * sec, a * t2 * sec, s1 * sec, c1 * sec
    ix, iy, iz, kr = vehicle.inertia_x, vehicle.inertia_y, vehicle.inertia_z, vehicle.rotational_drag
    jz[..., 3, 3], jz[..., 3, 4], jz[..., 3, 5] = -kr / ix, (iy - iz) * r / ix, (iy - iz) * q / ix
    jz[..., 4, 3], jz[..., 4, 4], jz[..., 4, 5] = (iz - ix) * r / iy, -kr / iy, (iz - ix) * p / iy
    jz[..., 5, 3], jz[..., 5, 4], jz[..., 5, 5] = (ix - iy) * q / iz, (ix - iy) * p / iz, -kr / iz
    for j in range(3):
        jz[..., 6 + j, 9 + j] = 1.0
    m = vehicle.mass
    thrust = z[..., 12:16] if time_constant > 0.0 else u
    specific = ((thrust * health) @ mixer_t)[..., 0] / m  # τf / m
    direction = np.stack([c1 * s2 * c3 + s1 * s3, c1 * s2 * s3 - s1 * c3, c1 * c2], axis=-1)  # R e3
    d_angles = np.stack([np.stack([-s1 * s2 * c3 + c1 * s3, c1 * c2 * c3, -c1 * s2 * s3 + s1 * c3], axis=-1),
                         np.stack([-s1 * s2 * s3 - c1 * c3, c1 * c2 * s3, c1 * s2 * c3 + s1 * s3], axis=-1),
                         np.stack([-s1 * c2, -c1 * s2, np.zeros_like(c1)], axis=-1)], axis=-2)  # ∂(R e3)/∂(φ, θ, ψ)
    jz[..., 9:12, 0:3] = -specific[..., None, None] * d_angles
    for j in range(3):
        jz[..., 9 + j, 9 + j] = -vehicle.translational_drag / m
    # ∂ẋ/∂(wrench): τf along −R e3 / m, the torques through I⁻¹; the wrench is M (f ∘ health)
    dwrench = np.zeros(shape + (12, 4))
    dwrench[..., 9:12, 0] = -direction / m
    dwrench[..., 3, 1], dwrench[..., 4, 2], dwrench[..., 5, 3] = 1.0 / ix, 1.0 / iy, 1.0 / iz
    dthrust = dwrench @ (mixer_t.T * health[None, :])  # (..., 12, 4): per rotor thrust
    if time_constant > 0.0:
        jz[..., :12, 12:16] = dthrust
        for j in range(4):
            jz[..., 12 + j, 12 + j] = -1.0 / time_constant
            ju[..., 12 + j, j] = 1.0 / time_constant
    else:
        ju[..., :12, :] = dthrust
    return jz, ju


def interval_map(z: np.ndarray, u: np.ndarray, vehicle: VehicleParams, mixer_t: np.ndarray, health: np.ndarray,
                 time_constant: float, interval: float, substep: float, sensitivities: bool = False):
    """Φ: the extended states z (..., 16) after ``interval`` s with rotor commands u (..., 4), N, held.

    RK4 in ⌈interval/substep⌉ equal steps of eq. (1) with the wrench of the rotors' thrusts times their
    health, and the first-order lag ḟ = (u − f)/τ_m (τ_m = 0: the thrust is the command).
    ``sensitivities``: also ∂Φ/∂z (..., 16, 16) and ∂Φ/∂u (..., 16, 4), the exact derivatives of these RK4
    steps (their variational equations, stage by stage: K_s = J_z(z_s) T_s + J_u(z_s) [0 I]).
    """
    steps = max(1, int(math.ceil(interval / substep - 1e-9)))
    dt = interval / steps

    def derivative(zz: np.ndarray) -> np.ndarray:
        return _extended_derivative(zz, u, vehicle, mixer_t, health, time_constant)

    if not sensitivities:
        for _ in range(steps):
            k1 = derivative(z)
            k2 = derivative(z + 0.5 * dt * k1)
            k3 = derivative(z + 0.5 * dt * k2)
            k4 = derivative(z + dt * k3)
            z = z + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if time_constant == 0.0:
            z = z.copy()
            z[..., 12:16] = u
        return z
    shape = np.broadcast_shapes(z.shape[:-1], u.shape[:-1])
    z = np.broadcast_to(z, shape + (STATE,))
    tangent = np.zeros(shape + (STATE, STATE + 4))  # ∂z/∂(z0, u)
    tangent[..., :, :STATE] = np.eye(STATE)
    command = np.zeros((4, STATE + 4))
    command[:, STATE:] = np.eye(4)

    def stage(zz: np.ndarray, tt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        jz, ju = extended_jacobian(zz, u, vehicle, mixer_t, health, time_constant)
        return derivative(zz), jz @ tt + ju @ command

    for _ in range(steps):
        k1, t1 = stage(z, tangent)
        k2, t2 = stage(z + 0.5 * dt * k1, tangent + 0.5 * dt * t1)
        k3, t3 = stage(z + 0.5 * dt * k2, tangent + 0.5 * dt * t2)
        k4, t4 = stage(z + dt * k3, tangent + dt * t3)
        z = z + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        tangent = tangent + (dt / 6.0) * (t1 + 2.0 * t2 + 2.0 * t3 + t4)
    if time_constant == 0.0:
        z = z.copy()
        z[..., 12:16] = u
        tangent[..., 12:16, :] = command
    return z, tangent[..., :STATE], tangent[..., STATE:]


def box_qp(hessian: np.ndarray, gradient: np.ndarray, lower: np.ndarray, upper: np.ndarray,
           iterations: int = 100, tolerance: float = 1e-10) -> np.ndarray:
    """argmin ½ dᵀ H d + gᵀ d subject to lower ≤ d ≤ upper (H symmetric positive definite).

    Projected Newton (Bertsekas 1982): the variables at a bound whose gradient pushes outwards are held,
    Newton's step is taken on the others and projected back onto the box with an Armijo backtrack. For a
    strictly convex QP it ends at the unique minimizer in finitely many active-set changes. A free block
    singular to machine precision gives NaN (no step).
    """
    d = np.clip(np.zeros_like(gradient), lower, upper)

    def cost(v: np.ndarray) -> float:
        return float(0.5 * v @ hessian @ v + gradient @ v)

    for _ in range(iterations):
        g = hessian @ d + gradient
        span = np.maximum(upper - lower, 1.0)
        at_lower = (d <= lower + 1e-12 * span) & (g > 0.0)
        at_upper = (d >= upper - 1e-12 * span) & (g < 0.0)
        free = ~(at_lower | at_upper)
        step = np.zeros_like(d)
        if np.any(free):
            h_ff = hessian[np.ix_(free, free)]
            try:
                step[free] = -np.linalg.solve(h_ff, g[free])
            except np.linalg.LinAlgError:  # singular to machine precision: no step (the re-plan holds)
                return np.full_like(gradient, np.nan)
        alpha, c0 = 1.0, cost(d)
        while True:
            trial = np.clip(d + alpha * step, lower, upper)
            if cost(trial) <= c0 + 1e-4 * g @ (trial - d) or alpha < 1e-10:
                break
            alpha *= 0.5
        moved = np.max(np.abs(trial - d)) if d.size else 0.0
        d = trial
        if moved <= tolerance * (1.0 + np.max(np.abs(d))):
            break
    return d


def rotor_bounds(rotors: RotorParams, rotor: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The model's rotor health (4,) with ``rotor`` (1..4) dead, and the command bounds lower, upper (4,), N:
    [f_min, f_max] for the live rotors, the dead one held at max(f_min, 0)."""
    health = np.ones(4)
    health[rotor - 1] = 0.0
    lower = np.full(4, float(rotors.thrust_min))
    upper = np.full(4, float(rotors.thrust_max))
    upper[rotor - 1] = lower[rotor - 1] = max(float(rotors.thrust_min), 0.0) if math.isfinite(
        rotors.thrust_min) else 0.0
    return health, lower, upper


class RecoveryMPC:
    """The recovery controller of one vehicle after rotor ``rotor`` (1..4) failed.

    Args:
        vehicle, rotors: the controller's model (rotor limits and motor lag).
        path, speed: the path σ and its speed profile v_d(π).
        rotor: the announced failed rotor (modelled dead).
        settings: horizon, interval, weights.
        engine: "numpy" (this module: the reference) or "compiled" (each re-plan is one call of its numba
            twin, :func:`ftquad_control.compiled.recovery_kernel.replan_compiled`; same steps and formulas).
        law_data: the compiled engine's path and speed tables (a follower's
            :class:`~ftquad_control.compiled.law_kernel.LawData`); None: built here.
    """

    def __init__(self, vehicle: VehicleParams, rotors: RotorParams, path: Path, speed: SpeedProfile, rotor: int,
                 settings: RecoverySettings, engine: str = "numpy", law_data=None):
        if rotor not in (1, 2, 3, 4):
            raise ValueError(f"rotor: expected 1..4, got {rotor!r}")
        self.vehicle, self.rotors, self.path, self.speed = vehicle, rotors, path, speed
        self.settings = settings
        self.rotor = rotor
        self.health, self.lower, self.upper = rotor_bounds(rotors, rotor)
        self.mixer_t = mixer_matrix(vehicle).T
        self.n = settings.steps
        self.live = np.flatnonzero(self.health > 0.0)
        self.plan: np.ndarray | None = None  # (n, 4) commands, N
        self.lam: np.ndarray | None = None  # (n + 1,) projection warm starts
        self.previous_command: np.ndarray | None = None
        self.nodes: np.ndarray | None = None  # (n + 1, 16) the prediction (multiple-shooting nodes)
        self.engine = engine
        self._substeps = max(1, int(math.ceil(settings.interval / settings.substep - 1e-9)))
        if engine == "compiled":
            from ftquad_control.compiled.law_kernel import law_data as build_law_data
            from ftquad_control.compiled.law_kernel import new_scratch
            from ftquad_control.compiled.recovery_kernel import (
                interval_map_batch,
                recovery_constants,
                replan_compiled,
                rollout_batch,
            )
            from ftquad_control.laws.gains import Gains

            self._pc, self._rc = recovery_constants(vehicle, rotors, settings)
            self._kernels = interval_map_batch, rollout_batch, replan_compiled
            self._law = law_data if law_data is not None else build_law_data(vehicle, path, speed, Gains())
            self._scratch = new_scratch(self._law)
        elif engine != "numpy":
            raise ValueError(f"engine: expected 'numpy' or 'compiled', got {engine!r}")

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) the model's kernels now, so the first re-plan after a
        failure does not wait for them (a node calls this at start-up)."""
        z = np.zeros(STATE)
        self._phi(z[None], np.zeros((1, 4)))
        self.rollout(z, np.zeros((1, 1, 4)))
        if self.engine == "compiled":
            z[8] = 1.0
            self.start(z, math.nan, np.zeros(4))
            self.replan(z)
            self.plan = None

    def _phi(self, z: np.ndarray, u: np.ndarray) -> np.ndarray:
        s = self.settings
        if self.engine == "compiled":
            shape = np.broadcast_shapes(z.shape[:-1], u.shape[:-1])
            zz = np.ascontiguousarray(np.broadcast_to(z, shape + (STATE,)).reshape(-1, STATE), dtype=float)
            uu = np.ascontiguousarray(np.broadcast_to(u, shape + (4,)).reshape(-1, 4), dtype=float)
            out = np.empty_like(zz)
            self._kernels[0](self._pc, self.health, zz, uu, s.interval, self._substeps, out)
            return out.reshape(shape + (STATE,))
        return interval_map(z, u, self.vehicle, self.mixer_t, self.health, self.rotors.time_constant,
                            s.interval, s.substep)

    def rollout(self, z0: np.ndarray, plan: np.ndarray) -> np.ndarray:
        """Predicted extended states (..., n + 1, 16) from z0 (16,) under plans (..., n, 4)."""
        n = plan.shape[-2]
        if self.engine == "compiled":
            plans = np.ascontiguousarray(plan.reshape(-1, n, 4), dtype=float)
            out = np.empty((len(plans), n + 1, STATE))
            self._kernels[1](self._pc, self.health, np.ascontiguousarray(z0, dtype=float), plans,
                             self.settings.interval, self._substeps, out)
            return out.reshape(plan.shape[:-2] + (n + 1, STATE))
        out = np.empty(plan.shape[:-2] + (n + 1, STATE))
        out[..., 0, :] = z0
        for k in range(n):
            out[..., k + 1, :] = self._phi(out[..., k, :], plan[..., k, :])
        return out

    def cost(self, nodes: np.ndarray, plan: np.ndarray) -> np.ndarray:
        """The objective (...,) of predictions (..., n + 1, 16) under their plans (..., n, 4)."""
        batch = nodes.shape[:-2]
        flat = nodes.reshape((-1,) + nodes.shape[-2:])
        lam = np.broadcast_to(self.lam, (len(flat), self.n + 1)).copy()
        res, _, _ = self._residuals(flat[:, 1:, :].reshape(-1, STATE), lam[:, 1:].reshape(-1))
        total = np.sum(res.reshape(len(flat), -1) ** 2, axis=1).reshape(batch)
        if self.settings.slew_weight > 0.0:
            full = np.concatenate([np.broadcast_to(self.previous_command, batch + (1, 4)), plan], axis=-2)
            total = total + self.settings.slew_weight * np.sum(np.diff(full[..., self.live], axis=-2) ** 2,
                                                               axis=(-2, -1))
        return total

    def linearize(self, z: np.ndarray, plan: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Φ(z_k, u_k) (n, 16), A_k = ∂Φ/∂z (n, 16, 16) and B_k = ∂Φ/∂u (n, 16, 4) at the nodes z (n, 16)
        and commands (n, 4): the exact derivatives of the model's RK4 steps, all intervals in one batch."""
        n = len(plan)
        s = self.settings
        return interval_map(z[:n], plan, self.vehicle, self.mixer_t, self.health, self.rotors.time_constant,
                            s.interval, s.substep, sensitivities=True)

    def _residuals(self, nodes: np.ndarray, lam_guess: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Stage residuals (K, 9) at nodes (K, 16), their Jacobians (K, 9, 16) with respect to the nodes,
        and the nodes' closest points λ* (K,) from the warm starts ``lam_guess``."""
        s = self.settings
        h = s.interval
        lam = self.path.project(nodes[:, 6:9].T, lam_guess)
        sig = self.path.sample(lam)
        d1 = np.stack(np.broadcast_arrays(lam, *self.path.dsigma(lam))[1:], axis=-1)
        tangent = d1 / np.linalg.norm(d1, axis=1, keepdims=True)
        v_ref = self.speed.derivatives(self.path.arc_length(lam))[0]
        wd, wv, ww, wt = (math.sqrt(h * w) for w in (s.distance_weight, s.velocity_weight, s.rate_weight,
                                                      s.tilt_weight))
        error = nodes[:, 6:9] - sig
        # Huber by reweighting: beyond distance_scale the distance costs linearly, not quadratically
        distance = np.linalg.norm(error, axis=1)
        huber = np.sqrt(np.minimum(1.0, s.distance_scale / np.maximum(distance, 1e-300)))[:, None]
        cos_tilt = np.cos(nodes[:, 0]) * np.cos(nodes[:, 1])
        res = np.concatenate([wd * huber * error, wv * (nodes[:, 9:12] - v_ref[:, None] * tangent),
                              ww * nodes[:, 3:5], wt * (1.0 - cos_tilt)[:, None]], axis=1)
        jac = np.zeros((len(nodes), 9, STATE))
        # d|p − σ(λ*(p))|²/2 / dp = p − σ(λ*): the normal projector is the distance residual's Jacobian
        jac[:, 0:3, 6:9] = wd * huber[:, :, None] * (np.eye(3)[None] - tangent[:, :, None] * tangent[:, None, :])
        jac[:, 3:6, 9:12] = wv * np.eye(3)[None]
        jac[:, 6, 3] = ww
        jac[:, 7, 4] = ww
        jac[:, 8, 0] = wt * np.sin(nodes[:, 0]) * np.cos(nodes[:, 1])
        jac[:, 8, 1] = wt * np.cos(nodes[:, 0]) * np.sin(nodes[:, 1])
        return res, jac, lam

    def start(self, z0: np.ndarray, lam0: float, command: np.ndarray) -> None:
        """Begin a recovery from the extended state z0 (16,), the projection warm start λ0 and the last
        rotor commands (4,), N, which the first plan holds."""
        held = np.clip(np.asarray(command, dtype=float), self.lower, self.upper)
        self.plan = np.repeat(held[None], self.n, axis=0)
        self.previous_command = held.copy()
        self.lam = np.full(self.n + 1, float(lam0))
        self.nodes = None

    def replan(self, z0: np.ndarray) -> np.ndarray:
        """One real-time iteration from the (estimated) extended state z0 (16,): the commands (4,), N,
        to hold over the next interval, each within [f_min, f_max]. The plan shifts by one interval
        (:meth:`condense`, then the Gauss–Newton QP on the stage residuals, solved by :func:`box_qp`)."""
        if self.plan is None:
            raise RuntimeError("RecoveryMPC.replan before start")
        if self.engine == "compiled":
            return self._replan_compiled(z0)
        s = self.settings
        n = self.n
        plan = self.plan
        condensed = self.condense(z0)
        if condensed is None:
            return self._hold()
        nodes, sens, affine = condensed
        live = self.live
        m = len(live)
        res, jac, self.lam[1:] = self._residuals(nodes[1:], self.lam[1:])
        rows = [(res + np.einsum("kij,kj->ki", jac, affine[1:])).reshape(-1)]
        jac_u = [np.einsum("kij,kjc->kic", jac, sens[1:]).reshape(-1, n * m)]
        if s.slew_weight > 0.0:
            ws = math.sqrt(s.slew_weight)
            full = np.vstack([self.previous_command[live][None], plan[:, live]])
            rows.append(ws * (full[1:] - full[:-1]).reshape(-1))
            diff = np.zeros((n * m, n * m))
            diff[np.arange(n * m), np.arange(n * m)] = ws
            diff[np.arange(m, n * m), np.arange(n * m - m)] = -ws
            jac_u.append(diff)
        r = np.concatenate(rows)
        jm = np.vstack(jac_u)
        with np.errstate(over="ignore", invalid="ignore"):  # a state far beyond any flight: held below
            hessian = jm.T @ jm + 1e-9 * np.eye(n * m)
            gradient = jm.T @ r
        if not (np.all(np.isfinite(hessian)) and np.all(np.isfinite(gradient))):
            return self._hold()  # e.g. body rates far beyond any flight: no QP to solve
        current = plan[:, live].reshape(-1)
        lo, hi = np.tile(self.lower[live], n), np.tile(self.upper[live], n)
        limit = s.step_limit  # a trust region: no command moves more than this per re-plan
        step = box_qp(hessian, gradient, np.maximum(lo - current, -limit), np.minimum(hi - current, limit))
        if not np.all(np.isfinite(step)):
            return self._hold()
        # a line search on the nonlinear prediction from z0: the step, or a fraction of it, or none
        fractions = np.array([1.0, 0.5, 0.25, 0.0])
        plans = np.repeat(plan[None], len(fractions), axis=0)
        plans[:, :, live] = np.clip(current[None] + fractions[:, None] * step[None], lo, hi).reshape(-1, n, m)
        predictions = self.rollout(z0, plans)
        costs = self.cost(predictions, plans)
        costs = np.where(np.isfinite(costs), costs, np.inf)
        best = int(np.argmin(costs))
        new, nodes = plans[best], predictions[best]
        command = new[0].copy()
        last = self._phi(nodes[-1], new[-1])
        self.nodes = np.vstack([nodes[1:], last[None]])
        self.plan = np.vstack([new[1:], new[-1:]])
        self.lam = np.concatenate([self.lam[1:], self.lam[-1:]])
        self.previous_command = command.copy()
        return command

    def _replan_compiled(self, z0: np.ndarray) -> np.ndarray:
        nodes = np.full((self.n + 1, STATE), np.nan) if self.nodes is None else np.array(self.nodes, dtype=float)
        plan, lam = np.array(self.plan, dtype=float), np.array(self.lam, dtype=float)
        previous = np.array(self.previous_command, dtype=float)
        command = self._kernels[2](self._pc, self.health, self._law, self._rc, self.live.astype(np.int64),
                                   self.lower, self.upper, np.ascontiguousarray(z0, dtype=float), plan, nodes, lam,
                                   previous, self._scratch)
        self.plan, self.lam, self.previous_command = plan, lam, previous
        self.nodes = nodes if np.all(np.isfinite(nodes)) else None
        return command

    def condense(self, z0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """The prediction linearized about the current plan, from z0 (16,): nodes z̄ (n + 1, 16), S
        (n + 1, 16, n·m) and s (n + 1, 16) with z_k ≈ z̄_k + S_k δU + s_k for a change δU of the live
        rotors' commands (m of them, interval-major); None where the linearization is not finite.

        Multiple shooting: the nodes are the previous iteration's, shifted, the first replaced by z0;
        s carries the defects Φ(z̄_k, u_k) − z̄_{k+1}, so one batched evaluation of Φ linearizes the
        whole horizon. Nodes that are not finite restart from a rollout.
        """
        n, plan = self.n, self.plan
        if self.nodes is None or not np.all(np.isfinite(self.nodes)):
            self.nodes = self.rollout(z0, plan)
        nodes = self.nodes.copy()
        nodes[0] = z0
        base, a, b = self.linearize(nodes[:-1], plan)
        if not (np.all(np.isfinite(base)) and np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            return None
        live = self.live
        m = len(live)
        sens = np.zeros((n + 1, STATE, n * m))
        affine = np.zeros((n + 1, STATE))
        for k in range(n):
            affine[k + 1] = a[k] @ affine[k] + (base[k] - nodes[k + 1])
            sens[k + 1] = a[k] @ sens[k]
            sens[k + 1][:, k * m:(k + 1) * m] += b[k][:, live]
        return nodes, sens, affine

    def _hold(self) -> np.ndarray:
        """The previous command again, the plan restarted from it (a linearization that is not finite)."""
        self.plan = np.repeat(self.previous_command[None], self.n, axis=0)
        self.nodes = None
        return self.previous_command.copy()
