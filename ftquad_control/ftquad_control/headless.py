"""Closed loop without ROS: plant + path follower + a fault timeline, batched over vehicles.

The plant advances in fixed RK4 steps (``sim.step``, default 1 ms) with the rotor commands held
over each control period (``controller.period``, default 2 ms). At the fault time the plant's
rotor loses effectiveness. The fault is announced to the controller, which switches to the
three-rotor law for that rotor (unless ``controller.law: nominal_only``), as the ROS fault manager
announces it (``diagnoser.announce``):

* ``injected`` (default, the seed's assumption): ``detection_delay`` after the injection;
* ``diagnosed``: when the residual diagnoser (:mod:`ftquad_sim.diagnosis`), which sees only the
  measured body rates and the rotor commands of the previous tick, isolates a rotor — the rotor it
  isolates, right or wrong.

The diagnoser runs in either mode (as in the fault manager), so every run reports its detection
time and false alarms. Each control period k, in the fault manager's and the path follower's order:
inject (t ≥ fault time), announce when ``injected`` and due or when ``diagnosed`` and detected at
tick k − 1, measure (state + noise), diagnose (ω_k measured, command of tick k − 1), run the follower
on the measurement, then advance the plant. So a lockstep ROS run equals the headless run in both
modes. (A detection reaches the law one period after the state it came from: the fault manager
diagnoses tick k's state while the follower answers it, and sets tick k + 1's diagnosis, which takes
it off the tick's critical path.)

Two engines compute the same loop (``sim.engine``): ``numpy`` is this module's loop over the
reference classes; ``compiled`` (the default when numba imports) runs it in one numba kernel
(:mod:`ftquad_control.compiled.closed_loop`), parallel over vehicles. Both return the same RunResult.
"""

from __future__ import annotations

import enum
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from ftquad_sim.diagnosis import DiagnoserParams, ResidualDiagnoser
from ftquad_sim.plant import Plant, PlantModels
from ftquad_sim.vehicle import ParameterError

from ftquad_control.follower.path_follower import NOMINAL, PathFollower
from ftquad_control.tools.metrics import accumulate_period, fault_threshold, new_accumulator, window_threshold

from .compiled import EngineError, resolve_engine
from .scenario import Scenario, per_vehicle_plant_models

__all__ = ["RunEnd", "RunResult", "simulate", "true_distance", "build_follower", "announce_mode", "diagnoser_params",
           "ANNOUNCE_MODES"]

#: ``diagnoser.announce`` values: who tells the controller which rotor failed.
ANNOUNCE_MODES = ("injected", "diagnosed")


class RunEnd(enum.Enum):
    """Why a run ended."""

    COMPLETED = "completed: the scenario ran for its whole duration"
    DIVERGED = "diverged: the transversal error exceeded sim.divergence_distance"
    TUMBLING = "tumbling: a body rate exceeded sim.max_body_rate"
    NON_FINITE = "non-finite plant state"

    @property
    def label(self) -> str:
        return self.name.lower()


