"""Compiled nominal and three-rotor laws for one extended state.

:func:`law_state` is ``NominalLaw.control`` (mode 0) or ``ThreeRotorLaw.control`` (mode i = rotor i
failed) for one state: the position derivatives to snap and the input matrix G
(:mod:`~ftquad_control.laws.position_derivatives`), the path outputs (:mod:`.path_kernel`), D, the
internal dynamics, the singularity status, the auxiliary controllers (with the speed-profile
feedforward) and u = D⁻¹(−drift + v) (:mod:`~ftquad_control.laws.transverse_feedback`). The laws of all
five modes are rows of one table, so one kernel serves every mode.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import sympy
from ftquad_sim.mixing import TorqueMap
from ftquad_sim.vehicle import VehicleParams

from ftquad_control.geometry.paths import Path
from ftquad_control.geometry.speed_profile import SpeedProfile
from ftquad_control.laws.coning import ConingSettings, bias_torque_direction
from ftquad_control.laws.gains import Gains
from ftquad_control.laws.transverse_feedback import LawStatus, SingularityLimits

from . import layout as L
from ._numba import jit, kernel
from .path_kernel import evaluate, path_arrays
from .tape import build_tape, eval_tape, pack_tapes
from .taylor import FACTORIALS

__all__ = ["LawData", "law_data", "new_scratch", "law_state"]

NON_FINITE = int(LawStatus.NON_FINITE)
LOW_THRUST = int(LawStatus.LOW_THRUST)
ATTITUDE_SINGULAR = int(LawStatus.ATTITUDE_SINGULAR)
OUTSIDE_TUBE = int(LawStatus.OUTSIDE_TUBE)
DECOUPLING_SINGULAR = int(LawStatus.DECOUPLING_SINGULAR)


class LawData(NamedTuple):
    """Both laws (every mode), the path and the speed profile as seven arrays (:mod:`.layout`)."""

    params: np.ndarray  # (PARAMS_SIZE,) float
    info: np.ndarray  # (INFO_SIZE,) int64
    code: np.ndarray  # (nodes, 4) int64: the σ, s and v_d tapes
    value: np.ndarray  # (nodes,) float
    modes: np.ndarray  # (5, MODE_SIZE) float
    arc: np.ndarray  # (2, M): arc-length table (λ nodes, A)
    guess: np.ndarray  # (G, 4): global-search grid (λ, σ(λ))


def law_data(vehicle: VehicleParams, path: Path, speed: SpeedProfile, gains: Gains,
             limits: SingularityLimits | None = None, coning: ConingSettings | None = None) -> LawData:
    """Tables of both laws for every mode (raises TapeError for an unsupported path expression)."""
    limits = limits or SingularityLimits()
    coning = coning or ConingSettings()
    pa = path_arrays(path)
    speed_tape = build_tape([sympy.sympify(speed.expr)], ["arc"])
    tapes = [pa.sigma, speed_tape] + ([pa.s, pa.ds] if pa.s is not None else [])
    packed = pack_tapes(tapes)
    P = np.zeros(L.PARAMS_SIZE)
    P[[L.MASS, L.IX, L.IY, L.IZ]] = vehicle.mass, vehicle.inertia_x, vehicle.inertia_y, vehicle.inertia_z
    P[[L.KT, L.KR, L.GRAVITY, L.HOVER]] = (vehicle.translational_drag, vehicle.rotational_drag, vehicle.gravity,
                                           vehicle.hover_thrust)
    P[L.K_TRANS:L.K_TRANS + 4] = gains.transversal
    P[L.K_TAN:L.K_TAN + 3] = gains.tangential
    P[L.K_YAW:L.K_YAW + 2] = gains.yaw
    P[L.K_TRANS_FAULT:L.K_TRANS_FAULT + 4] = gains.fault_transversal
    P[L.K_TAN_FAULT:L.K_TAN_FAULT + 3] = gains.fault_tangential
    P[L.YAW_REF] = gains.yaw_reference
    P[[L.MIN_THRUST, L.MIN_COS, L.MIN_TUBE, L.MIN_DET]] = (limits.min_thrust_fraction, limits.min_cos,
                                                          limits.min_tube_margin, limits.min_normalized_det)
    P[[L.CONE_BIAS, L.CONE_SPIN]] = coning.bias, coning.full_spin
    for index, value in pa.scalars.items():
        P[index] = value
    for index, vector in pa.vectors.items():
        P[index:index + len(vector)] = vector
    info = np.zeros(L.INFO_SIZE, dtype=np.int64)
    info[[L.SIGMA_START, L.SIGMA_STOP]] = packed.ranges[0]
    info[L.SIGMA_OUT:L.SIGMA_OUT + 3] = packed.outputs[0]
    info[[L.SPEED_START, L.SPEED_STOP]] = packed.ranges[1]
    info[L.SPEED_OUT] = packed.outputs[1][0]
    if pa.s is not None:
        info[[L.S_START, L.S_STOP]] = packed.ranges[2]
        info[L.S_OUT:L.S_OUT + 2] = packed.outputs[2]
        info[[L.DS_START, L.DS_STOP]] = packed.ranges[3]
        info[L.DS_OUT:L.DS_OUT + 6] = packed.outputs[3]
    info[L.HAS_S] = pa.s is not None
    info[L.CLOSED] = pa.closed
    info[L.TAPE_NODES] = len(packed.value)
    modes = np.zeros((5, L.MODE_SIZE))
    for mode in range(5):
        tm = TorqueMap.build(vehicle, None if mode == 0 else mode)
        width = tm.B.shape[1]
        B = np.zeros((3, 3))
        B[:, :width] = tm.B
        tfi = np.zeros((4, 4))
        tfi[:, : width + 1] = tm.thrusts_from_inputs
        row = modes[mode]
        row[L.M_C:L.M_C + 3] = tm.c
        row[L.M_B:L.M_B + 9] = B.ravel()
        row[L.M_K] = width
        row[L.M_TFI:L.M_TFI + 16] = tfi.ravel()
        if mode:  # as ThreeRotorLaw.mu2_normal
            cols = tm.B / vehicle.inertia[:, None]
            row[L.M_MU2:L.M_MU2 + 3] = -vehicle.inertia[tm.input_indices[0]] * np.cross(cols[:, 0], cols[:, 1])
            row[L.M_CONE:L.M_CONE + 2] = bias_torque_direction(vehicle, mode)
    return LawData(P, info, packed.code, packed.value, modes, pa.arc, pa.guess)


def scratch_rows(law: LawData) -> int:
    return L.W_TAPE + max(int(law.info[L.TAPE_NODES]), 1)


@jit
def new_scratch(law):
    """A thread's scratch array W (see layout.py)."""
    return np.zeros((L.W_TAPE + max(law.info[L.TAPE_NODES], 1), L.SCRATCH_WIDTH))


