"""Compiled nominal and three-rotor laws for one extended state.

:func:`law_state` is ``NominalLaw.control`` (mode 0) or ``ThreeRotorLaw.control`` (mode i = rotor i
failed) for one state: the position derivatives to snap and the input matrix G
(:mod:`~ftquad_control.position_derivatives`), the path outputs (:mod:`.path_kernel`), D, the
internal dynamics, the singularity status, the auxiliary controllers (with the speed-profile
feedforward) and u = D⁻¹(−drift + v) (:mod:`~ftquad_control.transverse_feedback`). The laws of all
five modes are rows of the :class:`LawData` tables, so one kernel serves every mode.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from ftquad_sim.mixing import TorqueMap
from ftquad_sim.vehicle import VehicleParams

from ..gains import Gains
from ..paths import Path
from ..speed_profile import SpeedProfile
from ..transverse_feedback import LawStatus, SingularityLimits
from ._numba import jit
from .path_kernel import PathData, evaluate, new_path_scratch, path_data, speed_tape
from .tape import Tape, eval_tape
from .taylor import FACTORIALS, MAX_COEFFS

__all__ = ["LawData", "LawRecord", "law_data", "new_record", "law_state", "new_law_scratch"]

NON_FINITE = int(LawStatus.NON_FINITE)
LOW_THRUST = int(LawStatus.LOW_THRUST)
ATTITUDE_SINGULAR = int(LawStatus.ATTITUDE_SINGULAR)
OUTSIDE_TUBE = int(LawStatus.OUTSIDE_TUBE)
DECOUPLING_SINGULAR = int(LawStatus.DECOUPLING_SINGULAR)


class LawData(NamedTuple):
    """Everything the laws read, as arrays; mode tables are indexed 0 (nominal) .. 4 (rotor 4 failed)."""

    path: PathData
    speed: Tape  # v_d(arc), variable arc
    mass: float
    inertia: np.ndarray  # (3,)
    translational_drag: float
    rotational_drag: float
    gravity: float
    hover_thrust: float
    c: np.ndarray  # (5, 3) torque per unit thrust
    B: np.ndarray  # (5, 3, 3) torque per unit input, zero-padded columns
    inputs_per_mode: np.ndarray  # (5,) number of torque inputs k (3 nominal, 2 three-rotor)
    thrusts_from_inputs: np.ndarray  # (5, 4, 4) rotor thrusts from (τf, w), zero-padded
    mu2_normal: np.ndarray  # (5, 3) μ2 = n·ω of the three-rotor laws (zero for mode 0)
    k_transversal: np.ndarray  # (4,)
    k_tangential: np.ndarray  # (3,)
    k_yaw: np.ndarray  # (2,)
    yaw_reference: float
    min_thrust_fraction: float
    min_cos: float
    min_tube_margin: float
    min_normalized_det: float


def law_data(vehicle: VehicleParams, path: Path, speed: SpeedProfile, gains: Gains,
             limits: SingularityLimits | None = None) -> LawData:
    """Tables of both laws for every mode (raises TapeError for an unsupported path expression)."""
    limits = limits or SingularityLimits()
    c = np.zeros((5, 3))
    B = np.zeros((5, 3, 3))
    k = np.zeros(5, dtype=np.int64)
    tfi = np.zeros((5, 4, 4))
    mu2 = np.zeros((5, 3))
    for mode in range(5):
        tm = TorqueMap.build(vehicle, None if mode == 0 else mode)
        width = tm.B.shape[1]
        c[mode] = tm.c
        B[mode, :, :width] = tm.B
        k[mode] = width
        tfi[mode, :, : width + 1] = tm.thrusts_from_inputs
        if mode:  # as ThreeRotorLaw.mu2_normal
            cols = tm.B / vehicle.inertia[:, None]
            mu2[mode] = -vehicle.inertia[tm.input_indices[0]] * np.cross(cols[:, 0], cols[:, 1])
    return LawData(
        path=path_data(path),
        speed=speed_tape(speed.expr),
        mass=float(vehicle.mass),
        inertia=np.array(vehicle.inertia, dtype=float),
        translational_drag=float(vehicle.translational_drag),
        rotational_drag=float(vehicle.rotational_drag),
        gravity=float(vehicle.gravity),
        hover_thrust=float(vehicle.hover_thrust),
        c=c,
        B=B,
        inputs_per_mode=k,
        thrusts_from_inputs=tfi,
        mu2_normal=mu2,
        k_transversal=np.array(gains.transversal, dtype=float),
        k_tangential=np.array(gains.tangential, dtype=float),
        k_yaw=np.array(gains.yaw, dtype=float),
        yaw_reference=float(gains.yaw_reference),
        min_thrust_fraction=float(limits.min_thrust_fraction),
        min_cos=float(limits.min_cos),
        min_tube_margin=float(limits.min_tube_margin),
        min_normalized_det=float(limits.min_normalized_det),
    )


class LawRecord(NamedTuple):
    """Per-state results (leading dimension N); nominal-sized, the three-rotor law leaves the
    4th row/column and ``zeta`` unused, the nominal law ``mu``/``mu_dot``."""

    xi: np.ndarray  # (N, 2, 4)
    eta: np.ndarray  # (N, 4)
    zeta: np.ndarray  # (N, 2)
    mu: np.ndarray  # (N, 2)
    mu_dot: np.ndarray  # (N, 2)
    drift: np.ndarray  # (N, 4)
    decoupling: np.ndarray  # (N, 4, 4)
    det: np.ndarray  # (N,)
    lam: np.ndarray  # (N,)
    tube_margin: np.ndarray  # (N,)
    distance: np.ndarray  # (N,)
    status: np.ndarray  # (N,) int64, after the solve (control)
    lin_status: np.ndarray  # (N,) int64, before the solve (linearize)
    inputs: np.ndarray  # (N, 4)
    wrench: np.ndarray  # (N, 4)
    rotor_thrusts: np.ndarray  # (N, 4)


def new_record(n: int) -> LawRecord:
    return LawRecord(
        np.zeros((n, 2, 4)), np.zeros((n, 4)), np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2)),
        np.zeros((n, 4)), np.zeros((n, 4, 4)), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n),
        np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64), np.zeros((n, 4)), np.zeros((n, 4)),
        np.zeros((n, 4)),
    )


class LawScratch(NamedTuple):
    ps: object  # PathScratch
    x: np.ndarray  # (14,) sanitized state
    y: np.ndarray  # (5, 3) position derivatives (drift snap last)
    y_c: np.ndarray  # (3, MAX_COEFFS) their Taylor coefficients
    G: np.ndarray  # (3, 4) input matrix of the snap
    omega_dot: np.ndarray  # (3,) drift body acceleration
    s: np.ndarray  # (2, 5) time derivatives of s
    pi: np.ndarray  # (5,) time derivatives of π
    grads: np.ndarray  # (3, 3)
    D: np.ndarray  # (4, 4)
    rhs: np.ndarray  # (4,)
    lu: np.ndarray  # (4, 4)
    u: np.ndarray  # (4,)
    speed: np.ndarray  # (4,) v_d and 3 derivatives
    speed_work: np.ndarray  # tape rows of the speed profile
    speed_in: np.ndarray  # (1, MAX_COEFFS)


@jit
def new_law_scratch(law):
    n = MAX_COEFFS
    return LawScratch(
        new_path_scratch(law.path.tape_rows),
        np.zeros(14), np.zeros((5, 3)), np.zeros((3, n)), np.zeros((3, 4)), np.zeros(3),
        np.zeros((2, 5)), np.zeros(5), np.zeros((3, 3)), np.zeros((4, 4)), np.zeros(4), np.zeros((4, 4)),
        np.zeros(4), np.zeros(4), np.zeros((max(law.speed.op.shape[0], 1), n)), np.zeros((1, n)),
    )


@jit
def position_derivatives(law, mode, x, ys, G, omega_dot):
    """y⁽⁰…⁴⁾ (drift snap) into ys (5, 3), G (3, 1 + k) and the drift ω̇ (position_derivatives.py)."""
    m, kt = law.mass, law.translational_drag
    ix, iy, iz = law.inertia[0], law.inertia[1], law.inertia[2]
    c1, s1 = math.cos(x[0]), math.sin(x[0])
    c2, s2 = math.cos(x[1]), math.sin(x[1])
    c3, s3 = math.cos(x[2]), math.sin(x[2])
    R00, R01, R02 = c2 * c3, s1 * s2 * c3 - c1 * s3, c1 * s2 * c3 + s1 * s3
    R10, R11, R12 = c2 * s3, s1 * s2 * s3 + c1 * c3, c1 * s2 * s3 - s1 * c3
    R20, R21, R22 = -s2, s1 * c2, c1 * c2
    p, q, r = x[3], x[4], x[5]
    thrust, rate = x[12], x[13]
    kr = law.rotational_drag
    tc = law.c[mode]
    omega_dot[0] = ((iy - iz) * q * r - kr * p + thrust * tc[0]) / ix
    omega_dot[1] = ((iz - ix) * p * r - kr * q + thrust * tc[1]) / iy
    omega_dot[2] = ((ix - iy) * p * q - kr * r + thrust * tc[2]) / iz
    # R (ω × e3) with ω × e3 = (q, −p, 0); R (ω × (ω × e3) + ω̇ × e3) with v × e3 = (v2, −v1, 0)
    a0, a1 = q, -p
    rw0 = R00 * a0 + R01 * a1
    rw1 = R10 * a0 + R11 * a1
    rw2 = R20 * a0 + R21 * a1
    b0, b1, b2 = p * r + omega_dot[1], q * r - omega_dot[0], -(p * p + q * q)
    rr0 = R00 * b0 + R01 * b1 + R02 * b2
    rr1 = R10 * b0 + R11 * b1 + R12 * b2
    rr2 = R20 * b0 + R21 * b1 + R22 * b2
    cz = (R02, R12, R22)
    rw = (rw0, rw1, rw2)
    rr = (rr0, rr1, rr2)
    for i in range(3):
        ys[0, i] = x[6 + i]
        ys[1, i] = x[9 + i]
        ys[2, i] = -(kt / m) * ys[1, i] - (thrust / m) * cz[i]
    ys[2, 2] += law.gravity
    for i in range(3):
        ys[3, i] = -(kt / m) * ys[2, i] - (rate * cz[i] + thrust * rw[i]) / m
        ys[4, i] = -(kt / m) * ys[3, i] - (2.0 * rate * rw[i] + thrust * rr[i]) / m
    # G = [−R e3/m, −(τf/m) R S I⁻¹B] with S v = (v2, −v1, 0)
    B = law.B[mode]
    R0 = (R00, R10, R20)
    R1 = (R01, R11, R21)
    for i in range(3):
        G[i, 0] = -cz[i] / m
    for j in range(law.inputs_per_mode[mode]):
        w0, w1 = B[0, j] / ix, B[1, j] / iy
        for i in range(3):
            G[i, 1 + j] = -(thrust / m) * (R0[i] * w1 - R1[i] * w0)


@jit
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


@jit
def speed_derivatives(law, arc, out, ls):
    """(v_d, v_d′, v_d″, v_d‴) at arc length ``arc`` from the speed tape on the jet arc + h."""
    inp = ls.speed_in[0]
    for k in range(MAX_COEFFS):
        inp[k] = 0.0
    inp[0] = arc
    inp[1] = 1.0
    eval_tape(law.speed, ls.speed_in, 4, ls.speed_work, ls.ps.ts)
    row = ls.speed_work[law.speed.outputs[0]]
    for k in range(4):
        out[k] = row[k] * FACTORIALS[k]


@jit
def tangential_input(law, eta, ls):
    """v^η of transverse_feedback.tangential_input for one state."""
    V = ls.speed
    speed_derivatives(law, eta[0], V, ls)
    e1 = eta[1] - V[0]
    e2 = eta[2] - V[1] * eta[1]
    e3 = eta[3] - V[2] * eta[1] ** 2 - V[1] * eta[2]
    feedforward = V[3] * eta[1] ** 3 + 3 * V[2] * eta[1] * eta[2] + V[1] * eta[3]
    k = law.k_tangential
    return feedforward - k[0] * e1 - k[1] * e2 - k[2] * e3


@jit
def wrap_angle(a):
    """Angle wrapped into [−π, π) (nominal_law.wrap_angle)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@jit