@dataclass
class RunResult:
    """Time histories of a run, sampled at every control period (T samples, N vehicles); the history
    arrays (state ... saturated) are None for a run without them (``simulate(keep_history=False)``).

    Attributes (arrays keyed by meaning):
        time: (T,) s.
        state: (T, N, 12) true plant state.
        rotor_command: (T, N, 4) commanded rotor thrusts, N.
        rotor_thrust: (T, N, 4) thrusts the rotors apply (health and lag included), N.
        wrench: (T, N, 4) commanded (τf, τp, τq, τr).
        mode: (T, N) 0 nominal, i three-rotor law for rotor i.
        status: (T, N) LawStatus flags.
        distance: (T, N) transversal error |y − σ(λ*)|, m.
        speed: (T, N) speed along the path dπ/dt, m/s.
        arc_length: (T, N) π, m.
        lam: (T, N) closest-point parameter λ* of the path.
        yaw_rate: (T, N) ψ̇, rad/s.
        det: (T, N) det D of the active law.
        saturated: (T, N, 4) rotor commands clipped.
        true_distance: (T, N) the true state's transversal error, m: ``distance`` itself without sensor noise
            (the law measures the true state), else the true position projected on the path.
        fault_rotor, fault_time, fault_health, switch_time: (N,) the fault timeline (switch_time NaN if
            no switch happened).
        detected_rotor: (N,) int, the rotor the residual diagnoser detected (0: none).
        detection_time: (N,) s, when it latched (NaN: nothing detected). Latency: detection_time −
            fault_time.
        false_alarm: (N,) bool, the detection named a rotor other than the injected one, or came
            before the injection.
        end: (N,) RunEnd of each vehicle.
    """

    time: np.ndarray
    state: np.ndarray
    rotor_command: np.ndarray
    rotor_thrust: np.ndarray
    wrench: np.ndarray
    mode: np.ndarray
    status: np.ndarray
    distance: np.ndarray
    speed: np.ndarray
    arc_length: np.ndarray
    lam: np.ndarray
    yaw_rate: np.ndarray
    det: np.ndarray
    saturated: np.ndarray
    fault_rotor: np.ndarray
    fault_time: np.ndarray
    fault_health: np.ndarray
    switch_time: np.ndarray
    detected_rotor: np.ndarray
    detection_time: np.ndarray
    false_alarm: np.ndarray
    end: list[RunEnd]
    scenario: Scenario = field(repr=False)
    end_step: np.ndarray | None = None  # (N,) index of each vehicle's last period (its end; None: the last row)
    plant_vehicles: list | None = None  # (N,) VehicleParams each vehicle's plant flew (None: scenario.plant_vehicle)
    #: (N, ACC_SIZE) each vehicle's streaming metrics (ftquad_control.tools.metrics), None: from the histories.
    metrics_accumulator: np.ndarray | None = None
    true_distance: np.ndarray | None = None

    def plant_vehicle(self, vehicle: int):
        """The VehicleParams the plant of ``vehicle`` flew (the controller's model is scenario.vehicle)."""
        return self.scenario.plant_vehicle if self.plant_vehicles is None else self.plant_vehicles[vehicle]

    def vehicle_rows(self, vehicle: int) -> slice:
        """The history rows of ``vehicle``: up to the period its run ended. Later rows hold its frozen state
        while other vehicles of the batch fly on; they are not part of its run."""
        if self.end_step is None:
            return slice(0, self.time.shape[0])
        return slice(0, int(self.end_step[vehicle]) + 1)


def scenario_engine(scenario: Scenario, engine: str | None = None) -> str:
    """The engine to use: ``engine`` if given, else the scenario's ``sim.engine`` (default: compiled
    when numba imports). Raises EngineError for an unknown engine or compiled without numba."""
    return resolve_engine(engine if engine is not None else scenario.params.get("sim.engine"))


def build_follower(scenario: Scenario, size: int = 1, engine: str | None = None) -> PathFollower:
    """The scenario's PathFollower for ``size`` vehicles, on ``engine`` (default: the scenario's)."""
    return PathFollower(
        scenario.vehicle,
        scenario.path,
        scenario.speed,
        scenario.gains,
        scenario.rotors,
        scenario.control_period,
        scenario.initial_thrust,
        size=size,
        limits=scenario.limits,
        fault_tolerant=scenario.law == "fault_tolerant",
        engine=scenario_engine(scenario, engine),
        coning=scenario.coning,
        lag_compensation=scenario.lag_compensation,
        lag_bandwidth=scenario.lag_lead_bandwidth,
        allocation=scenario.allocation,
        position_filter_bandwidth=scenario.position_filter_bandwidth,
        recovery=scenario.recovery,
    )


def announce_mode(scenario: Scenario) -> str:
    """The scenario's ``diagnoser.announce`` ("injected" by default, as the ROS nodes)."""
    mode = scenario.params.get("diagnoser.announce")
    mode = "injected" if mode is None else mode
    if mode not in ANNOUNCE_MODES:
        raise ParameterError(f"diagnoser.announce: unknown mode {mode!r}; accepted: {', '.join(ANNOUNCE_MODES)}")
    return mode