@kernel
def position_derivatives(law, mode, x, ys, G, omega_dot):
    """y⁽⁰…⁴⁾ (drift snap) into ys (5, 3), G (3, 1 + k) and the drift ω̇ (position_derivatives.py)."""
    P = law.params
    md = law.modes[mode]
    m, kt = P[L.MASS], P[L.KT]
    ix, iy, iz = P[L.IX], P[L.IY], P[L.IZ]
    c1, s1 = math.cos(x[0]), math.sin(x[0])
    c2, s2 = math.cos(x[1]), math.sin(x[1])
    c3, s3 = math.cos(x[2]), math.sin(x[2])
    R00, R01, R02 = c2 * c3, s1 * s2 * c3 - c1 * s3, c1 * s2 * c3 + s1 * s3
    R10, R11, R12 = c2 * s3, s1 * s2 * s3 + c1 * c3, c1 * s2 * s3 - s1 * c3
    R20, R21, R22 = -s2, s1 * c2, c1 * c2
    p, q, r = x[3], x[4], x[5]
    thrust, rate = x[12], x[13]
    kr = P[L.KR]
    omega_dot[0] = ((iy - iz) * q * r - kr * p + thrust * md[L.M_C]) / ix
    omega_dot[1] = ((iz - ix) * p * r - kr * q + thrust * md[L.M_C + 1]) / iy
    omega_dot[2] = ((ix - iy) * p * q - kr * r + thrust * md[L.M_C + 2]) / iz
    # R (ω × e3) with ω × e3 = (q, −p, 0); R (ω × (ω × e3) + ω̇ × e3) with v × e3 = (v2, −v1, 0)
    a0, a1 = q, -p
    rw = (R00 * a0 + R01 * a1, R10 * a0 + R11 * a1, R20 * a0 + R21 * a1)
    b0, b1, b2 = p * r + omega_dot[1], q * r - omega_dot[0], -(p * p + q * q)
    rr = (R00 * b0 + R01 * b1 + R02 * b2, R10 * b0 + R11 * b1 + R12 * b2, R20 * b0 + R21 * b1 + R22 * b2)
    cz = (R02, R12, R22)
    for i in range(3):
        ys[0, i] = x[6 + i]
        ys[1, i] = x[9 + i]
        ys[2, i] = -(kt / m) * ys[1, i] - (thrust / m) * cz[i]
    ys[2, 2] += P[L.GRAVITY]
    for i in range(3):
        ys[3, i] = -(kt / m) * ys[2, i] - (rate * cz[i] + thrust * rw[i]) / m
        ys[4, i] = -(kt / m) * ys[3, i] - (2.0 * rate * rw[i] + thrust * rr[i]) / m
    # G = [−R e3/m, −(τf/m) R S I⁻¹B] with S v = (v2, −v1, 0)
    R0 = (R00, R10, R20)
    R1 = (R01, R11, R21)
    for i in range(3):
        G[i, 0] = -cz[i] / m
    for j in range(int(md[L.M_K])):
        w0, w1 = md[L.M_B + j] / ix, md[L.M_B + 3 + j] / iy
        for i in range(3):
            G[i, 1 + j] = -(thrust / m) * (R0[i] * w1 - R1[i] * w0)


