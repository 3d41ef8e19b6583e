"""Streaming metrics in the compiled loop: one vehicle's accumulator updated every control period.

The same columns and the same floating-point operations, in the same order, as
:func:`ftquad_control.tools.metrics.accumulate_period` (numpy engine) and
:func:`ftquad_control.tools.metrics.accumulate_history` (from histories): counts, running maxima and minima
(NaN-propagating, as ``np.maximum``), and sums added period after period from 0.
"""

from __future__ import annotations

import numpy as np

from ftquad_control.tools import metrics as M

from . import layout as L
from ._numba import kernel
from .tape import eval_tape

__all__ = ["accumulate_period_one", "desired_speed"]

ROWS, LAST_TIME, LAST_DISTANCE, LAST_YAW = M.ACC_ROWS, M.ACC_LAST_TIME, M.ACC_LAST_DISTANCE, M.ACC_LAST_YAW_RATE
MAX_ABS_YAW, WINDOW_ROWS, WINDOW_MAX = M.ACC_MAX_ABS_YAW_RATE, M.ACC_WINDOW_ROWS, M.ACC_WINDOW_MAX_DISTANCE
WINDOW_SPEED, WINDOW_SQ_ERROR = M.ACC_WINDOW_SPEED_SUM, M.ACC_WINDOW_SQUARED_SPEED_ERROR_SUM
AFTER_ROWS, AFTER_MAX, SATURATED = M.ACC_AFTER_FAULT_ROWS, M.ACC_AFTER_FAULT_MAX_DISTANCE, M.ACC_SATURATED_COUNT
THRUST_MIN, THRUST_MAX = M.ACC_THRUST_MIN, M.ACC_THRUST_MAX
TRUE_LAST, TRUE_WINDOW_MAX, TRUE_AFTER_MAX = (M.ACC_TRUE_LAST_DISTANCE, M.ACC_TRUE_WINDOW_MAX_DISTANCE,
                                              M.ACC_TRUE_AFTER_FAULT_MAX_DISTANCE)


@kernel
def _maximum(a, x):
    """np.maximum(a, x) for scalars: NaN if either is NaN."""
    if a != a:
        return a
    if x != x or x > a:
        return x
    return a


@kernel
def _minimum(a, x):
    """np.minimum(a, x) for scalars: NaN if either is NaN."""
    if a != a:
        return a
    if x != x or x < a:
        return x
    return a


@kernel
def desired_speed(law, arc, W):
    """v_d at arc length ``arc`` (m), m/s, from the law's speed tape (as tangential_input evaluates it)."""
    info = law.info
    inp = W[L.W_SPEED_IN]
    inp[0] = arc
    work = W[L.W_TAPE:]
    eval_tape(law.code, law.value, info[L.SPEED_START], info[L.SPEED_STOP], W[L.W_SPEED_IN:L.W_SPEED_IN + 1],
              np.int64(1), work, W)
    return work[info[L.SPEED_OUT]][0]


@kernel
def accumulate_period_one(acc, t, distance, speed, desired, yaw_rate, thrust, health, cmd, window_from, fault_from,
                          true_distance):
    """Add one period of one vehicle to its accumulator acc (ACC_SIZE,): time t (s), transversal error and
    true transversal error (m),
    speed and desired speed (m/s), yaw rate (rad/s), the rotors' thrust before health (4,) and their
    health (4,) (applied thrust = thrust · health, N), the follower's command row ``cmd`` (its saturation
    flags), the window and after-fault thresholds (s)."""
    acc[ROWS] += 1.0
    acc[LAST_TIME] = t
    acc[LAST_DISTANCE] = distance
    acc[TRUE_LAST] = true_distance
    acc[LAST_YAW] = yaw_rate
    acc[MAX_ABS_YAW] = _maximum(acc[MAX_ABS_YAW], abs(yaw_rate))
    if t >= window_from:
        error = speed - desired
        acc[WINDOW_ROWS] += 1.0
        acc[WINDOW_MAX] = _maximum(acc[WINDOW_MAX], distance)
        acc[TRUE_WINDOW_MAX] = _maximum(acc[TRUE_WINDOW_MAX], true_distance)
        acc[WINDOW_SPEED] += speed
        acc[WINDOW_SQ_ERROR] += error * error
    if t >= fault_from:
        acc[AFTER_ROWS] += 1.0
        acc[AFTER_MAX] = _maximum(acc[AFTER_MAX], distance)
        acc[TRUE_AFTER_MAX] = _maximum(acc[TRUE_AFTER_MAX], true_distance)
    for j in range(4):
        applied = thrust[j] * health[j]
        acc[THRUST_MIN + j] = _minimum(acc[THRUST_MIN + j], applied)
        acc[THRUST_MAX + j] = _maximum(acc[THRUST_MAX + j], applied)
        if cmd[L.C_SATURATED + j] != 0.0:
            acc[SATURATED] += 1.0