def law_state(law, mode, raw, lam_guess, rec, i, ls):
    """Linearize and apply the law of ``mode`` at extended state ``raw`` (14,); results in rec[i].

    The feedback is finite everywhere: where the status is not OK the torques are held at zero
    and u_d brakes the thrust rate (transverse_feedback.solve_feedback).
    """
    x = ls.x
    all_finite = True
    for j in range(14):
        if math.isfinite(raw[j]):
            x[j] = raw[j]
        else:
            x[j] = 0.0
            all_finite = False
    nominal = mode == 0
    m_rows = 4 if nominal else 3
    n_in = 1 + law.inputs_per_mode[mode]
    ys, G, y_c = ls.y, ls.G, ls.y_c
    position_derivatives(law, mode, x, ys, G, ls.omega_dot)
    for c in range(3):
        for k in range(5):
            y_c[c, k] = ys[k, c] / FACTORIALS[k]
    lam, tube, dist = evaluate(law.path, y_c, lam_guess, ls.s, ls.pi, ls.grads, ls.ps)
    rec.lam[i], rec.tube_margin[i], rec.distance[i] = lam, tube, dist
    for j in range(2):
        for k in range(4):
            rec.xi[i, j, k] = ls.s[j, k]
    for k in range(4):
        rec.eta[i, k] = ls.pi[k]
    drift = rec.drift[i]
    drift[0], drift[1], drift[2], drift[3] = ls.s[0, 4], ls.s[1, 4], ls.pi[4], 0.0
    D = rec.decoupling[i]
    for a in range(4):
        for b in range(4):
            D[a, b] = 0.0
    for a in range(3):
        for b in range(n_in):
            D[a, b] = ls.grads[a, 0] * G[0, b] + ls.grads[a, 1] * G[1, b] + ls.grads[a, 2] * G[2, b]
    phi, theta = x[0], x[1]
    p, q, r = x[3], x[4], x[5]
    s1, c1, c2 = math.sin(phi), math.cos(phi), math.cos(theta)
    psi_dot = (q * s1 + r * c1) / c2
    if nominal:
        t2 = math.tan(theta)
        phi_dot = p + (q * s1 + r * c1) * t2
        theta_dot = q * c1 - r * s1
        qd, rd = ls.omega_dot[1], ls.omega_dot[2]
        drift[3] = (qd * s1 + rd * c1) / c2 + phi_dot * (q * c1 - r * s1) / c2 + psi_dot * t2 * theta_dot
        B = law.B[0]
        for b in range(3):
            D[3, 1 + b] = (s1 / c2) * (B[1, b] / law.inertia[1]) + (c1 / c2) * (B[2, b] / law.inertia[2])
        rec.zeta[i, 0], rec.zeta[i, 1] = x[2], psi_dot
        rec.mu[i, 0] = rec.mu[i, 1] = rec.mu_dot[i, 0] = rec.mu_dot[i, 1] = 0.0
    else:
        n2 = law.mu2_normal[mode]
        rec.mu[i, 0] = x[2]
        rec.mu[i, 1] = p * n2[0] + q * n2[1] + r * n2[2]
        rec.mu_dot[i, 0] = psi_dot
        rec.mu_dot[i, 1] = ls.omega_dot[0] * n2[0] + ls.omega_dot[1] * n2[1] + ls.omega_dot[2] * n2[2]
        rec.zeta[i, 0] = rec.zeta[i, 1] = 0.0

    # Status (transverse_feedback.singularity_status), on the raw state.
    status = 0 if all_finite else NON_FINITE
    if raw[12] < law.min_thrust_fraction * law.hover_thrust:
        status |= LOW_THRUST
    small_cos = abs(math.cos(raw[1])) < law.min_cos
    if nominal:
        small_cos = small_cos or abs(math.cos(raw[0])) < law.min_cos
    if small_cos:
        status |= ATTITUDE_SINGULAR
    if tube < law.min_tube_margin:
        status |= OUTSIDE_TUBE
    # Auxiliary inputs v (transversal, tangential, yaw) and the right-hand side v − drift.
    rhs = ls.rhs
    kt = law.k_transversal
    for j in range(2):
        xi = rec.xi[i, j]
        rhs[j] = -(xi[0] * kt[0] + xi[1] * kt[1] + xi[2] * kt[2] + xi[3] * kt[3])
    rhs[2] = tangential_input(law, rec.eta[i], ls)
    if nominal:
        ky = law.k_yaw
        rhs[3] = -ky[0] * wrap_angle(x[2] - law.yaw_reference) - ky[1] * psi_dot
    for j in range(m_rows):
        rhs[j] -= drift[j]
    row_norms = 1.0
    for a in range(m_rows):
        acc = 0.0
        for b in range(m_rows):
            acc += D[a, b] * D[a, b]
        row_norms *= math.sqrt(acc)
    u = ls.u
    solve = status == 0
    det = lu_det_solve(D, m_rows, rhs, ls.lu, u, solve)
    rec.det[i] = det
    ratio = abs(det) / row_norms
    if not math.isfinite(ratio) or ratio < law.min_normalized_det:
        status |= DECOUPLING_SINGULAR
    rec.lin_status[i] = status
    ok = status == 0
    if ok:
        for j in range(m_rows):
            if not math.isfinite(u[j]):
                status |= NON_FINITE
                ok = False
    inputs = rec.inputs[i]
    for j in range(4):
        inputs[j] = u[j] if (ok and j < m_rows) else 0.0
    if not ok:
        inputs[0] = -x[13] / 0.2
    rec.status[i] = status

    # Wrench and rotor thrusts at the current thrust (transverse_feedback.wrench_and_thrusts).
    thrust = x[12]
    tc, B, tfi = law.c[mode], law.B[mode], law.thrusts_from_inputs[mode]
    rec.wrench[i, 0] = thrust
    for a in range(3):
        acc = thrust * tc[a]
        for b in range(n_in - 1):
            acc += B[a, b] * inputs[1 + b]
        rec.wrench[i, 1 + a] = acc
    for a in range(4):
        acc = tfi[a, 0] * thrust
        for b in range(n_in - 1):
            acc += tfi[a, 1 + b] * inputs[1 + b]
        rec.rotor_thrusts[i, a] = acc
