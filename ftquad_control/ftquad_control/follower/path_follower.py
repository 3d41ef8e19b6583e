"""The path follower: both laws, the dynamic compensator (τf, τ̇f) and the switch between them.

The compensator states τf and τ̇f are the controller's own (the seed's ζ in eq. 5): both laws use
them, so switching from the nominal law to the three-rotor law is continuous in thrust (bumpless).
Each control period T the law gives u = (u_d, w) at the current state; the compensator integrates
τ̈f = u_d exactly over the period, and the command held over it is the period-average thrust
τf + τ̇f T/2 + u_d T²/6 with the torques w, realized by the rotor mixing of the active mode.
"""

from __future__ import annotations

import warnings

import numpy as np
from ftquad_sim.rotors import RotorParams
from ftquad_sim.vehicle import VehicleParams

from ftquad_control.compiled import EngineError, resolve_engine
from ftquad_control.follower.command import NOMINAL, FollowerCommand, lag_lead, position_filter_gain
from ftquad_control.geometry.paths import Path
from ftquad_control.geometry.speed_profile import SpeedProfile
from ftquad_control.laws.allocation import allocate, check_allocation
from ftquad_control.laws.coning import ConingSettings
from ftquad_control.laws.gains import Gains
from ftquad_control.laws.nominal_law import NominalLaw
from ftquad_control.laws.recovery_mpc import RecoveryMPC, RecoverySettings
from ftquad_control.laws.three_rotor_law import ThreeRotorLaw
from ftquad_control.laws.transverse_feedback import Linearization, SingularityLimits

__all__ = ["PathFollower", "FollowerCommand", "NOMINAL", "lag_lead"]