def diagnoser_params(scenario: Scenario) -> DiagnoserParams:
    """The residual diagnoser's tuning from the scenario's ``diagnoser.*`` keys (unset keys are the
    defaults; ``body_rate_noise`` defaults to ``noise.body_rate``), as the fault manager reads them."""
    return DiagnoserParams.from_params({k: v for k, v in scenario.params.items() if v is not None})


def _per_vehicle(value, default, size: int, dtype=float) -> np.ndarray:
    arr = np.asarray(default if value is None else value, dtype=dtype)
    return np.broadcast_to(arr, (size,)).copy()


def simulate(
    scenario: Scenario,
    size: int = 1,
    initial_states: np.ndarray | None = None,
    fault_rotor=None,
    fault_time=None,
    fault_health=None,
    detection_delay=None,
    duration: float | None = None,
    engine: str | None = None,
    plant_values: dict[str, Any] | None = None,
    keep_history: bool = True,
    threads: int | None = None,
    noise_seeds: np.ndarray | None = None,
) -> RunResult:
    """Run the closed loop for N = ``size`` vehicles.

    Args:
        scenario: the validated scenario.
        initial_states: (N, 12); default the scenario's initial state for every vehicle.
        fault_rotor, fault_time, fault_health, detection_delay: per-vehicle overrides of the
            scenario's fault (scalars or (N,) arrays; rotor 0 = no fault). detection_delay is
            used only with ``diagnoser.announce: injected``.
        duration: override of the scenario's duration, s.
        engine: "compiled" or "numpy"; default the scenario's ``sim.engine`` (compiled when numba
            imports).
        plant_values: per-vehicle plant model values (model mismatch): ``plant.vehicle.<field>`` or
            ``plant.rotors.<field>`` key → scalar or (N,) array, over the scenario's plant; the
            controller's model (``scenario.vehicle``, ``scenario.rotors``) is not changed.
        keep_history: False: no per-period histories (the RunResult's history arrays are None; memory
            O(N)); the metrics are streamed as the vehicles fly either way
            (``RunResult.metrics_accumulator``, :func:`ftquad_control.run_report.result_metrics`).
        threads: the compiled engine's worker threads (default one per core); the results do not
            depend on it.
        noise_seeds: (N,) integers: each vehicle's own sensor-noise stream, the one of a one-vehicle
            run with ``noise.seed`` = that seed (so a vehicle's noise does not depend on the batch);
            None: one stream from ``noise.seed`` for the batch.
    """
    duration = scenario.duration if duration is None else float(duration)
    x0 = np.broadcast_to(scenario.initial_state if initial_states is None else initial_states, (size, 12))
    own_models = per_vehicle_plant_models(scenario, plant_values, size) if plant_values else None
    models = None if own_models is None else PlantModels(*own_models)
    if noise_seeds is not None:
        noise_seeds = np.broadcast_to(np.asarray(noise_seeds, dtype=np.int64), (size,))
        if np.any((noise_seeds < 0) | (noise_seeds > 2**31 - 1)):
            raise ParameterError("noise_seeds: each must be an integer in [0, 2147483647] (as noise.seed)")
    plant = Plant(scenario.plant_vehicle, scenario.plant_rotors, x0, scenario.noise, models=models,
                  noise_seeds=noise_seeds)
    f_rotor = _per_vehicle(fault_rotor, scenario.fault.rotor, size, np.int64)
    f_time = _per_vehicle(fault_time, scenario.fault.time, size)
    f_health = _per_vehicle(fault_health, scenario.fault.health, size)
    f_delay = _per_vehicle(detection_delay, scenario.fault.detection_delay, size)
    T = scenario.control_period
    steps = int(round(duration / T))
    diagnosed = announce_mode(scenario) == "diagnosed"
    dparams = diagnoser_params(scenario)
    if _use_compiled(scenario, engine):
        plants = None
        if own_models is not None:
            from ftquad_sim.compiled_plant import plant_constants

            plants = np.stack([plant_constants(v, r) for v, r in zip(*own_models, strict=True)])
        result = _simulate_compiled(scenario, plant.state, f_rotor, f_time, f_health, f_delay, steps, diagnosed,
                                    dparams, plants, keep_history, threads, noise_seeds)
        result.plant_vehicles = None if own_models is None else own_models[0]
        return result
    # The Python loop: the numpy reference.
    follower = build_follower(scenario, size, engine="numpy")
    injected = np.zeros(size, dtype=bool)
    announced = np.zeros(size, dtype=bool)
    switch_time = np.full(size, np.nan)
    # One reference diagnoser per vehicle: the very class the fault manager runs. Its thrust model
    # starts where the plant's rotors start (hover), as the fault manager's does.
    diagnosers = [ResidualDiagnoser(scenario.vehicle, scenario.rotors, T, dparams,
                                  initial_thrust=scenario.vehicle.hover_thrust / 4.0) for _ in range(size)]
    detected_rotor = np.zeros(size, dtype=np.int64)
    detection_time = np.full(size, np.nan)
    false_alarm = np.zeros(size, dtype=bool)
    previous_command: np.ndarray | None = None  # what the follower sent at tick k − 1

    substeps = int(round(T / scenario.plant_step))
    rows = steps + 1 if keep_history else 2  # without a history: a two-row ring (the freeze reads row k)
    shape = (rows, size)
    accumulator = new_accumulator(size)
    window_from = window_threshold(steps * T)
    fault_from = np.array([fault_threshold(int(r), float(t)) for r, t in zip(f_rotor, f_time, strict=True)])
    hist = {
        "state": np.empty(shape + (12,)),
        "rotor_command": np.empty(shape + (4,)),
        "rotor_thrust": np.empty(shape + (4,)),
        "wrench": np.empty(shape + (4,)),
        "mode": np.empty(shape, dtype=np.int64),
        "status": np.empty(shape, dtype=np.int64),
        "distance": np.empty(shape),
        "speed": np.empty(shape),
        "arc_length": np.empty(shape),
        "lam": np.empty(shape),
        "yaw_rate": np.empty(shape),
        "det": np.empty(shape),
        "saturated": np.zeros(shape + (4,), dtype=bool),
        "true_distance": np.empty(shape),
    }
    true_lam = np.full(size, np.nan)  # warm start of the true state's projection (sensor noise on)
    end = [RunEnd.COMPLETED] * size
    end_step = np.full(size, -1, dtype=np.int64)
    alive = np.ones(size, dtype=bool)
    # With a recovery phase the follower sees each state as the ROS follower does, through the odometry
    # message (a few ulp on the attitude and velocity): the plan amplifies last-bit differences, and so
    # lockstep ROS still equals a headless run (the compiled loop does the same round trip).
    through_odometry = scenario.recovery.enabled
    yaw_reference = np.array(x0[:, 2], dtype=float)
    time = np.arange(steps + 1) * T
    last = steps
    eps = 1e-9 * T
    for k in range(steps + 1):
        t = time[k]
        newly = f_rotor.astype(bool) & ~injected & (t + eps >= f_time)
        if np.any(newly):
            health = plant.health.copy()
            health[newly, f_rotor[newly] - 1] = f_health[newly]
            plant.set_health(health)
            injected |= newly
        if not diagnosed:
            _announce(follower, injected & ~announced & (t + eps >= f_time + f_delay), f_rotor, t, announced,
                      switch_time)
        else:  # what the diagnoser detected at tick k − 1 (the fault manager sets tick k's diagnosis then)
            _announce(follower, alive & (detected_rotor != 0) & ~announced, detected_rotor, t, announced, switch_time)
        measured = plant.measure()
        # Diagnosis of the vehicles still flying (an ended run has no more ticks in ROS either).
        for i in np.flatnonzero(alive):
            step = diagnosers[i].update(measured[i, 3:6], None if previous_command is None else previous_command[i])
            if step.detected_now:
                detected_rotor[i] = diagnosers[i].detected_rotor
                detection_time[i] = t
                # The fault manager's rule: nothing injected yet, or another rotor than the injected one.
                false_alarm[i] = not injected[i] or detected_rotor[i] != f_rotor[i]
        if through_odometry:
            measured_sent = measured
            measured = _as_received(measured, yaw_reference)
            yaw_reference = np.where(np.isfinite(measured[:, 2]), measured[:, 2], yaw_reference)
        cmd = follower.step(measured)
        if through_odometry:
            measured = measured_sent
        previous_command = cmd.rotor_thrusts.copy()
        row = k % rows
        hist["state"][row] = plant.state
        hist["rotor_command"][row] = cmd.rotor_thrusts
        hist["rotor_thrust"][row] = plant.applied_thrusts()
        hist["wrench"][row] = cmd.wrench
        hist["mode"][row] = cmd.mode
        hist["status"][row] = cmd.status
        hist["distance"][row] = cmd.distance
        hist["speed"][row] = cmd.speed
        hist["arc_length"][row] = cmd.arc_length
        hist["lam"][row] = follower.lam
        hist["yaw_rate"][row] = cmd.yaw_rate
        hist["det"][row] = cmd.det
        hist["saturated"][row] = cmd.saturated
        distance_true = cmd.distance if not scenario.noise.enabled else \
            true_distance(scenario.path, plant.state[:, 6:9], true_lam)
        hist["true_distance"][row] = distance_true
        accumulate_period(accumulator, np.flatnonzero(alive), t, cmd.distance, cmd.speed,
                          scenario.speed.derivatives(cmd.arc_length)[0], cmd.yaw_rate, hist["rotor_thrust"][row],
                          cmd.saturated, window_from, fault_from, distance_true)
        finite = np.all(np.isfinite(plant.state), axis=1)
        diverged = finite & (cmd.distance > scenario.divergence_distance)
        tumbling = finite & (np.max(np.abs(plant.state[:, 3:6]), axis=1) > scenario.max_body_rate)
        for i in np.flatnonzero(alive & (~finite | diverged | tumbling)):
            end[i] = RunEnd.NON_FINITE if not finite[i] else RunEnd.DIVERGED if diverged[i] else RunEnd.TUMBLING
            end_step[i] = k
        alive &= finite & ~diverged & ~tumbling
        if not np.any(alive) or k == steps:
            last = k
            break
        command = np.where(alive[:, None], cmd.rotor_thrusts, plant.applied_thrusts())
        for _ in range(substeps):
            plant.step(command, scenario.plant_step)
            plant.state[~alive] = hist["state"][row][~alive]  # freeze ended vehicles
    sl = slice(0, last + 1)
    end_step = np.where(end_step < 0, last, end_step)
    # A vehicle's switch after the period it ended at is not part of its run.
    switch_time = np.where(switch_time <= (end_step + 0.5) * T, switch_time, np.nan)
    return RunResult(
        time=time[sl],
        **{key: value[sl] if keep_history else None for key, value in hist.items()},
        fault_rotor=f_rotor,
        fault_time=np.where(f_rotor > 0, f_time, np.nan),
        fault_health=f_health,
        switch_time=switch_time,
        detected_rotor=detected_rotor,
        detection_time=detection_time,
        false_alarm=false_alarm,
        end=end,
        scenario=scenario,
        end_step=end_step,
        plant_vehicles=None if own_models is None else own_models[0],
        metrics_accumulator=accumulator,
    )


