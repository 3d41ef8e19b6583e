"""Compiled :meth:`ftquad_control.follower.path_follower.PathFollower.step` for one vehicle.

Per vehicle: the law of its mode at the extended state (measured 12-state, τf, τ̇f), the
period-average thrust τf + τ̇f T/2 + u_d T²/6 with the torques realized by the mode's mixing,
the exact integration of τ̈f = u_d over the period, and the rotor commands made finite and allocated
within the rotor limits (allocate_priority, or clipped). Follower state, law and command records are rows of
flat arrays (:mod:`.layout`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ftquad_control.laws.allocation import ADJACENT_ROTORS
from ftquad_control.laws.coning import OPPOSITE_ROTOR

from . import layout as L
from ._numba import kernel
from .law_kernel import LawData, law_state

__all__ = ["FollowerData", "allocate_priority", "follower_step_one", "follower_step", "law_batch", "ALLOCATION_CODES"]

#: controller.allocation → FollowerData.allocation
ALLOCATION_CODES = {"clip": 0, "priority": 1}
# Per failed rotor (index 1..4): the opposite rotor and the adjacent pair (a, b), 1-based, as tuples
# numba freezes (from laws.coning.OPPOSITE_ROTOR and laws.allocation.ADJACENT_ROTORS).
_OPPOSITE = (0,) + tuple(OPPOSITE_ROTOR[r] for r in (1, 2, 3, 4))
_ADJACENT_A = (0,) + tuple(ADJACENT_ROTORS[r][0] for r in (1, 2, 3, 4))
_ADJACENT_B = (0,) + tuple(ADJACENT_ROTORS[r][1] for r in (1, 2, 3, 4))


class FollowerData(NamedTuple):
    law: LawData
    period: float  # T, s
    thrust_min: float  # rotor limits, N (±inf when unbounded)
    thrust_max: float
    lead: float  # τ_m / T of the motor-lag lead (0: none), PathFollower.lead
    lead_alpha: float  # 1 − exp(−ω_f T) of the lead's low-pass, PathFollower.lead_alpha
    allocation: int  # ALLOCATION_CODES[PathFollower.allocation]
    position_gain: float  # g of the position filter (0: off), PathFollower.position_gain


@kernel
def filter_position(fd, x, fstate):
    """PathFollower.filter_position for one vehicle: x[6:9] (measured position) replaced by p̂, the filter
    (fstate F_POSITION, F_VELOCITY) advanced with the measured velocity x[9:12]."""
    T, g = fd.period, fd.position_gain
    fresh = False
    for j in range(3):
        if not math.isfinite(fstate[L.F_POSITION + j]):
            fresh = True
    for j in range(3):
        velocity = x[9 + j]
        if fresh:
            estimate = x[6 + j]
        else:
            predicted = fstate[L.F_POSITION + j] + 0.5 * T * (fstate[L.F_VELOCITY + j] + velocity)
            estimate = predicted + g * (x[6 + j] - predicted)
        fstate[L.F_POSITION + j] = estimate
        fstate[L.F_VELOCITY + j] = velocity
        x[6 + j] = estimate


@kernel
def allocate_priority(mode, wanted, lo, hi, out):
    """laws.allocation.allocate(method="priority") for one vehicle: wanted thrusts (4,) → out (4,), N.

    Each rotor clipped to [lo, hi]; in a three-rotor mode with a limit binding, the opposite rotor
    clipped, the total thrust kept by the adjacent pair, their difference kept before their sum.
    """
    binding = False
    for a in range(4):
        c = min(max(wanted[a], lo), hi)
        out[a] = c
        if c != wanted[a]:
            binding = True
    if mode == 0 or not binding:
        return
    o, ra, rb = _OPPOSITE[mode] - 1, _ADJACENT_A[mode] - 1, _ADJACENT_B[mode] - 1
    f_opp = min(max(wanted[o], lo), hi)
    pair_sum = wanted[ra] + wanted[rb] + (wanted[o] - f_opp)
    span = hi - lo
    diff = min(max(wanted[ra] - wanted[rb], -span), span)
    pair_sum = min(max(pair_sum, 2.0 * lo + abs(diff)), 2.0 * hi - abs(diff))
    out[o] = f_opp
    out[ra] = min(max(0.5 * (pair_sum + diff), lo), hi)
    out[rb] = min(max(0.5 * (pair_sum - diff), lo), hi)


@kernel
def follower_step_one(fd, measured, fstate, rec, status, cmd, W):
    """One vehicle's command for the next period from its measured state (12,); advances its ζ.

    fstate (4,): τf, τ̇f, mode, λ warm start (F_*); rec/status: the law's record (R_*, ST_*);
    cmd (COMMAND_SIZE,): the FollowerCommand fields (C_*).
    """
    law = fd.law
    T = fd.period
    x = W[L.W_XE]
    for j in range(12):
        x[j] = measured[j]
    if fd.position_gain > 0.0:
        filter_position(fd, x, fstate)
    thrust, rate = fstate[L.F_THRUST], fstate[L.F_RATE]
    x[12] = thrust
    x[13] = rate
    mode = int(fstate[L.F_MODE])
    law_state(law, mode, x, fstate[L.F_LAM], rec, status, W)
    u = rec[L.R_INPUTS:L.R_INPUTS + 4]
    u_d = u[0]
    # Period-average thrust under τ̈f = u_d (zero-order hold of the continuous law).
    thrust_avg = thrust + rate * T / 2 + u_d * T * T / 6
    md = law.modes[mode]
    n_w = int(md[L.M_K])
    wanted = W[L.W_WANTED]
    cmd[L.C_WRENCH] = thrust_avg
    for a in range(3):
        acc = thrust_avg * md[L.M_C + a]
        for b in range(n_w):
            acc += md[L.M_B + 3 * a + b] * u[1 + b]
        cmd[L.C_WRENCH + 1 + a] = acc
    for a in range(4):
        acc = md[L.M_TFI + 4 * a] * thrust_avg
        for b in range(n_w):
            acc += md[L.M_TFI + 4 * a + 1 + b] * u[1 + b]
        # Never command beyond the rotor limits, never a non-finite thrust.
        if not math.isfinite(acc):
            acc = 0.0
        if fd.lead > 0.0 and a == mode - 1:  # the failed rotor: 0 N, no lead
            fstate[L.F_PREV + a] = np.nan
            fstate[L.F_STEP + a] = 0.0
        elif fd.lead > 0.0:  # lead f + (τ_m/T)·(low-passed f − f_prev) against the first-order motor lag
            prev = fstate[L.F_PREV + a]
            fstate[L.F_PREV + a] = acc
            if math.isfinite(prev):
                step = fstate[L.F_STEP + a] + fd.lead_alpha * ((acc - prev) - fstate[L.F_STEP + a])
                fstate[L.F_STEP + a] = step
                acc = acc + fd.lead * step
        wanted[a] = acc
        cmd[L.C_INPUTS + a] = u[a]
    # Commands within the rotor limits (laws.allocation): clipped, or allocated by priority.
    allocated = W[L.W_ALLOCATED]
    if fd.allocation == 1:
        allocate_priority(mode, wanted, fd.thrust_min, fd.thrust_max, allocated)
    else:
        for a in range(4):
            allocated[a] = min(max(wanted[a], fd.thrust_min), fd.thrust_max)
    for a in range(4):
        cmd[L.C_SATURATED + a] = 1.0 if allocated[a] != wanted[a] else 0.0
        cmd[L.C_ROTORS + a] = allocated[a]
    cmd[L.C_DIST] = rec[L.R_DIST]
    cmd[L.C_SPEED] = rec[L.R_ETA + 1]
    cmd[L.C_ARC] = rec[L.R_ETA]
    cmd[L.C_DET] = rec[L.R_DET]
    lam = rec[L.R_LAM]
    fstate[L.F_LAM] = lam if math.isfinite(lam) else np.nan
    fstate[L.F_THRUST] = thrust + rate * T + 0.5 * u_d * T * T
    fstate[L.F_RATE] = rate + u_d * T
    phi, theta, q, r = x[0], x[1], x[4], x[5]
    cmd[L.C_YAW_RATE] = (q * math.sin(phi) + r * math.cos(phi)) / math.cos(theta)


@kernel
def follower_step(params, info, code, value, modes, arc, guess, period, thrust_min, thrust_max, lead, lead_alpha,
                  allocation, position_gain, measured, thrust, thrust_rate, mode, lam, prev, step, position, velocity,
                  rec, status, cmd, W):
    """PathFollower.step for N vehicles: measured (N, 12); the follower's state arrays thrust,
    thrust_rate, lam (N,) float, mode (N,) int, prev and step (N, 4) (the lag lead's previous thrusts
    and low-passed step) are advanced in place; records (N, ·) out.

    Flat arguments (not a FollowerData tuple) and the caller's scratch W, as law_batch.
    """
    fd = FollowerData(LawData(params, info, code, value, modes, arc, guess), period, thrust_min, thrust_max, lead,
                      lead_alpha, allocation, position_gain)
    fstate = W[L.W_FSTATE]
    for i in range(measured.shape[0]):
        fstate[L.F_THRUST], fstate[L.F_RATE], fstate[L.F_MODE], fstate[L.F_LAM] = (
            thrust[i], thrust_rate[i], mode[i], lam[i])
        for a in range(4):
            fstate[L.F_PREV + a] = prev[i, a]
            fstate[L.F_STEP + a] = step[i, a]
        for j in range(3):
            fstate[L.F_POSITION + j] = position[i, j]
            fstate[L.F_VELOCITY + j] = velocity[i, j]
        follower_step_one(fd, measured[i], fstate, rec[i], status[i], cmd[i], W)
        thrust[i], thrust_rate[i], lam[i] = fstate[L.F_THRUST], fstate[L.F_RATE], fstate[L.F_LAM]
        for a in range(4):
            prev[i, a] = fstate[L.F_PREV + a]
            step[i, a] = fstate[L.F_STEP + a]
        for j in range(3):
            position[i, j] = fstate[L.F_POSITION + j]
            velocity[i, j] = fstate[L.F_VELOCITY + j]


@kernel
def law_batch(params, info, code, value, modes, arc, guess, mode, states, lam_guess, rec, status, W):
    """A law's control at N extended states (N, 14) into rec (N, RECORD_SIZE), status (N, 2).

    The LawData fields come as separate arrays and the scratch W from the caller: numba types a
    tuple argument in Python on every call (~2 µs), arrays through a fast path.
    """
    law = LawData(params, info, code, value, modes, arc, guess)
    for i in range(states.shape[0]):
        law_state(law, mode, states[i], lam_guess[i], rec[i], status[i], W)
