"""Compiled plant step: RK4 of the 12-state model with rotor lag, health and saturation counting.

The same model and integration as :class:`ftquad_sim.plant.Plant` (``dynamics.state_derivative``,
commands clipped to the rotor limits and counted, first-order motor lag, health scaling thrust and
its yaw torque), for one vehicle per call in a compiled loop. :class:`CompiledPlant` is a drop-in
``Plant`` whose :meth:`~CompiledPlant.step` runs it. Needs numba (``ftquad_control.compiled``
decides when it is used).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .mixing import mixer_matrix
from .plant import Plant
from .rotors import RotorParams
from .vehicle import VehicleParams

__all__ = ["PLANT_CONSTANTS_SIZE", "plant_constants", "new_plant_scratch", "plant_step", "CompiledPlant"]

jit = numba.njit(cache=True, error_model="numpy", nogil=True)
# Non-allocating kernels run without reference counting (see ftquad_control/compiled/_numba.py).
kernel = numba.njit(cache=True, error_model="numpy", nogil=True, _nrt=False)


# The plant's constants as one float vector (rows of an (N, PLANT_CONSTANTS_SIZE) array when every vehicle
# flies its own plant model): a row per vehicle is one argument of a kernel, whatever the batch.
PC_MASS, PC_INERTIA_X, PC_INERTIA_Y, PC_INERTIA_Z = 0, 1, 2, 3
PC_TRANSLATIONAL_DRAG, PC_ROTATIONAL_DRAG, PC_GRAVITY = 4, 5, 6
PC_THRUST_MIN, PC_THRUST_MAX, PC_TIME_CONSTANT = 7, 8, 9
PC_MIXER = 10  # 16 entries: wrench_j = Σ_i mixer[j, i] f_i at PC_MIXER + 4 j + i
PLANT_CONSTANTS_SIZE = PC_MIXER + 16


def plant_constants(vehicle: VehicleParams, rotors: RotorParams) -> np.ndarray:
    """The constants of :func:`plant_step` for one plant model: (PLANT_CONSTANTS_SIZE,) float64,
    the PC_* entries (kg, kg·m², N·s/m, N·m·s/rad, m/s², N, s; the (4, 4) mixer of eq. (2) row-major)."""
    pc = np.empty(PLANT_CONSTANTS_SIZE)
    pc[PC_MASS] = vehicle.mass
    pc[PC_INERTIA_X] = vehicle.inertia_x
    pc[PC_INERTIA_Y] = vehicle.inertia_y
    pc[PC_INERTIA_Z] = vehicle.inertia_z
    pc[PC_TRANSLATIONAL_DRAG] = vehicle.translational_drag
    pc[PC_ROTATIONAL_DRAG] = vehicle.rotational_drag
    pc[PC_GRAVITY] = vehicle.gravity
    pc[PC_THRUST_MIN] = rotors.thrust_min
    pc[PC_THRUST_MAX] = rotors.thrust_max
    pc[PC_TIME_CONSTANT] = rotors.time_constant
    pc[PC_MIXER:] = np.asarray(mixer_matrix(vehicle), dtype=float).ravel()
    return pc


# Scratch rows of plant_step, ws (PLANT_SCRATCH_ROWS, 12): one array, since numba's compile time
# grows with the number of arrays a function receives.
_COMMAND, _WRENCH, _XS, _FS, _KX, _KF = 0, 1, 2, 3, 4, 8  # _KX, _KF: 4 rows each (RK4 stages)
PLANT_SCRATCH_ROWS = 12


@jit
def new_plant_scratch():
    return np.zeros((PLANT_SCRATCH_ROWS, 12))


@kernel
def state_derivative(x, wrench, pc, out):
    """ẋ of eq. (1) (corrected) for one state (dynamics.state_derivative)."""
    phi, theta, psi = x[0], x[1], x[2]
    p, q, r = x[3], x[4], x[5]
    c1, s1 = math.cos(phi), math.sin(phi)
    c2, s2 = math.cos(theta), math.sin(theta)
    c3, s3 = math.cos(psi), math.sin(psi)
    a = q * s1 + r * c1
    out[0] = p + a * s2 / c2
    out[1] = q * c1 - r * s1
    out[2] = a / c2
    ix, iy, iz, kr = pc[PC_INERTIA_X], pc[PC_INERTIA_Y], pc[PC_INERTIA_Z], pc[PC_ROTATIONAL_DRAG]
    out[3] = ((iy - iz) * q * r - kr * p + wrench[1]) / ix
    out[4] = ((iz - ix) * p * r - kr * q + wrench[2]) / iy
    out[5] = ((ix - iy) * p * q - kr * r + wrench[3]) / iz
    out[6] = x[9]
    out[7] = x[10]
    out[8] = x[11]
    drag = pc[PC_TRANSLATIONAL_DRAG] / pc[PC_MASS]
    thrust = wrench[0] / pc[PC_MASS]
    out[9] = -drag * x[9] - thrust * (c1 * s2 * c3 + s1 * s3)
    out[10] = -drag * x[10] - thrust * (c1 * s2 * s3 - s1 * c3)
    out[11] = -drag * x[11] - thrust * (c1 * c2) + pc[PC_GRAVITY]


@kernel
def _stage(pc, x, f, health, command, kx, kf, wrench):
    """One RK4 stage: ẋ and ḟ at (x, f) with the command held (Plant._derivative)."""
    for j in range(4):
        acc = 0.0
        for i in range(4):
            acc += (f[i] * health[i]) * pc[PC_MIXER + 4 * j + i]
        wrench[j] = acc
    state_derivative(x, wrench, pc, kx)
    for i in range(4):
        kf[i] = (command[i] - f[i]) / pc[PC_TIME_CONSTANT] if pc[PC_TIME_CONSTANT] > 0 else 0.0


@kernel
def plant_step(pc, x, rotor_thrust, health, command_in, dt, saturated_steps, ws):
    """Advance one vehicle dt seconds (Plant.step): x (12,), rotor_thrust (4,) and
    saturated_steps (4,) in place; the command (4,) is clipped to the rotor limits."""
    command, wrench = ws[_COMMAND], ws[_WRENCH]
    for i in range(4):
        c = min(max(command_in[i], pc[PC_THRUST_MIN]), pc[PC_THRUST_MAX])
        if c != command_in[i]:
            saturated_steps[i] += 1
        command[i] = c
        if pc[PC_TIME_CONSTANT] == 0:
            rotor_thrust[i] = c
    kx, kf, xs, fs = ws[_KX:_KX + 4], ws[_KF:_KF + 4], ws[_XS], ws[_FS]
    _stage(pc, x, rotor_thrust, health, command, kx[0], kf[0], wrench)
    for s, h in ((1, 0.5), (2, 0.5), (3, 1.0)):
        for j in range(12):
            xs[j] = x[j] + h * dt * kx[s - 1, j]
        for j in range(4):
            fs[j] = rotor_thrust[j] + h * dt * kf[s - 1, j]
        _stage(pc, xs, fs, health, command, kx[s], kf[s], wrench)
    for j in range(12):
        x[j] = x[j] + (dt / 6.0) * (kx[0, j] + 2 * kx[1, j] + 2 * kx[2, j] + kx[3, j])
    if pc[PC_TIME_CONSTANT] > 0:
        for j in range(4):
            rotor_thrust[j] = rotor_thrust[j] + (dt / 6.0) * (kf[0, j] + 2 * kf[1, j] + 2 * kf[2, j] + kf[3, j])


@jit
def plant_step_batch(pc, states, rotor_thrust, health, commands, dt, saturated_steps):
    ws = new_plant_scratch()
    for n in range(states.shape[0]):
        plant_step(pc, states[n], rotor_thrust[n], health[n], commands[n], dt, saturated_steps[n], ws)


@jit
def plant_step_each(pcs, states, rotor_thrust, health, commands, dt, saturated_steps):
    """plant_step_batch with each vehicle's own plant constants, pcs (N, PLANT_CONSTANTS_SIZE)."""
    ws = new_plant_scratch()
    for n in range(states.shape[0]):
        plant_step(pcs[n], states[n], rotor_thrust[n], health[n], commands[n], dt, saturated_steps[n], ws)