def true_distance(path, position: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """|y − σ(λ*)| (m) of true positions (N, 3), λ* from the warm starts ``lam`` (N,), advanced in place;
    NaN (and the warm start kept) where a position is not finite."""
    out = np.full(position.shape[0], np.nan)
    ok = np.all(np.isfinite(position), axis=1)
    if np.any(ok):
        lam[ok] = path.project(position[ok].T, lam[ok])
        out[ok] = np.linalg.norm(position[ok] - path.sample(lam[ok]), axis=1)
    return out


def _as_received(measured: np.ndarray, yaw_reference: np.ndarray) -> np.ndarray:
    """The states (N, 12) as the path follower node reads them from its odometry messages (encoded by
    ``ftquad_msgs_py.cdr.odometry_bytes``, decoded by ``converters.state_from_odometry`` with yaw unwrapped
    next to ``yaw_reference`` (N,), rad); a state the message cannot carry is passed on as it is."""
    from ftquad_msgs_py import cdr
    from ftquad_msgs_py import converters as cv

    out = np.array(measured, dtype=float)
    for i in range(out.shape[0]):
        if np.all(np.isfinite(out[i])):
            try:
                out[i] = cv.state_from_odometry(cdr.odometry_view(cdr.odometry_bytes(out[i], 0)),
                                                float(yaw_reference[i]))
            except cv.ConversionError:
                pass
    return out


def _announce(follower: PathFollower, due: np.ndarray, rotors: np.ndarray, t: float, announced: np.ndarray,
              switch_time: np.ndarray) -> None:
    """Announce rotors[i] to the follower for the vehicles ``due``; record the switch at t (s)."""
    if not np.any(due):
        return
    for rotor in np.unique(rotors[due]):
        follower.announce_fault(int(rotor), due & (rotors == rotor))
    switch_time[due & (follower.mode != NOMINAL)] = t
    announced |= due


def _use_compiled(scenario: Scenario, engine: str | None) -> bool:
    """Whether the compiled loop runs; without an explicit engine a path the kernels cannot compile
    falls back to numpy with a warning."""
    chosen = scenario_engine(scenario, engine)
    if chosen != "compiled":
        return False
    from .compiled.tape import TapeError, check_law_supported

    try:
        check_law_supported(scenario.path, scenario.speed)
    except TapeError as exc:
        if (engine or scenario.params.get("sim.engine")) == "compiled":
            raise EngineError(f"sim.engine: the compiled engine cannot run this scenario: {exc}") from None
        warnings.warn(f"compiled engine unavailable for this scenario ({exc}); using numpy", stacklevel=3)
        return False
    return True


def _simulate_compiled(scenario: Scenario, x0, f_rotor, f_time, f_health, f_delay, steps: int, diagnosed: bool,
                       dparams: DiagnoserParams, plants: np.ndarray | None = None,
                       keep_history: bool = True, threads: int | None = None,
                       noise_seeds: np.ndarray | None = None) -> RunResult:
    """The same run as the numpy loop above, by :func:`ftquad_control.compiled.closed_loop.run_loop`."""
    from .compiled.closed_loop import END_CODES, run_loop

    if np.any((f_rotor < 0) | (f_rotor > 4)):
        raise ParameterError(f"fault_rotor: expected 0 (no fault) or a rotor 1..4, got {np.unique(f_rotor).tolist()}")
    faulty = f_rotor > 0
    if not np.all((f_health[faulty] >= 0) & (f_health[faulty] <= 1)):
        raise ParameterError(f"health: each rotor's health must be in [0, 1], got {f_health[faulty].tolist()}")
    history, switch_time, end_codes, detection, end_step, accumulator = run_loop(
        scenario, x0, f_rotor, f_time, f_health, f_delay, steps, diagnosed=diagnosed, diagnoser=dparams,
        plants=plants, keep_history=keep_history, threads=threads, noise_seeds=noise_seeds)
    time = np.arange(steps + 1) * scenario.control_period
    if history is None:
        history = dict.fromkeys(("state", "rotor_command", "rotor_thrust", "wrench", "mode", "status", "distance",
                                 "speed", "arc_length", "lam", "yaw_rate", "det", "saturated", "true_distance"))
    return RunResult(
        time=time[: int(np.max(end_step)) + 1],
        **history,
        metrics_accumulator=accumulator,
        fault_rotor=f_rotor,
        fault_time=np.where(f_rotor > 0, f_time, np.nan),
        fault_health=f_health,
        switch_time=switch_time,
        detected_rotor=detection["detected_rotor"],
        detection_time=detection["detection_time"],
        false_alarm=detection["false_alarm"],
        end=[RunEnd[END_CODES[int(c)]] for c in end_codes],
        scenario=scenario,
        end_step=end_step,
    )
