"""Compiled engine of :func:`ftquad_control.headless.simulate`: the whole closed loop in one kernel.

Per vehicle and control period k (t = k·T), in the reference's order: inject the fault if t ≥ its
time, announce it after the detection delay, measure (state + noise), run the follower, record,
check the end conditions, then advance the plant T/step RK4 steps with the command held (a vehicle
whose run ended is frozen and holds its applied thrusts, as in the reference). Vehicles are
independent, so they run in parallel (numba ``prange``). Time is processed in chunks so the sensor
noise can be drawn from numpy's generator in the reference's order ((N, 12) per period) and the run
stops when every vehicle has ended.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from ftquad_sim.compiled_plant import PlantConstants, new_plant_scratch, plant_constants, plant_step

from ._numba import parallel_jit, prange
from .follower_kernel import FollowerData, FollowerState, follower_step_one, new_command_record
from .law_kernel import law_data, new_law_scratch, new_record

__all__ = ["LoopData", "run_loop"]

COMPLETED, DIVERGED, TUMBLING, NON_FINITE = 0, 1, 2, 3
CHUNK = 1000  # control periods per kernel call


class LoopData(NamedTuple):
    follower: FollowerData
    plant: PlantConstants
    plant_step: float
    substeps: int
    steps: int
    divergence_distance: float
    max_body_rate: float
    fault_tolerant: bool
    noise_std: np.ndarray  # (12,)


class LoopState(NamedTuple):
    """Per-vehicle state carried from one chunk to the next."""

    state: np.ndarray  # (N, 12) true plant state
    rotor_thrust: np.ndarray  # (N, 4)
    health: np.ndarray  # (N, 4)
    saturated_steps: np.ndarray  # (N, 4) int64
    follower: FollowerState
    injected: np.ndarray  # (N,) bool
    announced: np.ndarray
    switch_time: np.ndarray  # (N,)
    alive: np.ndarray  # (N,) bool
    end_code: np.ndarray  # (N,) int64
    end_step: np.ndarray  # (N,) int64
    fault_rotor: np.ndarray  # (N,) int64
    fault_time: np.ndarray
    fault_health: np.ndarray
    fault_delay: np.ndarray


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


@parallel_jit
def run_chunk(ld, st, hist, k0, k1, noise, rec, cmd):
    """Control periods k0 ≤ k < k1 for every vehicle; noise (k1 − k0, N, 12) or (0, N, 12) for none."""
    fd = ld.follower
    T = fd.period
    eps = 1e-9 * T
    n = st.state.shape[0]
    with_noise = noise.shape[0] > 0
    for i in prange(n):
        ls = new_law_scratch(fd.law)
        pws = new_plant_scratch()
        x = np.zeros(14)
        measured = np.zeros(12)
        command = np.zeros(4)
        state = st.state[i]
        health = st.health[i]
        thrust = st.rotor_thrust[i]
        for k in range(k0, k1):
            t = k * T
            rotor = st.fault_rotor[i]
            if rotor != 0 and not st.injected[i] and t + eps >= st.fault_time[i]:
                health[rotor - 1] = st.fault_health[i]
                st.injected[i] = True
            if st.injected[i] and not st.announced[i] and t + eps >= st.fault_time[i] + st.fault_delay[i]:
                if ld.fault_tolerant:
                    st.follower.mode[i] = rotor
                if st.follower.mode[i] != 0:
                    st.switch_time[i] = t
                st.announced[i] = True
            for j in range(12):
                measured[j] = state[j] + noise[k - k0, i, j] * ld.noise_std[j] if with_noise else state[j]
            follower_step_one(fd, measured, i, st.follower, rec, cmd, ls, x)
            finite = True
            rate_max = 0.0
            for j in range(12):
                hist.state[k, i, j] = state[j]
                finite = finite and np.isfinite(state[j])
            for j in range(3, 6):
                rate_max = max(rate_max, abs(state[j]))
            for j in range(4):
                hist.rotor_command[k, i, j] = cmd.rotor_thrusts[i, j]
                hist.rotor_thrust[k, i, j] = thrust[j] * health[j]
                hist.wrench[k, i, j] = cmd.wrench[i, j]
                hist.saturated[k, i, j] = cmd.saturated[i, j]
            hist.mode[k, i] = st.follower.mode[i]
            hist.status[k, i] = cmd.status[i]
            hist.distance[k, i] = cmd.distance[i]
            hist.speed[k, i] = cmd.speed[i]
            hist.arc_length[k, i] = cmd.arc_length[i]
            hist.lam[k, i] = st.follower.lam[i]
            hist.yaw_rate[k, i] = cmd.yaw_rate[i]
            hist.det[k, i] = cmd.det[i]
            if st.alive[i]:
                code = COMPLETED
                if not finite:
                    code = NON_FINITE
                elif cmd.distance[i] > ld.divergence_distance:
                    code = DIVERGED
                elif rate_max > ld.max_body_rate:
                    code = TUMBLING
                if code != COMPLETED:
                    st.alive[i] = False
                    st.end_code[i] = code
                    st.end_step[i] = k
            if k == ld.steps:
                break
            alive = st.alive[i]
            for j in range(4):
                command[j] = cmd.rotor_thrusts[i, j] if alive else thrust[j] * health[j]
            for _ in range(ld.substeps):
                plant_step(ld.plant, state, thrust, health, command, ld.plant_step, st.saturated_steps[i], pws)
                if not alive:  # freeze ended vehicles
                    for j in range(12):
                        state[j] = hist.state[k, i, j]


def loop_data(scenario, steps: int) -> LoopData:
    follower = FollowerData(
        law=law_data(scenario.vehicle, scenario.path, scenario.speed, scenario.gains, scenario.limits),
        period=float(scenario.control_period),
        thrust_min=float(scenario.rotors.thrust_min),
        thrust_max=float(scenario.rotors.thrust_max),
    )
    return LoopData(
        follower=follower,
        plant=plant_constants(scenario.vehicle, scenario.rotors),
        plant_step=float(scenario.plant_step),
        substeps=int(round(scenario.control_period / scenario.plant_step)),
        steps=int(steps),
        divergence_distance=float(scenario.divergence_distance),
        max_body_rate=float(scenario.max_body_rate),
        fault_tolerant=scenario.law == "fault_tolerant",
        noise_std=np.ascontiguousarray(scenario.noise.std_vector(), dtype=float),
    )


def run_loop(scenario, x0: np.ndarray, fault_rotor, fault_time, fault_health, fault_delay, steps: int):
    """Run the compiled loop; returns (history dict sliced to the last period, switch_time, end codes).

    Arguments are validated by the caller (headless.simulate): x0 (N, 12), fault arrays (N,).
    """
    size = x0.shape[0]
    ld = loop_data(scenario, steps)
    hover = scenario.vehicle.hover_thrust
    follower = FollowerState(
        thrust=np.full(size, float(scenario.initial_thrust)),
        thrust_rate=np.zeros(size),
        mode=np.zeros(size, dtype=np.int64),
        lam=np.full(size, np.nan),
    )
    st = LoopState(
        state=np.array(x0, dtype=float, order="C"),
        rotor_thrust=np.full((size, 4), hover / 4.0),
        health=np.ones((size, 4)),
        saturated_steps=np.zeros((size, 4), dtype=np.int64),
        follower=follower,
        injected=np.zeros(size, dtype=np.bool_),
        announced=np.zeros(size, dtype=np.bool_),
        switch_time=np.full(size, np.nan),
        alive=np.ones(size, dtype=np.bool_),
        end_code=np.zeros(size, dtype=np.int64),
        end_step=np.full(size, steps, dtype=np.int64),
        fault_rotor=np.ascontiguousarray(fault_rotor, dtype=np.int64),
        fault_time=np.ascontiguousarray(fault_time, dtype=float),
        fault_health=np.ascontiguousarray(fault_health, dtype=float),
        fault_delay=np.ascontiguousarray(fault_delay, dtype=float),
    )
    shape = (steps + 1, size)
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
    )
    rec = new_record(size)
    cmd = new_command_record(size)
    rng = np.random.default_rng(scenario.noise.seed) if scenario.noise.enabled else None
    no_noise = np.zeros((0, size, 12))
    last = steps
    for k0 in range(0, steps + 1, CHUNK):
        k1 = min(k0 + CHUNK, steps + 1)
        noise = rng.standard_normal((k1 - k0, size, 12)) if rng is not None else no_noise
        run_chunk(ld, st, hist, k0, k1, noise, rec, cmd)
        if not np.any(st.alive):
            last = int(np.max(st.end_step))
            break
    sl = slice(0, last + 1)
    history = {name: getattr(hist, name)[sl] for name in History._fields}
    return history, st.switch_time, st.end_code
