"""Compiled engine of :func:`ftquad_control.headless.simulate`: the whole closed loop in one kernel.

Per vehicle and control period k (t = k·T), in the reference's order: inject the fault if t ≥ its
time, announce it after the detection delay (``diagnoser.announce: injected``) or what the diagnoser
detected at tick k − 1 (``diagnosed``), measure (state + noise), run the residual diagnoser on the
measured body rates and the command of tick k − 1 (:mod:`ftquad_sim.compiled_diagnosis`; while the
vehicle flies), run the follower, record, check the end conditions, then advance the plant T/step
RK4 steps with the command held (a vehicle whose run ended is frozen and holds its applied thrusts,
as in the reference). Vehicles are independent, so they run in parallel: the kernel releases the GIL
and one Python thread per core runs a strided share of the vehicles (numba's ``prange`` cannot lower
the tuple arguments). Time is processed in chunks so the sensor noise can be drawn from numpy's
generator in the reference's order ((N, 12) per period) and the run stops when every vehicle has
ended.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numpy as np
from ftquad_sim.compiled_diagnosis import diagnoser_constants, diagnoser_update, new_diagnoser_state
from ftquad_sim.compiled_plant import PC_GRAVITY, PC_MASS, new_plant_scratch, plant_constants, plant_step

from ftquad_control.follower.command import lag_lead, position_filter_gain
from ftquad_control.tools.metrics import fault_threshold, new_accumulator, window_threshold

from . import layout as L
from ._numba import jit, kernel
from .follower_kernel import ALLOCATION_CODES, FollowerData, follower_step_one
from .law_kernel import law_data, new_scratch
from .metrics_kernel import accumulate_period_one, desired_speed
from .odometry_kernel import as_received
from .path_kernel import project, sigma_coefficients
from .recovery_kernel import recovery_constants, replan_compiled

__all__ = ["LoopData", "run_loop", "END_CODES"]

COMPLETED, DIVERGED, TUMBLING, NON_FINITE = 0, 1, 2, 3
END_CODES = ("COMPLETED", "DIVERGED", "TUMBLING", "NON_FINITE")  # headless.RunEnd names by code
CHUNK = 1000  # control periods per kernel call


class LoopData(NamedTuple):
    follower: FollowerData
    plant: np.ndarray  # (PLANT_CONSTANTS_SIZE,) the scenario's plant model (LoopState.plant: each vehicle's)
    plant_step: float
    substeps: int
    steps: int
    divergence_distance: float
    max_body_rate: float
    fault_tolerant: bool
    noise_std: np.ndarray  # (12,)
    diagnoser: np.ndarray  # (DC_SIZE,) residual diagnoser constants (ftquad_sim.compiled_diagnosis)
    diagnosed: bool  # diagnoser.announce: diagnosed (else injected: announce after the detection delay)
    window_from: float  # s: periods from here on are in the last third of the scheduled run (metrics)
    speed_constant: float  # m/s: the constant desired speed, NaN for a speed expression (metrics)
    keep_history: bool  # False: a two-row ring, and vehicles whose run ended are skipped
    # The recovery phase (laws/recovery_mpc, PathFollower._finish); recovery_on False: none, the rest unused.
    recovery_on: bool
    recovery_periods: int  # control periods it flies after the announcement
    replan_periods: int  # control periods per re-plan
    recovery_rc: np.ndarray  # (RC_SIZE,) recovery_kernel constants
    recovery_model: np.ndarray  # (PLANT_CONSTANTS_SIZE,) the controller's plant model, limits lifted
    recovery_bounds: np.ndarray  # (5, 12) per mode (failed rotor): the model's health, lower, upper bounds (4 each)
    recovery_live: np.ndarray  # (5, 3) int64 per mode: the live rotors' indices
    mixer: np.ndarray  # (4, 4) the controller's mixer M (wrench = M f)
    estimate_decay: float  # exp(−T/τ_m), the rotor lag over one period; NaN: no lag (thrust = command)


# Per-vehicle flags (LoopState.flags columns) and fault columns.
INJECTED, ANNOUNCED, ALIVE, END_CODE, END_STEP = 0, 1, 2, 3, 4
FAULT_ROTOR, FAULT_TIME, FAULT_HEALTH, FAULT_DELAY = 0, 1, 2, 3
# LoopState.detection columns: detected rotor (0 none), detection time (s, NaN none), false alarm 0/1.
DET_ROTOR, DET_TIME, DET_FALSE_ALARM = 0, 1, 2
# LoopState.recovery columns (PathFollower's recovery_* and thrust_estimate, RecoveryMPC.previous_command):
# the plan's last command (4), the command held until the next re-plan (4), the estimate of the rotors'
# thrusts (4), periods of recovery left, periods to the next re-plan, whether the plan has started, and the
# yaw the follower last saw (the odometry round trip's reference).
RV_PREVIOUS, RV_HOLD, RV_ESTIMATE, RV_LEFT, RV_TICK, RV_STARTED, RV_YAW = 0, 4, 8, 12, 13, 14, 15
RV_SIZE = 16


class LoopState(NamedTuple):
    """Per-vehicle state carried from one chunk to the next."""

    state: np.ndarray  # (N, 12) true plant state
    rotor_thrust: np.ndarray  # (N, 4) thrust the rotors produce before health
    health: np.ndarray  # (N, 4)
    saturated_steps: np.ndarray  # (N, 4) int64, plant-side clipping counts
    follower: np.ndarray  # (N, FSTATE_SIZE) τf, τ̇f, mode, λ, previous thrusts (layout F_*)
    fault: np.ndarray  # (N, 4) rotor, time, health, detection delay
    flags: np.ndarray  # (N, 5) int64: injected, announced, alive, end code, end step
    switch_time: np.ndarray  # (N,)
    diagnoser: np.ndarray  # (N, state_size(W)) residual diagnoser states
    detection: np.ndarray  # (N, 3) DET_* columns
    plant: np.ndarray  # (N, PLANT_CONSTANTS_SIZE) each vehicle's plant model (ftquad_sim.compiled_plant)
    metrics: np.ndarray  # (N, ACC_SIZE) streaming metrics (ftquad_control.tools.metrics accumulators)
    fault_from: np.ndarray  # (N,) s: periods from here on are after the fault (metrics.fault_threshold)
    true_lam: np.ndarray  # (N,) warm start of the true state's projection (sensor noise on; NaN: search globally)
    recovery: np.ndarray  # (N, RV_SIZE) RV_* columns
    recovery_plan: np.ndarray  # (N, n, 4) each vehicle's RecoveryMPC.plan, N
    recovery_nodes: np.ndarray  # (N, n + 1, 16) its multiple-shooting nodes (non-finite: none)
    recovery_lam: np.ndarray  # (N, n + 1) its nodes' projection warm starts


class History(NamedTuple):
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
    true_distance: np.ndarray  # m: the true state's transversal error (the law's distance without noise)


@jit
def run_chunk(ld, st, hist, k0, k1, noise, first, stride, vehicle_major):
    """Control periods k0 ≤ k < k1 for vehicles first, first + stride, ...; noise (k1 − k0, N, 12),
    or (0, N, 12) for none.

    Period-major (with histories): every vehicle advances one period before the next, so the history
    rows of a period are written together (vehicle-major writes jump N rows per period: 2x slower at
    N = 256). Vehicle-major (``vehicle_major``, without histories: each vehicle reads and writes only
    its own state and its own column of the two-row ring): one vehicle flies the chunk's periods
    before the next, so its state (~2 kB with the diagnoser's window) stays in the L1 cache instead of
    being reloaded after the other vehicles' periods. Vehicles are independent, so the order changes
    no result.
    """
    W = new_scratch(ld.follower.law)
    pws = new_plant_scratch()
    rec = np.zeros(L.RECORD_SIZE)
    status = np.zeros(2, dtype=np.int64)
    cmd = np.zeros(L.COMMAND_SIZE)
    if vehicle_major:
        for i in range(first, st.state.shape[0], stride):
            for k in range(k0, k1):
                if not ld.keep_history and st.flags[i, ALIVE] == 0 and k > st.flags[i, END_STEP]:
                    break  # its run has ended (vehicle_period returns at once from here on)
                if vehicle_period(ld, st, hist, k, k0, noise, i, W, pws, rec, status, cmd):
                    if ld.recovery_on:
                        recovery_period(ld, st, i, W[L.W_XE], st.follower[i], cmd, W)
                    vehicle_period_end(ld, st, hist, k, i, W, pws, status, cmd, noise.shape[0] > 0)
        return
    for k in range(k0, k1):
        for i in range(first, st.state.shape[0], stride):
            if vehicle_period(ld, st, hist, k, k0, noise, i, W, pws, rec, status, cmd):
                if ld.recovery_on:
                    recovery_period(ld, st, i, W[L.W_XE], st.follower[i], cmd, W)
                vehicle_period_end(ld, st, hist, k, i, W, pws, status, cmd, noise.shape[0] > 0)


@kernel
def _true_distance(law, state, true_lam, i, W):
    """|y − σ(λ*)| at the true position y = state[6:9] (m); λ* from the vehicle's own warm start true_lam[i],
    which is advanced (a non-finite position leaves it unchanged and gives NaN)."""
    y = W[L.W_TRUE_POINT]
    for j in range(3):
        y[j] = state[6 + j]
        if not math.isfinite(y[j]):
            return math.nan
    lam = project(law, y, true_lam[i], W)
    true_lam[i] = lam
    sigma_coefficients(law, lam, np.int64(1), W)
    acc = 0.0
    for j in range(3):
        diff = y[j] - W[L.W_TAPE + law.info[L.SIGMA_OUT + j]][0]
        acc += diff * diff
    return math.sqrt(acc)


@kernel
def vehicle_period(ld, st, hist, k, k0, noise, i, W, pws, rec, status, cmd):
    """Control period k of vehicle i (headless.simulate's loop body) up to the follower's command; False
    when its run has ended and nothing records it (nothing more to do this period). The period goes on in
    :func:`recovery_period` (with a recovery phase) and :func:`vehicle_period_end`."""
    fd = ld.follower
    T = fd.period
    eps = 1e-9 * T
    measured = W[L.W_MEASURED]
    state, health = st.state[i], st.health[i]
    fstate, fault, flags = st.follower[i], st.fault[i], st.flags[i]
    if not ld.keep_history and flags[ALIVE] == 0 and k > flags[END_STEP]:
        return False  # its run has ended and nothing records its frozen state: no more work for it
    rotor = int(fault[FAULT_ROTOR])
    t = k * T
    # The previous history row: row k − 1 of a full history, or of the two-row ring without one.
    rp = max(k - 1, 0) % hist.state.shape[0]
    if rotor != 0 and not flags[INJECTED] and t + eps >= fault[FAULT_TIME]:
        health[rotor - 1] = fault[FAULT_HEALTH]
        flags[INJECTED] = 1
    if (not ld.diagnosed and flags[INJECTED] and not flags[ANNOUNCED]
            and t + eps >= fault[FAULT_TIME] + fault[FAULT_DELAY]):
        _announce(ld, st, fstate, flags, i, rotor, t)
    if ld.diagnosed and flags[ALIVE] and not flags[ANNOUNCED] and st.detection[i, DET_ROTOR] != 0.0:
        # detected at tick k − 1: the fault manager sets tick k's diagnosis from tick k − 1's state
        _announce(ld, st, fstate, flags, i, int(st.detection[i, DET_ROTOR]), t)
    for j in range(12):
        measured[j] = state[j] + noise[k - k0, i, j] * ld.noise_std[j] if noise.shape[0] > 0 else state[j]
    if flags[ALIVE]:
        # What the fault manager sees: measured ω of tick k, the command sent at tick k − 1.
        found = diagnoser_update(ld.diagnoser, st.diagnoser[i], measured[3:6], hist.rotor_command[rp, i],
                                 k > 0)
        if found != 0:
            det = st.detection[i]
            det[DET_ROTOR] = found
            det[DET_TIME] = t
            det[DET_FALSE_ALARM] = 1.0 if (not flags[INJECTED] or found != rotor) else 0.0
    if ld.recovery_on:  # the follower sees the state as the node reads it from its odometry message
        st.recovery[i, RV_YAW] = as_received(measured, st.recovery[i, RV_YAW], W[L.W_RECOVERY_POINT])
    follower_step_one(fd, measured, fstate, rec, status, cmd, W)
    return True


@kernel
def vehicle_period_end(ld, st, hist, k, i, W, pws, status, cmd, noisy):
    """The rest of vehicle i's control period k, from the follower's command cmd: record, metrics, end
    conditions, then the plant's steps with the command held (``noisy``: the law measured with sensor noise)."""
    fd = ld.follower
    T = fd.period
    command = W[L.W_COMMAND]
    state, health, thrust = st.state[i], st.health[i], st.rotor_thrust[i]
    fstate, flags = st.follower[i], st.flags[i]
    t = k * T
    r = k % hist.state.shape[0]
    true_distance = cmd[L.C_DIST]
    if noisy:  # the law measured a noisy state: project the true one too (metrics only)
        true_distance = _true_distance(fd.law, state, st.true_lam, i, W)
    finite = True
    rate_max = 0.0
    for j in range(12):
        hist.state[r, i, j] = state[j]
        finite = finite and np.isfinite(state[j])
    for j in range(3, 6):
        rate_max = max(rate_max, abs(state[j]))
    for j in range(4):
        hist.rotor_command[r, i, j] = cmd[L.C_ROTORS + j]
    # Without histories the ring's state (the frozen state of an ended vehicle) and rotor command (the
    # diagnoser's previous command) are read back; nothing reads the other records.
    if ld.keep_history:
        for j in range(4):
            hist.rotor_thrust[r, i, j] = thrust[j] * health[j]
            hist.wrench[r, i, j] = cmd[L.C_WRENCH + j]
            hist.saturated[r, i, j] = cmd[L.C_SATURATED + j] != 0.0
        hist.mode[r, i] = int(fstate[L.F_MODE])
        hist.status[r, i] = status[L.ST_STATUS]
        hist.distance[r, i] = cmd[L.C_DIST]
        hist.speed[r, i] = cmd[L.C_SPEED]
        hist.arc_length[r, i] = cmd[L.C_ARC]
        hist.lam[r, i] = fstate[L.F_LAM]
        hist.yaw_rate[r, i] = cmd[L.C_YAW_RATE]
        hist.det[r, i] = cmd[L.C_DET]
        hist.true_distance[r, i] = true_distance
    if flags[ALIVE]:
        desired = ld.speed_constant if ld.speed_constant == ld.speed_constant else \
            desired_speed(fd.law, cmd[L.C_ARC], W)
        accumulate_period_one(st.metrics[i], t, cmd[L.C_DIST], cmd[L.C_SPEED], desired, cmd[L.C_YAW_RATE], thrust,
                              health, cmd, ld.window_from, st.fault_from[i], true_distance)
        code = COMPLETED
        if not finite:
            code = NON_FINITE
        elif cmd[L.C_DIST] > ld.divergence_distance:
            code = DIVERGED
        elif rate_max > ld.max_body_rate:
            code = TUMBLING
        if code != COMPLETED:
            flags[ALIVE] = 0
            flags[END_CODE] = code
            flags[END_STEP] = k
    if k == ld.steps:
        return
    alive = flags[ALIVE] != 0
    for j in range(4):
        command[j] = cmd[L.C_ROTORS + j] if alive else thrust[j] * health[j]
    for _ in range(ld.substeps):
        plant_step(st.plant[i], state, thrust, health, command, ld.plant_step, st.saturated_steps[i], pws)
        if not alive:  # ended vehicles are frozen
            for j in range(12):
                state[j] = hist.state[r, i, j]


@jit
def recovery_period(ld, st, i, x, fstate, cmd, W):
    """PathFollower._finish for vehicle i: while it recovers, its command cmd is the held re-plan (a new one
    every ``replan_periods``, from its state x (≥ 12,) as the follower saw it, the filtered position where
    the filter is on, and the estimate of the rotors' thrusts), and the three-rotor law's compensator is
    kept at the rotors' thrust; the estimate advances by this period's command either way."""
    rv = st.recovery[i]
    mode = int(fstate[L.F_MODE])
    recovering = rv[RV_LEFT] > 0
    if recovering:
        bounds = ld.recovery_bounds[mode]
        if rv[RV_TICK] == 0:
            z = np.empty(16)
            for j in range(12):
                z[j] = x[j]
            for j in range(4):
                z[12 + j] = rv[RV_ESTIMATE + j]
            plan, nodes, lam = st.recovery_plan[i], st.recovery_nodes[i], st.recovery_lam[i]
            if rv[RV_STARTED] == 0:  # RecoveryMPC.start: the plan holds the estimate, within the bounds
                for j in range(4):
                    held = min(max(rv[RV_ESTIMATE + j], bounds[4 + j]), bounds[8 + j])
                    rv[RV_PREVIOUS + j] = held
                    for k in range(plan.shape[0]):
                        plan[k, j] = held
                lam[:] = fstate[L.F_LAM] if math.isfinite(fstate[L.F_LAM]) else math.nan
                nodes[0, 0] = math.nan
                rv[RV_STARTED] = 1
            if np.all(np.isfinite(z)):
                command = replan_compiled(ld.recovery_model, bounds[0:4], ld.follower.law, ld.recovery_rc,
                                          ld.recovery_live[mode], bounds[4:8], bounds[8:12], z, plan, nodes, lam,
                                          rv[RV_PREVIOUS:RV_PREVIOUS + 4], W)
                for j in range(4):
                    rv[RV_HOLD + j] = command[j]
            rv[RV_TICK] = ld.replan_periods
        rv[RV_TICK] -= 1
        rv[RV_LEFT] -= 1
        for a in range(4):
            cmd[L.C_ROTORS + a] = rv[RV_HOLD + a]
            cmd[L.C_SATURATED + a] = 0.0
            cmd[L.C_INPUTS + a] = 0.0
            fstate[L.F_PREV + a] = math.nan
            fstate[L.F_STEP + a] = 0.0
        for a in range(4):
            acc = 0.0
            for j in range(4):
                acc += ld.mixer[a, j] * (rv[RV_HOLD + j] * (0.0 if j == mode - 1 else 1.0))
            cmd[L.C_WRENCH + a] = acc
        if rv[RV_LEFT] == 0:
            rv[RV_STARTED] = 0
    for j in range(4):
        c = cmd[L.C_ROTORS + j]
        rv[RV_ESTIMATE + j] = c + (rv[RV_ESTIMATE + j] - c) * ld.estimate_decay if math.isfinite(
            ld.estimate_decay) else c
    if recovering:  # the three-rotor law takes over with its compensator at the rotors' total thrust, at rest
        total = 0.0
        for j in range(4):
            total += rv[RV_ESTIMATE + j] * (0.0 if j == mode - 1 else 1.0)
        fstate[L.F_THRUST] = total
        fstate[L.F_RATE] = 0.0


@kernel
def _announce(ld, st, fstate, flags, i, rotor, t):
    """Rotor ``rotor`` announced to vehicle i's follower at t (s): its mode and switch time (and, with a
    recovery phase, its start: PathFollower.announce_fault)."""
    if ld.fault_tolerant and ld.recovery_on:
        rv = st.recovery[i]
        starting = rotor != 0 and int(fstate[L.F_MODE]) != rotor
        rv[RV_LEFT] = ld.recovery_periods if starting else 0
        rv[RV_TICK] = 0
        rv[RV_STARTED] = 0
    if ld.fault_tolerant:
        fstate[L.F_MODE] = rotor
    if fstate[L.F_MODE] != 0:
        st.switch_time[i] = t
    flags[ANNOUNCED] = 1


def loop_data(scenario, steps: int, diagnosed: bool = False, diagnoser=None, keep_history: bool = True) -> LoopData:
    """The loop's constants; ``diagnosed``: announce what the diagnoser (tuning ``diagnoser``,
    a DiagnoserParams, default the defaults) detects instead of the injected fault."""
    lead, alpha = lag_lead(scenario.rotors.time_constant, scenario.control_period, scenario.lag_compensation,
                           scenario.lag_lead_bandwidth)
    follower = FollowerData(
        law=law_data(scenario.vehicle, scenario.path, scenario.speed, scenario.gains, scenario.limits,
                     scenario.coning),
        period=float(scenario.control_period),
        thrust_min=float(scenario.rotors.thrust_min),
        thrust_max=float(scenario.rotors.thrust_max),
        lead=lead,
        lead_alpha=alpha,
        allocation=ALLOCATION_CODES[scenario.allocation],
        position_gain=position_filter_gain(scenario.position_filter_bandwidth, scenario.control_period),
    )
    return LoopData(
        follower=follower,
        plant=plant_constants(scenario.plant_vehicle, scenario.plant_rotors),
        plant_step=float(scenario.plant_step),
        substeps=int(round(scenario.control_period / scenario.plant_step)),
        steps=int(steps),
        divergence_distance=float(scenario.divergence_distance),
        max_body_rate=float(scenario.max_body_rate),
        fault_tolerant=scenario.law == "fault_tolerant",
        noise_std=np.ascontiguousarray(scenario.noise.std_vector(), dtype=float),
        # The fault manager's diagnoser starts from hover thrust, as the plant's rotors do.
        diagnoser=diagnoser_constants(scenario.vehicle, scenario.rotors, float(scenario.control_period), diagnoser,
                                      initial_thrust=scenario.vehicle.hover_thrust / 4.0),
        diagnosed=bool(diagnosed),
        window_from=float(window_threshold(steps * float(scenario.control_period))),
        speed_constant=float("nan") if scenario.speed.constant is None else float(scenario.speed.constant),
        keep_history=bool(keep_history),
        **_recovery_data(scenario),
    )


def _recovery_data(scenario) -> dict:
    """The LoopData fields of the scenario's recovery phase (laws/recovery_mpc; unused without one)."""
    from ftquad_sim.mixing import mixer_matrix

    from ftquad_control.laws.recovery_mpc import rotor_bounds

    settings = scenario.recovery
    T = float(scenario.control_period)
    model, rc = recovery_constants(scenario.vehicle, scenario.rotors, settings)
    bounds = np.zeros((5, 12))
    live = np.zeros((5, 3), dtype=np.int64)
    for rotor in (1, 2, 3, 4):
        bounds[rotor] = np.concatenate(rotor_bounds(scenario.rotors, rotor))
        live[rotor] = np.flatnonzero(bounds[rotor, :4] > 0.0)
    tau = scenario.rotors.time_constant
    return dict(
        recovery_on=settings.enabled,
        recovery_periods=int(round(settings.duration / T)),
        replan_periods=max(1, int(round(settings.interval / T))),
        recovery_rc=rc,
        recovery_model=model,
        recovery_bounds=bounds,
        recovery_live=live,
        mixer=np.ascontiguousarray(mixer_matrix(scenario.vehicle)),
        estimate_decay=float(np.exp(-T / tau)) if tau > 0.0 else math.nan,
    )


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def run_loop(scenario, x0: np.ndarray, fault_rotor, fault_time, fault_health, fault_delay, steps: int,
             threads: int | None = None, diagnosed: bool = False, diagnoser=None, plants: np.ndarray | None = None,
             keep_history: bool = True, noise_seeds: np.ndarray | None = None, vehicle_major: bool | None = None):
    """Run the compiled loop; returns (history dict sliced to the last period, switch_time, end codes,
    detection dict: detected_rotor (N,) int, detection_time (N,) s NaN if none, false_alarm (N,) bool,
    end_step (N,): each vehicle's last period).

    Arguments are validated by the caller (headless.simulate): x0 (N, 12), fault arrays (N,).
    threads: worker threads (default: one per available core, at most one per vehicle).
    diagnosed, diagnoser: see loop_data.
    plants: (N, PLANT_CONSTANTS_SIZE) each vehicle's plant model (compiled_plant.plant_constants); default
        the scenario's plant for every vehicle.
    noise_seeds: (N,) each vehicle's sensor-noise seed (its own stream, as a one-vehicle run with that
        noise.seed); None: one stream for the batch from noise.seed.
    keep_history: False: no per-period history (a two-row ring), the history dict is None; the streaming
        metrics (the returned accumulators, (N, ACC_SIZE)) are computed either way.
    vehicle_major: the order of a chunk's work (run_chunk); None: vehicle-major without histories,
        period-major with them (the benchmark measures both; every order gives the same results).
    Returns (history, switch_time, end codes, detection, end_step, accumulators).
    """
    size = x0.shape[0]
    ld = loop_data(scenario, steps, diagnosed, diagnoser, keep_history)
    plants = np.tile(ld.plant, (size, 1)) if plants is None else np.ascontiguousarray(plants, dtype=float)
    follower = np.zeros((size, L.FSTATE_SIZE))
    follower[:, L.F_THRUST] = scenario.initial_thrust
    follower[:, L.F_LAM] = np.nan
    follower[:, L.F_PREV:L.F_PREV + 4] = np.nan
    follower[:, L.F_STEP:L.F_STEP + 4] = 0.0
    follower[:, L.F_POSITION:L.F_POSITION + 3] = np.nan
    follower[:, L.F_VELOCITY:L.F_VELOCITY + 3] = 0.0
    fault = np.stack([fault_rotor, fault_time, fault_health, fault_delay], axis=1).astype(float)
    flags = np.zeros((size, 5), dtype=np.int64)
    flags[:, ALIVE] = 1
    # The recovery's state: the follower's estimate of the rotors' thrusts starts at τf/4 (PathFollower),
    # the odometry round trip's yaw reference at the initial yaw (headless.simulate).
    recovery = np.zeros((size, RV_SIZE))
    recovery[:, RV_ESTIMATE:RV_ESTIMATE + 4] = float(scenario.initial_thrust) / 4.0
    recovery[:, RV_YAW] = np.asarray(x0, dtype=float)[:, 2]
    horizon = scenario.recovery.steps if ld.recovery_on else 1
    flags[:, END_STEP] = steps
    st = LoopState(
        state=np.array(x0, dtype=float, order="C"),
        # The rotors start at the plant's hover thrust m g / 4 (the plant model's m and g).
        rotor_thrust=np.repeat((plants[:, PC_MASS] * plants[:, PC_GRAVITY] / 4.0)[:, None], 4, axis=1),
        health=np.ones((size, 4)),
        saturated_steps=np.zeros((size, 4), dtype=np.int64),
        follower=follower,
        fault=np.ascontiguousarray(fault),
        flags=flags,
        switch_time=np.full(size, np.nan),
        diagnoser=new_diagnoser_state(ld.diagnoser, size),
        detection=np.stack([np.zeros(size), np.full(size, np.nan), np.zeros(size)], axis=1),
        plant=plants,
        metrics=new_accumulator(size),
        fault_from=np.array([fault_threshold(int(r), float(t)) for r, t in zip(fault_rotor, fault_time, strict=True)]),
        true_lam=np.full(size, np.nan),
        recovery=recovery,
        recovery_plan=np.zeros((size, horizon, 4)),
        recovery_nodes=np.full((size, horizon + 1, 16), np.nan),
        recovery_lam=np.full((size, horizon + 1), np.nan),
    )
    shape = (steps + 1 if keep_history else 2, size)
    hist = History(
        state=np.empty(shape + (12,)),
        rotor_command=np.empty(shape + (4,)),
        rotor_thrust=np.empty(shape + (4,)),
        wrench=np.empty(shape + (4,)),
        mode=np.empty(shape, dtype=np.int64),
        status=np.empty(shape, dtype=np.int64),
        distance=np.empty(shape),
        speed=np.empty(shape),
        arc_length=np.empty(shape),
        lam=np.empty(shape),
        yaw_rate=np.empty(shape),
        det=np.empty(shape),
        saturated=np.zeros(shape + (4,), dtype=np.bool_),
        true_distance=np.empty(shape),
    )
    # The reference draws (N, 12) standard normals per period from default_rng(seed); drawing a
    # chunk's periods at once continues the same stream.
    rng = np.random.default_rng(scenario.noise.seed) if scenario.noise.enabled and noise_seeds is None else None
    own_rngs = [np.random.default_rng(int(s)) for s in noise_seeds] \
        if scenario.noise.enabled and noise_seeds is not None else None
    no_noise = np.zeros((0, size, 12))
    last = steps
    threads = max(1, min(size, _cores() if threads is None else int(threads)))
    vehicle_major = (not keep_history) if vehicle_major is None else bool(vehicle_major)
    with ThreadPoolExecutor(max_workers=threads) as pool:
        for k0 in range(0, steps + 1, CHUNK):
            k1 = min(k0 + CHUNK, steps + 1)
            noise = rng.standard_normal((k1 - k0, size, 12)) if rng is not None else no_noise
            if own_rngs is not None:  # vehicle i's periods from its own stream, as its one-vehicle run draws them
                noise = np.ascontiguousarray(np.stack([g.standard_normal((k1 - k0, 12)) for g in own_rngs], axis=1))
            jobs = [pool.submit(run_chunk, ld, st, hist, k0, k1, noise, first, threads,
                                vehicle_major) for first in range(threads)]
            for job in jobs:
                job.result()
            if not np.any(flags[:, ALIVE]):
                last = int(np.max(flags[:, END_STEP]))
                break
    sl = slice(0, last + 1)
    history = {name: getattr(hist, name)[sl] for name in History._fields} if keep_history else None
    # A chunk may run ended vehicles past the last recorded period; what happened there is not part
    # of the run (the reference stops at the period where the last vehicle ended).
    switch_time = np.where(st.switch_time <= (last + 0.5) * scenario.control_period, st.switch_time, np.nan)
    # Ended vehicles are not diagnosed, so every detection is inside the recorded periods.
    detection = {
        "detected_rotor": st.detection[:, DET_ROTOR].astype(np.int64),
        "detection_time": st.detection[:, DET_TIME].copy(),
        "false_alarm": st.detection[:, DET_FALSE_ALARM] != 0.0,
    }
    # A vehicle's switch after the period it ended at is not part of its run either.
    end_step = np.minimum(flags[:, END_STEP], last)
    switch_time = np.where(st.switch_time <= (end_step + 0.5) * scenario.control_period, switch_time, np.nan)
    return history, switch_time, flags[:, END_CODE].copy(), detection, end_step, st.metrics