class CompiledPlant(Plant):
    """:class:`~ftquad_sim.plant.Plant` with the RK4 step compiled (same arguments and state).

    ``constants``: (N, PLANT_CONSTANTS_SIZE) rows of :func:`plant_constants`, each vehicle flying its own
    plant model (model mismatch); default the one model of ``vehicle`` and ``rotors``.
    """

    def __init__(self, *args, constants: np.ndarray | None = None, **kwargs):
        super().__init__(*args, **kwargs)
        self._constants = plant_constants(self.vehicle, self.rotors) if constants is None else \
            np.ascontiguousarray(constants, dtype=float)

    def step(self, command: np.ndarray, dt: float) -> None:
        if command.__class__ is np.ndarray and command.shape == (4,) and command.dtype == np.float64 \
                and self.size == 1:
            # one vehicle's four thrusts (a ROS plant's every step): checked in Python floats,
            # ~3 µs less than broadcasting and np.isfinite on four values
            command = np.ascontiguousarray(command.reshape(1, 4))
            finite = all(map(math.isfinite, command[0].tolist()))
        else:
            command = np.ascontiguousarray(np.broadcast_to(np.asarray(command, dtype=float), (self.size, 4)))
            finite = bool(np.isfinite(command).all())
        if not finite:
            raise ValueError("rotor thrust command: non-finite values are never integrated")
        # New arrays each step, as Plant.step (callers may hold the previous state).
        state = np.array(self.state, dtype=float)
        thrust = np.array(self.rotor_thrust, dtype=float)
        health = np.ascontiguousarray(self.health, dtype=float)
        if self._constants.ndim == 2:
            plant_step_each(self._constants, state, thrust, health, command, float(dt), self.saturated_steps)
        else:
            plant_step_batch(self._constants, state, thrust, health, command, float(dt), self.saturated_steps)
        self.state, self.rotor_thrust = state, thrust
        self.steps += 1
