"""What the path follower gives each control period, and the constants the follower engines share.

Its own module so that the numpy follower (:mod:`.path_follower`) and the compiled one
(:mod:`ftquad_control.compiled.api`) both use it without importing each other.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ftquad_control.laws.transverse_feedback import Linearization

__all__ = ["FollowerCommand", "NOMINAL", "lag_lead"]

NOMINAL = 0  # mode value for the four-rotor law; modes 1..4 are "rotor i failed"


def low_pass_factor(bandwidth: float, period: float) -> float:
    """1 − exp(−ω T): the per-period gain of a first-order low-pass of bandwidth ω (rad/s) sampled at T (s)."""
    return float(-np.expm1(-bandwidth * period))


def lag_lead(time_constant: float, period: float, enabled: bool, bandwidth: float) -> tuple[float, float]:
    """(τ_m/T, 1 − exp(−ω_f T)): the motor-lag lead's gain (0 when disabled) and its low-pass factor,
    for the motor time constant τ_m (s), the control period T (s) and the low-pass ω_f (rad/s)."""
    return (time_constant / period if enabled else 0.0), low_pass_factor(bandwidth, period)


def position_filter_gain(bandwidth: float, period: float) -> float:
    """g = 1 − exp(−ω_c T) of the follower's position filter (0: off) for its bandwidth ω_c (rad/s) and
    the control period T (s).

    The filter is complementary: the measured velocity carries the position from one period to the next
    (trapezoid), the measured position corrects it with gain g,

        p̃_k = p̂_{k−1} + T (v_{k−1} + v_k)/2,    p̂_k = p̃_k + g (p_k − p̃_k).

    Unbiased velocity keeps p̂ on the true motion with no lag; white position noise σ_p is cut to
    σ_p·√(g/(2 − g)) (0.04 σ_p at ω_c = 2 rad/s, T = 2 ms) and the velocity noise enters integrated, as
    σ_v T/√(g(2 − g)) (0.05 s · σ_v). It assumes one period per step, like the lag lead.
    """
    return low_pass_factor(bandwidth, period) if bandwidth > 0.0 else 0.0


@dataclass
class FollowerCommand:
    """One control period's output for N vehicles.

    Attributes:
        rotor_thrusts: (N, 4) commanded rotor thrusts, N, within the rotor limits.
        wrench: (N, 4) commanded (τf, τp, τq, τr) before rotor limits, N and N·m.
        inputs: (N, 4) law inputs (u_d, then the torques in the mode's order; unused entries 0).
        mode: (N,) 0 nominal, i = three-rotor law for failed rotor i.
        status: (N,) LawStatus flags.
        saturated: (N, 4) which rotor commands were clipped to the limits.
        distance: (N,) transversal error, m.
        speed: (N,) speed along the path dπ/dt, m/s.
        arc_length: (N,) π, m.
        yaw_rate: (N,) ψ̇, rad/s.
        det: (N,) det D of the active law.
        linearizations: mode → (indices, Linearization) for the modes evaluated (a dict, or on the
            compiled engine a mapping built when first read).
    """

    rotor_thrusts: np.ndarray
    wrench: np.ndarray
    inputs: np.ndarray
    mode: np.ndarray
    status: np.ndarray
    saturated: np.ndarray
    distance: np.ndarray
    speed: np.ndarray
    arc_length: np.ndarray
    yaw_rate: np.ndarray
    det: np.ndarray
    linearizations: Mapping[int, tuple[np.ndarray, Linearization]]
