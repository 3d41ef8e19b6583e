"""The plant: rigid body + rotors + health + optional sensor noise, batched over vehicles."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .dynamics import state_derivative
from .mixing import mixer_matrix
from .rotors import RotorParams, saturate
from .vehicle import ParameterError, VehicleParams

__all__ = ["NoiseParams", "Plant", "PlantModels"]


@dataclass(frozen=True)
class NoiseParams:
    """Zero-mean Gaussian noise on the measured state (what odometry reports).

    Attributes (standard deviations): attitude rad, body_rate rad/s, position m, velocity m/s;
    seed for the generator.
    """

    attitude: float = 0.0
    body_rate: float = 0.0
    position: float = 0.0
    velocity: float = 0.0
    seed: int = 0

    def __post_init__(self):
        for name in ("attitude", "body_rate", "position", "velocity"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 <= value < np.inf):
                raise ParameterError(f"noise.{name}: must be a standard deviation in [0, inf), got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ParameterError(f"noise.seed: must be an integer ≥ 0, got {self.seed!r}")

    @property
    def enabled(self) -> bool:
        return any((self.attitude, self.body_rate, self.position, self.velocity))

    def std_vector(self) -> np.ndarray:
        return np.repeat([self.attitude, self.body_rate, self.position, self.velocity], 3)

    @classmethod
    def from_params(cls, params: Mapping) -> NoiseParams:
        kwargs = {}
        for name in ("attitude", "body_rate", "position", "velocity"):
            key = f"noise.{name}"
            if key in params:
                value = params[key]
                kwargs[name] = float(value) if isinstance(value, int) and not isinstance(value, bool) else value
        if "noise.seed" in params:
            kwargs["seed"] = params["noise.seed"]
        return cls(**kwargs)


class PlantModels:
    """One plant model per vehicle, as (N,) arrays that broadcast where :class:`Plant` uses scalars.

    Args:
        vehicles: N validated VehicleParams. rotors: N RotorParams (same length).

    Attributes: the VehicleParams fields as (N,) arrays (kg, kg·m², m, N·s/m, N·m·s/rad, m/s²);
    thrust_min, thrust_max, time_constant as (N, 1) arrays (N, N, s); mixer_t (N, 4, 4): each
    vehicle's eq. (2) matrix transposed; hover_thrust (N,), N.
    """

    def __init__(self, vehicles: list[VehicleParams], rotors: list[RotorParams]):
        if len(vehicles) != len(rotors) or not vehicles:
            raise ParameterError(f"plant models: need one vehicle and one rotor set per vehicle, got "
                                 f"{len(vehicles)} and {len(rotors)}")
        for name in ("mass", "inertia_x", "inertia_y", "inertia_z", "arm_length", "drag_thrust_ratio",
                     "translational_drag", "rotational_drag", "gravity"):
            setattr(self, name, np.array([getattr(v, name) for v in vehicles], dtype=float))
        for name in ("thrust_min", "thrust_max", "time_constant"):
            setattr(self, name, np.array([getattr(r, name) for r in rotors], dtype=float)[:, None])
        self.mixer_t = np.stack([mixer_matrix(v).T for v in vehicles])
        self.hover_thrust = self.mass * self.gravity

    def __len__(self) -> int:
        return self.mass.shape[0]


class Plant:
    """N quadrotors integrated with fixed-step RK4, rotor commands held over each step.

    Args:
        vehicle: rigid-body constants.
        rotors: thrust limits and motor lag.
        initial_state: shape (12,) or (N, 12).
        noise: sensor noise for :meth:`measure`.
        initial_thrusts: actual rotor thrusts at t = 0 when there is motor lag, N, (4,) or (N, 4);
            default hover (m g / 4 each).
        models: one plant model per vehicle (model mismatch sweeps); when given, it replaces
            ``vehicle`` and ``rotors`` in the dynamics, limits and lag.
        noise_seeds: (N,) each vehicle's noise seed: vehicle i's noise is then that of a one-vehicle
            plant with ``noise.seed = noise_seeds[i]``; None: one generator (``noise.seed``) for all.

    Attributes:
        state: (N, 12) true state.
        rotor_thrust: (N, 4) thrust each rotor produces before health is applied, N.
        health: (N, 4) in [0, 1]: 1 healthy, 0 total loss (thrust and its yaw torque scale by it).
        saturated_steps: (N, 4) count of steps each rotor's command was clipped.
        steps: number of steps taken.
    """

    def __init__(
        self,
        vehicle: VehicleParams,
        rotors: RotorParams,
        initial_state: np.ndarray,
        noise: NoiseParams | None = None,
        initial_thrusts: np.ndarray | None = None,
        models: PlantModels | None = None,
        noise_seeds: np.ndarray | None = None,
    ):
        self.vehicle = vehicle
        self.rotors = rotors
        self.models = models
        self.noise = noise or NoiseParams()
        state = np.atleast_2d(np.asarray(initial_state, dtype=float)).copy()
        if state.shape[-1] != 12:
            raise ParameterError(f"initial_state: expected 12 entries per vehicle, got shape {state.shape}")
        if not np.all(np.isfinite(state)):
            raise ParameterError("initial_state: must be finite")
        self.state = state
        n = state.shape[0]
        if models is not None and len(models) != n:
            raise ParameterError(f"models: {len(models)} plant models for {n} vehicles")
        hover = np.full((n, 4), vehicle.hover_thrust / 4.0) if models is None else \
            np.repeat((models.hover_thrust / 4.0)[:, None], 4, axis=1)
        self.rotor_thrust = hover if initial_thrusts is None else np.broadcast_to(initial_thrusts, (n, 4)).copy()
        self.health = np.ones((n, 4))
        self.saturated_steps = np.zeros((n, 4), dtype=np.int64)
        self.steps = 0
        self._mixer_t = mixer_matrix(vehicle).T
        self._rng = np.random.default_rng(self.noise.seed)
        if noise_seeds is not None and len(noise_seeds) != n:
            raise ParameterError(f"noise_seeds: {len(noise_seeds)} seeds for {n} vehicles")
        self._own_rngs = None if noise_seeds is None else [np.random.default_rng(int(s)) for s in noise_seeds]

    @property
    def size(self) -> int:
        return self.state.shape[0]

    def set_health(self, health: np.ndarray) -> None:
        """Rotor health (N, 4) or (4,), each in [0, 1]."""
        h = np.broadcast_to(np.asarray(health, dtype=float), self.health.shape)
        if not np.all((h >= 0) & (h <= 1)):
            raise ParameterError(f"health: each rotor's health must be in [0, 1], got {h.tolist()}")
        self.health = h.copy()

    def applied_thrusts(self) -> np.ndarray:
        """Thrust each rotor actually applies to the body now (health included), N, (N, 4)."""
        return self.rotor_thrust * self.health

    def _derivative(self, x: np.ndarray, thrust: np.ndarray, command: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.models is not None:
            return self._derivative_per_vehicle(x, thrust, command)
        wrench = (thrust * self.health) @ self._mixer_t
        dx = state_derivative(x, wrench, self.vehicle)
        if self.rotors.time_constant > 0:
            dthrust = (command - thrust) / self.rotors.time_constant
        else:
            dthrust = np.zeros_like(thrust)
        return dx, dthrust

    def _derivative_per_vehicle(self, x: np.ndarray, thrust: np.ndarray,
                                command: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        m = self.models
        wrench = np.einsum("ni,nij->nj", thrust * self.health, m.mixer_t)
        dx = state_derivative(x, wrench, m)
        lagged = m.time_constant > 0
        dthrust = np.where(lagged, (command - thrust) / np.where(lagged, m.time_constant, 1.0), 0.0)
        return dx, dthrust

    def step(self, command: np.ndarray, dt: float) -> None:
        """Advance dt seconds with rotor thrust commands (N, 4) or (4,), N, held constant.

        Commands are clipped to the rotor limits (counted in ``saturated_steps``); non-finite
        commands are rejected, never integrated.
        """
        command = np.broadcast_to(np.asarray(command, dtype=float), (self.size, 4))
        if not np.all(np.isfinite(command)):
            raise ValueError("rotor thrust command: non-finite values are never integrated")
        if self.models is not None:
            return self._step_per_vehicle(command, dt)
        command, clipped = saturate(command, self.rotors)
        self.saturated_steps += clipped
        if self.rotors.time_constant == 0:
            self.rotor_thrust = command.copy()
        x0, f0 = self.state, self.rotor_thrust
        k1x, k1f = self._derivative(x0, f0, command)
        k2x, k2f = self._derivative(x0 + 0.5 * dt * k1x, f0 + 0.5 * dt * k1f, command)
        k3x, k3f = self._derivative(x0 + 0.5 * dt * k2x, f0 + 0.5 * dt * k2f, command)
        k4x, k4f = self._derivative(x0 + dt * k3x, f0 + dt * k3f, command)
        self.state = x0 + (dt / 6.0) * (k1x + 2 * k2x + 2 * k3x + k4x)
        if self.rotors.time_constant > 0:
            self.rotor_thrust = f0 + (dt / 6.0) * (k1f + 2 * k2f + 2 * k3f + k4f)
        self.steps += 1

    def _step_per_vehicle(self, command: np.ndarray, dt: float) -> None:
        """:meth:`step` with each vehicle's own plant model (the same RK4, limits and lag)."""
        m = self.models
        clipped_command = np.clip(command, m.thrust_min, m.thrust_max)
        self.saturated_steps += clipped_command != command
        command = clipped_command
        lagged = m.time_constant > 0
        x0, f0 = self.state, np.where(lagged, self.rotor_thrust, command)
        k1x, k1f = self._derivative(x0, f0, command)
        k2x, k2f = self._derivative(x0 + 0.5 * dt * k1x, f0 + 0.5 * dt * k1f, command)
        k3x, k3f = self._derivative(x0 + 0.5 * dt * k2x, f0 + 0.5 * dt * k2f, command)
        k4x, k4f = self._derivative(x0 + dt * k3x, f0 + dt * k3f, command)
        self.state = x0 + (dt / 6.0) * (k1x + 2 * k2x + 2 * k3x + k4x)
        self.rotor_thrust = np.where(lagged, f0 + (dt / 6.0) * (k1f + 2 * k2f + 2 * k3f + k4f), f0)
        self.steps += 1

    def measure(self) -> np.ndarray:
        """The state as a sensor reports it (true state plus the configured noise), (N, 12)."""
        if not self.noise.enabled:
            return self.state.copy()
        if self._own_rngs is not None:
            draws = np.stack([g.standard_normal(12) for g in self._own_rngs])
        else:
            draws = self._rng.standard_normal(self.state.shape)
        return self.state + draws * self.noise.std_vector()