@kernel
def lu_det_solve(A, m, b, lu, out, solve):
    """det A (m × m) by LU with partial pivoting; if ``solve``, also out = A⁻¹ b (as LAPACK getrf/getrs)."""
    for i in range(m):
        out[i] = b[i]
        for j in range(m):
            lu[i, j] = A[i, j]
    det = 1.0
    for k in range(m):
        piv = k
        big = abs(lu[k, k])
        for i in range(k + 1, m):
            if abs(lu[i, k]) > big:
                big = abs(lu[i, k])
                piv = i
        if piv != k:
            det = -det
            for j in range(m):
                lu[k, j], lu[piv, j] = lu[piv, j], lu[k, j]
            out[k], out[piv] = out[piv], out[k]
        det *= lu[k, k]
        if lu[k, k] == 0.0:  # singular: det = 0, no elimination with this column (as getrf)
            continue
        for i in range(k + 1, m):
            f = lu[i, k] / lu[k, k]
            lu[i, k] = f
            for j in range(k + 1, m):
                lu[i, j] -= f * lu[k, j]
            out[i] -= f * out[k]
    if solve:
        for i in range(m - 1, -1, -1):
            acc = out[i]
            for j in range(i + 1, m):
                acc -= lu[i, j] * out[j]
            out[i] = acc / lu[i, i]
    return det


