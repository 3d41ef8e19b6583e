"""Rotor allocation: the controller's last stage, which makes every rotor command realizable.

Why this module exists. The laws compute the rotor thrusts that realize their wrench; with real rotors
(thrust in [f_min, f_max]) some of those thrusts are out of range, above all in the transient after a
failure, when the three-rotor law asks the rotor opposite the failed one for less than 0 N. Clipping
each rotor on its own (``clip``, the seed's law "clipped") then changes every channel at once: with M2
failed and f4 wanted at −5 N, clipping f4 to 0 adds 5 N of total thrust and all of its yaw torque, on
top of losing the roll torque that cannot be had.

``priority`` allocates the three rotors that are left in a fixed order of what to keep, each step
exact and in closed form (no iteration, no optimizer):

1. the opposite rotor ("opp") is set to its wanted thrust clipped to the limits: the one-sided torque
   is lost only where it has to be;
2. the total thrust τf is kept: the pair of adjacent rotors (a, b) carries what opp cannot;
3. the pair's difference f_a − f_b (the two-sided torque) is kept before the total thrust: it is
   clipped to ±(f_max − f_min), then the pair's sum to [2 f_min + |Δ|, 2 f_max − |Δ|], so
   f_a = (S + Δ)/2 and f_b = (S − Δ)/2 are both within the limits by construction.

Where every wanted thrust is within the limits the allocation returns them unchanged, bit for bit:
the controller then *is* the law (the seed's three-rotor law when the coning bias is 0). The nominal
mode (four rotors) clips each rotor, as before. The failed rotor is commanded f_min (0 N for real
rotors). ``compiled/follower_kernel.allocate_priority`` is the compiled twin.
"""

from __future__ import annotations

import numpy as np

from .coning import OPPOSITE_ROTOR

ALLOCATIONS = ("priority", "clip")

#: (adjacent a, adjacent b) of each failed rotor, 1-based; their torques are opposite (t_b = −t_a).
ADJACENT_ROTORS = {1: (2, 4), 2: (1, 3), 3: (2, 4), 4: (1, 3)}


def check_allocation(method: str) -> str:
    """``method`` if it names an allocation, else ValueError naming the field and the choices."""
    if method not in ALLOCATIONS:
        raise ValueError(f"controller.allocation: expected one of {', '.join(ALLOCATIONS)}, got {method!r}")
    return method


def allocate(thrusts: np.ndarray, mode: np.ndarray, thrust_min: float, thrust_max: float,
             method: str = "priority") -> tuple[np.ndarray, np.ndarray]:
    """Rotor commands within [thrust_min, thrust_max] from the wanted thrusts.

    Args:
        thrusts: (N, 4) wanted rotor thrusts, N, finite.
        mode: (N,) 0 nominal, i the three-rotor law of failed rotor i.
        thrust_min, thrust_max: rotor limits, N (±inf when unbounded).
        method: "priority" (module docstring) or "clip" (each rotor on its own).

    Returns:
        (commands (N, 4), changed (N, 4) bool: the command differs from the wanted thrust).
    """
    thrusts = np.asarray(thrusts, dtype=float)
    commands = np.clip(thrusts, thrust_min, thrust_max)
    if check_allocation(method) == "priority":
        lo, hi = float(thrust_min), float(thrust_max)
        for failed, (a, b) in ADJACENT_ROTORS.items():
            rows = np.flatnonzero((mode == failed) & np.any(commands != thrusts, axis=1))
            if rows.size == 0:
                continue
            f = thrusts[rows]
            o = OPPOSITE_ROTOR[failed] - 1
            a, b = a - 1, b - 1
            f_opp = np.clip(f[:, o], lo, hi)
            pair_sum = f[:, a] + f[:, b] + (f[:, o] - f_opp)
            span = hi - lo
            diff = np.clip(f[:, a] - f[:, b], -span, span)
            pair_sum = np.clip(pair_sum, 2.0 * lo + np.abs(diff), 2.0 * hi - np.abs(diff))
            out = commands[rows]
            out[:, o] = f_opp
            out[:, a] = np.clip(0.5 * (pair_sum + diff), lo, hi)  # rounding only: in range by construction
            out[:, b] = np.clip(0.5 * (pair_sum - diff), lo, hi)
            out[:, failed - 1] = np.clip(f[:, failed - 1], lo, hi)
            commands[rows] = out
    return commands, commands != thrusts
