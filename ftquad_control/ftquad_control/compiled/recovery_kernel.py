"""Compiled twin of the recovery controller's prediction model (laws/recovery_mpc.interval_map).

Φ is ftquad's compiled plant step (``ftquad_sim.compiled_plant.plant_step``: RK4 of eq. (1) with the rotor
lag and health) repeated over the interval, with the rotor limits lifted (the plant constants' thrust range
set to ±inf by the caller) so the forward differences at a bound see the model, not the clip. The
recovery controller's rollouts (sequential over the horizon) are where the numpy reference spends its
time: here they are one compiled call for all candidate plans.
"""

from __future__ import annotations

import numpy as np
from ftquad_sim.compiled_plant import new_plant_scratch, plant_step

from ._numba import jit, kernel

__all__ = ["interval_map_batch", "rollout_batch"]


@kernel
def _interval(pc, health, x, f, u, dt, steps, saturated, ws):
    """Advance the 12-state x and the rotor thrusts f (in place) ``steps`` plant steps of dt s under u."""
    for _ in range(steps):
        plant_step(pc, x, f, health, u, dt, saturated, ws)


@jit
def interval_map_batch(pc, health, z, u, interval, steps, out):
    """out[k] = Φ(z[k], u[k]) for K extended states z (K, 16) and commands u (K, 4), N: ``steps`` plant
    steps of interval/steps s each."""
    ws = new_plant_scratch()
    saturated = np.zeros(4, dtype=np.int64)
    x = np.empty(12)
    f = np.empty(4)
    for k in range(z.shape[0]):
        x[:] = z[k, :12]
        f[:] = z[k, 12:]
        _interval(pc, health, x, f, u[k], interval / steps, steps, saturated, ws)
        out[k, :12] = x
        out[k, 12:] = f


@jit
def rollout_batch(pc, health, z0, plans, interval, steps, out):
    """out[c] = the predicted extended states (n + 1, 16) from z0 (16,) under plans[c] (n, 4), for C plans."""
    ws = new_plant_scratch()
    saturated = np.zeros(4, dtype=np.int64)
    x = np.empty(12)
    f = np.empty(4)
    for c in range(plans.shape[0]):
        x[:] = z0[:12]
        f[:] = z0[12:]
        out[c, 0, :12] = x
        out[c, 0, 12:] = f
        for k in range(plans.shape[1]):
            _interval(pc, health, x, f, plans[c, k], interval / steps, steps, saturated, ws)
            out[c, k + 1, :12] = x
            out[c, k + 1, 12:] = f