@kernel
def tangential_input(law, eta, gains_at, W):
    """v^η of transverse_feedback.tangential_input: the speed-error chain with its feedforward, with the
    gains at params[gains_at:gains_at + 3] (K_TAN, or K_TAN_FAULT in the three-rotor modes).

    V = (v_d, v_d′, v_d″, v_d‴) at π = η1, from the speed tape on the jet π + h.
    """
    info = law.info
    inp = W[L.W_SPEED_IN]
    for k in range(L.SCRATCH_WIDTH):
        inp[k] = 0.0
    inp[0] = eta[0]
    inp[1] = 1.0
    work = W[L.W_TAPE:]
    eval_tape(law.code, law.value, info[L.SPEED_START], info[L.SPEED_STOP], W[L.W_SPEED_IN:L.W_SPEED_IN + 1],
              np.int64(4), work, W)
    row = work[info[L.SPEED_OUT]]
    V = W[L.W_SPEED]
    for k in range(4):
        V[k] = row[k] * FACTORIALS[k]
    e1 = eta[1] - V[0]
    e2 = eta[2] - V[1] * eta[1]
    e3 = eta[3] - V[2] * eta[1] ** 2 - V[1] * eta[2]
    feedforward = V[3] * eta[1] ** 3 + 3 * V[2] * eta[1] * eta[2] + V[1] * eta[3]
    k = law.params[gains_at:gains_at + 3]
    return feedforward - k[0] * e1 - k[1] * e2 - k[2] * e3


@kernel
def coning_reference(law, md, x, grads, ref, offsets):
    """coning.coning_reference for one state: the chains ρ (3, 5) into ref (15,), row-major."""
    P = law.params
    for j in range(15):
        ref[j] = 0.0
    r = x[5]
    fade = min(1.0, (abs(r) / P[L.CONE_SPIN]) ** 8)
    if fade == 0.0:
        return
    delta = P[L.CONE_BIAS] * fade
    t0, t1 = delta * md[L.M_CONE], delta * md[L.M_CONE + 1]
    kr = P[L.KR]
    a12, a21 = (P[L.IZ] - P[L.IY]) * r, (P[L.IX] - P[L.IZ]) * r
    det = kr * kr - a12 * a21
    if not det > 1e-6 * kr * kr:  # a singular balance (I_z not the largest inertia): no reference
        return
    p_bar = (kr * t0 - a12 * t1) / det
    q_bar = (kr * t1 - a21 * t0) / det
    cx, cy = p_bar / r, q_bar / r
    scale = -x[12] / (P[L.MASS] * (r * r + p_bar * p_bar + q_bar * q_bar))
    c1, s1 = math.cos(x[0]), math.sin(x[0])
    c2, s2 = math.cos(x[1]), math.sin(x[1])
    c3, s3 = math.cos(x[2]), math.sin(x[2])
    e1 = (c2 * c3, c2 * s3, -s2)  # R e1, R e2 (body x, y in the world)
    e2 = (s1 * s2 * c3 - c1 * s3, s1 * s2 * s3 + c1 * c3, s1 * c2)
    for k in range(5):
        for i in range(3):
            offsets[k, i] = scale * (e1[i] * cx + e2[i] * cy)
        cx, cy = -cy, cx
        scale *= r
    for a in range(3):
        for k in range(5):
            ref[5 * a + k] = grads[a, 0] * offsets[k, 0] + grads[a, 1] * offsets[k, 1] + grads[a, 2] * offsets[k, 2]