class PathFollower:
    """Stateful controller for N vehicles (batched).

    Args:
        vehicle, path, speed, gains, limits: as for the laws (the three-rotor laws fly
            ``gains.after_failure()``: the fault poles where they are set).
        rotors: limits applied to the rotor commands (never command beyond them).
        control_period: T, s.
        initial_thrust: τf at start, N (hover: m g).
        size: number of vehicles N.
        fault_tolerant: if False the nominal law stays in charge after an announced fault
            (the baseline the seed improves on).
        coning: the coning reference of the three-rotor laws (None: the seed's law exactly).
        lag_compensation: command f + (τ_m/T)·Δ̄ instead of f, with τ_m the rotors' motor time constant
            and Δ̄ the thrust step per period f − f_prev low-passed at ``lag_bandwidth``: the lead that
            cancels a first-order lag for commands smooth over T (then allocated within the limits like
            any command). False: the laws' thrusts as they are.
        lag_bandwidth: ω_f of that low-pass, rad/s (it bounds the lead's gain on measurement noise).
        position_filter_bandwidth: ω_c of the complementary position filter the laws see instead of the
            measured position (:func:`~ftquad_control.follower.command.position_filter_gain`), rad/s;
            0: the measured position as it is (the seed's law).
        allocation: how wanted thrusts become commands within the rotor limits
            (:mod:`ftquad_control.laws.allocation`): "priority" (keep the total thrust, then the
            two-sided torque, in the three-rotor modes) or "clip" (each rotor on its own). Equal where
            no limit binds.
        engine: "compiled" (numba kernels, :mod:`ftquad_control.compiled`) or "numpy" (the laws'
            reference code); default compiled when numba imports. Both give the same commands.
        recovery: the recovery phase after an announced failure (:mod:`ftquad_control.laws.recovery_mpc`):
            for ``recovery.duration`` s the rotors fly the receding-horizon plan, then the three-rotor law,
            its compensator restarted at the rotors' thrust. None or duration 0: the three-rotor law at once.
            Each re-plan runs on the follower's engine.
    """

    def __init__(
        self,
        vehicle: VehicleParams,
        path: Path,
        speed: SpeedProfile,
        gains: Gains,
        rotors: RotorParams,
        control_period: float,
        initial_thrust: float,
        size: int = 1,
        limits: SingularityLimits | None = None,
        fault_tolerant: bool = True,
        engine: str | None = None,
        coning: ConingSettings | None = None,
        lag_compensation: bool = False,
        lag_bandwidth: float = 100.0,
        allocation: str = "priority",
        position_filter_bandwidth: float = 0.0,
        recovery: RecoverySettings | None = None,
    ):
        self.vehicle = vehicle
        self.speed = speed
        self.path = path
        self.rotors = rotors
        self.period = float(control_period)
        self.fault_tolerant = fault_tolerant
        self.coning = coning or ConingSettings()
        self.allocation = check_allocation(allocation)
        self.lead, self.lead_alpha = lag_lead(rotors.time_constant, self.period, lag_compensation, lag_bandwidth)
        self.thrust_prev = np.full((size, 4), np.nan)  # the lead's previous period thrusts, N (NaN: none)
        self.thrust_step = np.zeros((size, 4))  # its low-passed step per period, N
        self.position_gain = position_filter_gain(position_filter_bandwidth, self.period)
        self.position_estimate = np.full((size, 3), np.nan)  # the filter's p̂, m (NaN: start from the measurement)
        self.velocity_previous = np.zeros((size, 3))  # the previous period's measured velocity, m/s
        self.laws: dict[int, NominalLaw | ThreeRotorLaw] = {NOMINAL: NominalLaw(vehicle, path, speed, gains, limits)}
        for rotor in (1, 2, 3, 4):
            self.laws[rotor] = ThreeRotorLaw(vehicle, path, speed, gains.after_failure(), rotor, limits, self.coning)
        self.thrust = np.full(size, float(initial_thrust))
        self.thrust_rate = np.zeros(size)
        self.mode = np.zeros(size, dtype=np.int64)
        self.lam = np.full(size, np.nan)  # warm start of the projection; NaN: search globally
        self.recovery = recovery or RecoverySettings()
        # The rotors' thrusts as the controller knows them: its own commands through the lag model, N.
        self.thrust_estimate = np.full((size, 4), float(initial_thrust) / 4.0)
        self.recovery_left = np.zeros(size, dtype=np.int64)  # control periods of recovery still to fly
        self.recovery_tick = np.zeros(size, dtype=np.int64)  # periods until the next re-plan
        self.recovery_hold = np.zeros((size, 4))  # the command held until then, N
        self._recovery_mpcs: dict[int, RecoveryMPC] = {}
        self._recovery_periods = int(round(self.recovery.duration / self.period))
        self._replan_periods = max(1, int(round(self.recovery.interval / self.period)))
        self.engine = resolve_engine(engine, field="engine")
        self._compiled = None
        if self.engine == "compiled":
            from ftquad_control.compiled.api import CompiledFollowerCore
            from ftquad_control.compiled.tape import TapeError

            try:
                self._compiled = CompiledFollowerCore(self)
            except TapeError as exc:
                if engine == "compiled":
                    raise EngineError(f"engine: the compiled engine cannot run this path: {exc}") from None
                warnings.warn(f"compiled engine unavailable for this path ({exc}); using numpy", stacklevel=2)
                self.engine = "numpy"
        if self.recovery.enabled and self.engine == "compiled":
            RecoveryMPC(vehicle, rotors, path, speed, 1, self.recovery, engine="compiled",
                        law_data=self._compiled.data).warm_up()

    @property
    def size(self) -> int:
        return self.thrust.shape[0]

    def announce_fault(self, rotor: int, which: np.ndarray | None = None) -> None:
        """A diagnosed total failure of ``rotor`` (1..4), or recovery (0), for the selected vehicles."""
        if rotor not in (0, 1, 2, 3, 4):
            raise ValueError(f"rotor: expected 0..4, got {rotor!r}")
        if not self.fault_tolerant and rotor != 0:
            return
        sel = np.zeros(self.size, dtype=bool)
        sel[slice(None) if which is None else which] = True
        if self.recovery.enabled:
            for i in np.flatnonzero(sel):
                self._recovery_mpcs.pop(int(i), None)
                starting = rotor != 0 and int(self.mode[i]) != rotor
                self.recovery_left[i] = self._recovery_periods if starting else 0
                self.recovery_tick[i] = 0
                if starting:
                    self._recovery_mpcs[int(i)] = RecoveryMPC(
                        self.vehicle, self.rotors, self.path, self.speed, rotor, self.recovery, engine=self.engine,
                        law_data=self._compiled.data if self._compiled is not None else None)
        self.mode[sel] = rotor

    @property
    def recovering(self) -> np.ndarray:
        """(N,) bool: which vehicles the recovery controller flies this period."""
        return self.recovery_left > 0

    def filter_position(self, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """The complementary filter's p̂ (N, 3), m, from measured position (m) and velocity (m/s); advances it.
        A vehicle without an estimate (first period, or a non-finite one) starts from its measurement."""
        T, g = self.period, self.position_gain
        with np.errstate(invalid="ignore", over="ignore"):  # non-finite measurements restart the filter
            predicted = self.position_estimate + 0.5 * T * (self.velocity_previous + velocity)
            estimate = predicted + g * (position - predicted)
        fresh = ~np.all(np.isfinite(self.position_estimate), axis=1)
        estimate[fresh] = position[fresh]
        self.position_estimate = estimate.copy()
        self.velocity_previous = np.array(velocity, dtype=float)
        return estimate

    def extended_state(self, state: np.ndarray) -> np.ndarray:
        """(N, 14): measured 12-state with the compensator's τf, τ̇f appended."""
        return np.concatenate([np.atleast_2d(state), self.thrust[:, None], self.thrust_rate[:, None]], axis=1)

    def step(self, state: np.ndarray) -> FollowerCommand:
        """Compute the command for the next period from measured states (N, 12) and advance ζ."""
        if self._compiled is not None:
            cmd = self._compiled.step(self, state)
            if self.recovery.enabled:
                x = np.atleast_2d(np.asarray(state, dtype=float)).copy()
                if self.position_gain > 0.0:
                    x[:, 6:9] = self.position_estimate
                self._finish(x, cmd.rotor_thrusts, cmd.wrench, cmd.inputs, cmd.saturated)
            return cmd
        x = self.extended_state(state)
        if self.position_gain > 0.0:
            x[:, 6:9] = self.filter_position(x[:, 6:9], x[:, 9:12])
        n = self.size
        inputs = np.zeros((n, 4))
        wrench = np.zeros((n, 4))
        status = np.zeros(n, dtype=np.int64)
        distance = np.zeros(n)
        speed = np.zeros(n)
        arc = np.zeros(n)
        det = np.zeros(n)
        thrusts = np.zeros((n, 4))
        lins: dict[int, tuple[np.ndarray, Linearization]] = {}
        T = self.period
        for mode in np.unique(self.mode):
            idx = np.flatnonzero(self.mode == mode)
            law = self.laws[int(mode)]
            out = law.control(x[idx], self.lam[idx])
            lin = out.linearization
            u = out.inputs
            u_d = u[:, 0]
            # Period-average thrust under τ̈f = u_d (zero-order hold of the continuous law).
            thrust_avg = self.thrust[idx] + self.thrust_rate[idx] * T / 2 + u_d * T * T / 6
            tm = law.torque_map
            torques = tm.torques(thrust_avg, u[:, 1:])
            wrench[idx, 0] = thrust_avg
            wrench[idx, 1:] = torques
            thrusts[idx] = tm.rotor_thrusts(thrust_avg, u[:, 1:])
            inputs[idx, : u.shape[1]] = u
            status[idx] = lin.status
            distance[idx] = lin.distance
            speed[idx] = lin.eta[:, 1]
            arc[idx] = lin.eta[:, 0]
            det[idx] = lin.det
            self.lam[idx] = np.where(np.isfinite(lin.lam), lin.lam, np.nan)
            self.thrust[idx] = self.thrust[idx] + self.thrust_rate[idx] * T + 0.5 * u_d * T * T
            self.thrust_rate[idx] = self.thrust_rate[idx] + u_d * T
            lins[int(mode)] = (idx, lin)
        # Never command beyond the rotor limits, never command a non-finite thrust.
        thrusts = np.nan_to_num(thrusts, nan=0.0, posinf=0.0, neginf=0.0)
        if self.lead > 0.0:
            failed = np.arange(4)[None, :] == (self.mode[:, None] - 1)  # the failed rotor: 0 N, no lead
            previous = np.where(failed, np.nan, self.thrust_prev)
            self.thrust_prev = np.where(failed, np.nan, thrusts)
            self.thrust_step = np.where(failed, 0.0, self.thrust_step)
            known = np.isfinite(previous)
            step = self.thrust_step + self.lead_alpha * ((thrusts - previous) - self.thrust_step)
            self.thrust_step = np.where(known, step, self.thrust_step)
            thrusts = np.where(known, thrusts + self.lead * self.thrust_step, thrusts)
        thrusts, saturated = allocate(thrusts, self.mode, self.rotors.thrust_min, self.rotors.thrust_max,
                                      self.allocation)
        if self.recovery.enabled:
            self._finish(x, thrusts, wrench, inputs, saturated)
        phi, theta, q, r = x[:, 0], x[:, 1], x[:, 4], x[:, 5]
        with np.errstate(invalid="ignore", divide="ignore"):  # non-finite states: the status says so
            yaw_rate = (q * np.sin(phi) + r * np.cos(phi)) / np.cos(theta)
        return FollowerCommand(
            rotor_thrusts=thrusts,
            wrench=wrench,
            inputs=inputs,
            mode=self.mode.copy(),
            status=status,
            saturated=saturated,
            distance=distance,
            speed=speed,
            arc_length=arc,
            yaw_rate=yaw_rate,
            det=det,
            linearizations=lins,
        )

    def _finish(self, x: np.ndarray, thrusts: np.ndarray, wrench: np.ndarray, inputs: np.ndarray,
                saturated: np.ndarray) -> None:
        """With a recovery phase configured: the recovering vehicles' commands (in place), then the
        estimate of the rotors' thrusts advanced by this period's commands."""
        recovering = self.recovery_left > 0
        if np.any(recovering):
            self._fly_recovery(x, thrusts, wrench, inputs, saturated)
        if self.rotors.time_constant > 0.0:
            decay = np.exp(-self.period / self.rotors.time_constant)  # the lag over one period, the command held
            self.thrust_estimate = thrusts + (self.thrust_estimate - thrusts) * decay
        else:
            self.thrust_estimate = np.array(thrusts, dtype=float)
        if np.any(recovering):
            # the three-rotor law takes over with its compensator at the rotors' total thrust, at rest
            live = np.arange(4)[None, :] != (self.mode[:, None] - 1)
            self.thrust[recovering] = np.sum(self.thrust_estimate * live, axis=1)[recovering]
            self.thrust_rate[recovering] = 0.0

    def _fly_recovery(self, x: np.ndarray, thrusts: np.ndarray, wrench: np.ndarray, inputs: np.ndarray,
                      saturated: np.ndarray) -> None:
        """Replace the law's commands of the recovering vehicles by the recovery plan (in place), and keep
        the three-rotor law ready to take over: its compensator at the rotors' thrust, the lead restarted."""
        for i in np.flatnonzero(self.recovery_left > 0):
            mpc = self._recovery_mpcs[int(i)]
            failed = int(self.mode[i]) - 1
            if self.recovery_tick[i] == 0:
                z = np.concatenate([x[i, :12], self.thrust_estimate[i]])
                if mpc.plan is None:
                    mpc.start(z, self.lam[i] if np.isfinite(self.lam[i]) else np.nan, self.thrust_estimate[i])
                command = mpc.replan(z) if np.all(np.isfinite(z)) else self.recovery_hold[i]
                self.recovery_hold[i] = command
                self.recovery_tick[i] = self._replan_periods
            self.recovery_tick[i] -= 1
            self.recovery_left[i] -= 1
            thrusts[i] = self.recovery_hold[i]
            saturated[i] = False
            live = np.arange(4) != failed
            wrench[i] = mpc.mixer_t.T @ (thrusts[i] * live)
            inputs[i] = 0.0
            self.thrust_prev[i] = np.nan
            self.thrust_step[i] = 0.0
            if self.recovery_left[i] == 0:
                self._recovery_mpcs.pop(int(i), None)
