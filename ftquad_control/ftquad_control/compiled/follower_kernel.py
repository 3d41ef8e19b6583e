"""Compiled :meth:`ftquad_control.path_follower.PathFollower.step` for one vehicle.

Per vehicle: the law of its mode at the extended state (measured 12-state, τf, τ̇f), the
period-average thrust τf + τ̇f T/2 + u_d T²/6 with the torques realized by the mode's mixing,
the exact integration of τ̈f = u_d over the period, and the rotor commands made finite and clipped
to the rotor limits.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ._numba import jit
from .law_kernel import LawData, law_state, new_law_scratch

__all__ = ["FollowerData", "FollowerState", "CommandRecord", "new_command_record", "follower_step_one", "follower_step"]


class FollowerData(NamedTuple):
    law: LawData
    period: float  # T, s
    thrust_min: float  # rotor limits, N (±inf when unbounded)
    thrust_max: float


class FollowerState(NamedTuple):
    """The follower's own state per vehicle: compensator (τf, τ̇f), mode, projection warm start."""

    thrust: np.ndarray  # (N,)
    thrust_rate: np.ndarray  # (N,)
    mode: np.ndarray  # (N,) int64
    lam: np.ndarray  # (N,) NaN: search globally


class CommandRecord(NamedTuple):
    """FollowerCommand fields per vehicle (leading dimension N)."""

    rotor_thrusts: np.ndarray  # (N, 4)
    wrench: np.ndarray  # (N, 4)
    inputs: np.ndarray  # (N, 4)
    status: np.ndarray  # (N,) int64
    saturated: np.ndarray  # (N, 4) bool
    distance: np.ndarray
    speed: np.ndarray
    arc_length: np.ndarray
    yaw_rate: np.ndarray
    det: np.ndarray


def new_command_record(n: int) -> CommandRecord:
    return CommandRecord(
        np.zeros((n, 4)), np.zeros((n, 4)), np.zeros((n, 4)), np.zeros(n, dtype=np.int64),
        np.zeros((n, 4), dtype=np.bool_), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n),
    )


@jit
def follower_step_one(fd, measured, i, fs, rec, cmd, ls, x):
    """Vehicle i's command for the next period from its measured state (12,); advances its ζ.

    ``x`` is a (14,) work array for the extended state.
    """
    law = fd.law
    T = fd.period
    for j in range(12):
        x[j] = measured[j]
    x[12] = fs.thrust[i]
    x[13] = fs.thrust_rate[i]
    mode = fs.mode[i]
    law_state(law, mode, x, fs.lam[i], rec, i, ls)
    u = rec.inputs[i]
    u_d = u[0]
    thrust_avg = fs.thrust[i] + fs.thrust_rate[i] * T / 2 + u_d * T * T / 6
    n_w = law.inputs_per_mode[mode]
    tc, B, tfi = law.c[mode], law.B[mode], law.thrusts_from_inputs[mode]
    cmd.wrench[i, 0] = thrust_avg
    for a in range(3):
        acc = thrust_avg * tc[a]
        for b in range(n_w):
            acc += B[a, b] * u[1 + b]
        cmd.wrench[i, 1 + a] = acc
    for a in range(4):
        acc = tfi[a, 0] * thrust_avg
        for b in range(n_w):
            acc += tfi[a, 1 + b] * u[1 + b]
        # Never command beyond the rotor limits, never a non-finite thrust.
        if not math.isfinite(acc):
            acc = 0.0
        clipped = min(max(acc, fd.thrust_min), fd.thrust_max)
        cmd.saturated[i, a] = clipped != acc
        cmd.rotor_thrusts[i, a] = clipped
        cmd.inputs[i, a] = u[a]
    cmd.status[i] = rec.status[i]
    cmd.distance[i] = rec.distance[i]
    cmd.speed[i] = rec.eta[i, 1]
    cmd.arc_length[i] = rec.eta[i, 0]
    cmd.det[i] = rec.det[i]
    lam = rec.lam[i]
    fs.lam[i] = lam if math.isfinite(lam) else np.nan
    fs.thrust[i] = fs.thrust[i] + fs.thrust_rate[i] * T + 0.5 * u_d * T * T
    fs.thrust_rate[i] = fs.thrust_rate[i] + u_d * T
    phi, theta, q, r = x[0], x[1], x[4], x[5]
    cmd.yaw_rate[i] = (q * math.sin(phi) + r * math.cos(phi)) / math.cos(theta)


@jit
def follower_step(fd, measured, fs, rec, cmd):
    """PathFollower.step for N vehicles, measured (N, 12)."""
    ls = new_law_scratch(fd.law)
    x = np.zeros(14)
    for i in range(measured.shape[0]):
        follower_step_one(fd, measured[i], i, fs, rec, cmd, ls, x)


@jit
def law_batch(law, mode, states, lam_guess, rec):
    """A law's control at N extended states (N, 14) into rec (the CompiledLaw kernel)."""
    ls = new_law_scratch(law)
    for i in range(states.shape[0]):
        law_state(law, mode, states[i], lam_guess[i], rec, i, ls)