@kernel
def wrap_angle(a):
    """Angle wrapped into [−π, π) (nominal_law.wrap_angle; numba's float % is numpy.mod)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@kernel
def law_state(law, mode, raw, lam_guess, rec, status_out, W):
    """Linearize and apply the law of ``mode`` at extended state ``raw`` (14,).

    Results go to ``rec`` (RECORD_SIZE,) and ``status_out`` (2,) (layout R_*, ST_*). The feedback is
    finite everywhere: where the status is not OK the torques are held at zero and u_d brakes the
    thrust rate (transverse_feedback.solve_feedback).
    """
    P = law.params
    md = law.modes[mode]
    x = W[L.W_X]
    all_finite = True
    for j in range(14):
        if math.isfinite(raw[j]):
            x[j] = raw[j]
        else:
            x[j] = 0.0
            all_finite = False
    nominal = mode == 0
    m_rows = 4 if nominal else 3
    n_in = 1 + int(md[L.M_K])
    ys, y_c, G = W[L.W_Y:L.W_Y + 5], W[L.W_YC:L.W_YC + 3], W[L.W_G:L.W_G + 3]
    omega_dot = W[L.W_OMEGA_DOT]
    position_derivatives(law, mode, x, ys, G, omega_dot)
    for c in range(3):
        for k in range(5):
            y_c[c, k] = ys[k, c] / FACTORIALS[k]
    s, pi, grads = W[L.W_S:L.W_S + 2], W[L.W_PI], W[L.W_GRADS:L.W_GRADS + 3]
    lam, tube, dist = evaluate(law, y_c, lam_guess, s, pi, grads, W)
    rec[L.R_LAM], rec[L.R_TUBE], rec[L.R_DIST] = lam, tube, dist
    for j in range(2):
        for k in range(4):
            rec[L.R_XI + 4 * j + k] = s[j, k]
    for k in range(4):
        rec[L.R_ETA + k] = pi[k]
    drift = rec[L.R_DRIFT:L.R_DRIFT + 4]
    drift[0], drift[1], drift[2], drift[3] = s[0, 4], s[1, 4], pi[4], 0.0
    D = W[L.W_D:L.W_D + 4]
    for a in range(4):
        for b in range(4):
            D[a, b] = 0.0
    for a in range(3):
        for b in range(n_in):
            D[a, b] = grads[a, 0] * G[0, b] + grads[a, 1] * G[1, b] + grads[a, 2] * G[2, b]
    phi, theta = x[0], x[1]
    p, q, r = x[3], x[4], x[5]
    s1, c1, c2 = math.sin(phi), math.cos(phi), math.cos(theta)
    psi_dot = (q * s1 + r * c1) / c2
    for k in range(2):
        rec[L.R_ZETA + k] = rec[L.R_MU + k] = rec[L.R_MU_DOT + k] = 0.0
    if nominal:  # ψ̈ = L_f²ψ + (row 4 of D)·u
        t2 = math.tan(theta)
        phi_dot = p + (q * s1 + r * c1) * t2
        theta_dot = q * c1 - r * s1
        qd, rd = omega_dot[1], omega_dot[2]
        drift[3] = (qd * s1 + rd * c1) / c2 + phi_dot * (q * c1 - r * s1) / c2 + psi_dot * t2 * theta_dot
        for b in range(3):
            D[3, 1 + b] = (s1 / c2) * (md[L.M_B + 3 + b] / P[L.IY]) + (c1 / c2) * (md[L.M_B + 6 + b] / P[L.IZ])
        rec[L.R_ZETA], rec[L.R_ZETA + 1] = x[2], psi_dot
    else:  # internal dynamics μ = (ψ, n·ω)
        n2 = md[L.M_MU2:L.M_MU2 + 3]
        rec[L.R_MU] = x[2]
        rec[L.R_MU + 1] = p * n2[0] + q * n2[1] + r * n2[2]
        rec[L.R_MU_DOT] = psi_dot
        rec[L.R_MU_DOT + 1] = omega_dot[0] * n2[0] + omega_dot[1] * n2[1] + omega_dot[2] * n2[2]
    for a in range(4):
        for b in range(4):
            rec[L.R_D + 4 * a + b] = D[a, b]

    # Status (transverse_feedback.singularity_status), on the raw state.
    status = 0 if all_finite else NON_FINITE
    if raw[12] < P[L.MIN_THRUST] * P[L.HOVER]:
        status |= LOW_THRUST
    small_cos = abs(math.cos(raw[1])) < P[L.MIN_COS]
    if nominal:
        small_cos = small_cos or abs(math.cos(raw[0])) < P[L.MIN_COS]
    if small_cos:
        status |= ATTITUDE_SINGULAR
    if tube < P[L.MIN_TUBE]:
        status |= OUTSIDE_TUBE
    # Auxiliary inputs v (transversal, tangential, yaw) and the right-hand side v − drift.
    rhs = W[L.W_RHS]
    kt = P[L.K_TRANS:L.K_TRANS + 4] if nominal else P[L.K_TRANS_FAULT:L.K_TRANS_FAULT + 4]
    tangential_gains = L.K_TAN if nominal else L.K_TAN_FAULT
    ref = rec[L.R_REF:L.R_REF + 15]
    if not nominal and P[L.CONE_BIAS] > 0.0:  # the coning orbit as the chains' reference (ThreeRotorLaw.auxiliary)
        coning_reference(law, md, x, grads, ref, W[L.W_CONE_OFFSETS:L.W_CONE_OFFSETS + 5])
        for j in range(2):
            acc = ref[5 * j + 4]
            for k in range(4):
                acc -= (rec[L.R_XI + 4 * j + k] - ref[5 * j + k]) * kt[k]
            rhs[j] = acc
        eta_ref = W[L.W_ETA_REF]
        for k in range(4):
            eta_ref[k] = rec[L.R_ETA + k] - ref[10 + k]
        rhs[2] = ref[14] + tangential_input(law, eta_ref[:4], tangential_gains, W)
    else:
        for j in range(15):
            ref[j] = 0.0
        for j in range(2):
            xi = rec[L.R_XI + 4 * j:L.R_XI + 4 * j + 4]
            rhs[j] = -(xi[0] * kt[0] + xi[1] * kt[1] + xi[2] * kt[2] + xi[3] * kt[3])
        rhs[2] = tangential_input(law, rec[L.R_ETA:L.R_ETA + 4], tangential_gains, W)
    if nominal:
        rhs[3] = -P[L.K_YAW] * wrap_angle(x[2] - P[L.YAW_REF]) - P[L.K_YAW + 1] * psi_dot
    for j in range(m_rows):
        rhs[j] -= drift[j]
    row_norms = 1.0
    for a in range(m_rows):
        acc = 0.0
        for b in range(m_rows):
            acc += D[a, b] * D[a, b]
        row_norms *= math.sqrt(acc)
    u = W[L.W_U]
    det = lu_det_solve(D, m_rows, rhs, W[L.W_LU:L.W_LU + 4], u, status == 0)
    rec[L.R_DET] = det
    ratio = abs(det) / row_norms
    if not math.isfinite(ratio) or ratio < P[L.MIN_DET]:
        status |= DECOUPLING_SINGULAR
    status_out[L.ST_LINEARIZED] = status
    ok = status == 0
    if ok:
        for j in range(m_rows):
            if not math.isfinite(u[j]):
                status |= NON_FINITE
                ok = False
    inputs = rec[L.R_INPUTS:L.R_INPUTS + 4]
    for j in range(4):
        inputs[j] = u[j] if (ok and j < m_rows) else 0.0
    if not ok:
        inputs[0] = -x[13] / 0.2
    status_out[L.ST_STATUS] = status

    # Wrench and rotor thrusts at the current thrust (transverse_feedback.wrench_and_thrusts).
    thrust = x[12]
    rec[L.R_WRENCH] = thrust
    for a in range(3):
        acc = thrust * md[L.M_C + a]
        for b in range(n_in - 1):
            acc += md[L.M_B + 3 * a + b] * inputs[1 + b]
        rec[L.R_WRENCH + 1 + a] = acc
    for a in range(4):
        acc = md[L.M_TFI + 4 * a] * thrust
        for b in range(n_in - 1):
            acc += md[L.M_TFI + 4 * a + 1 + b] * inputs[1 + b]
        rec[L.R_THRUSTS + a] = acc
