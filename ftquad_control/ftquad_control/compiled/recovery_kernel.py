"""Compiled twin of the recovery controller (laws/recovery_mpc): its prediction model and its re-plan.

Φ is ftquad's compiled plant step (``ftquad_sim.compiled_plant.plant_step``: RK4 of eq. (1) with the rotor
lag and health) repeated over the interval, with the rotor limits lifted (the plant constants' thrust range
set to ±inf by the caller): the model, not the clip. Its derivatives are those of the same RK4 steps,
propagated stage by stage through the sparse Jacobian of eq. (1) (:func:`_sensitivity_stage`), as
``interval_map(..., sensitivities=True)`` does densely. :func:`replan_compiled` is one whole re-plan.
"""

from __future__ import annotations

import math

import numpy as np
from ftquad_sim.compiled_plant import (
    PC_GRAVITY,
    PC_INERTIA_X,
    PC_INERTIA_Y,
    PC_INERTIA_Z,
    PC_MASS,
    PC_MIXER,
    PC_ROTATIONAL_DRAG,
    PC_TIME_CONSTANT,
    PC_TRANSLATIONAL_DRAG,
    new_plant_scratch,
    plant_step,
)

from . import layout as L
from ._numba import jit, kernel
from .metrics_kernel import desired_speed
from .path_kernel import arc_length, project, sigma_coefficients

__all__ = ["interval_map_batch", "rollout_batch", "replan_compiled", "box_qp_compiled", "recovery_constants",
           "RC_SIZE"]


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


# --- one real-time iteration (laws/recovery_mpc.RecoveryMPC.replan), compiled ---------------------------

#: Recovery constants rc (RC_SIZE,): the interval (s) and its plant steps, the raw weights, the Huber scale
#: (m) and the trust region (N).
RC_INTERVAL, RC_STEPS, RC_WD, RC_WV, RC_WW, RC_WT, RC_SLEW, RC_SCALE, RC_LIMIT = range(9)
RC_SIZE = 9
STATE = 16
DIRECTIONS = STATE + 4  # the sensitivities' columns: ∂/∂z0 (16), then ∂/∂u (4)
RESIDUALS = 9  # per stage: distance (3), velocity (3), roll and pitch rate (2), tilt (1)


def recovery_constants(vehicle, rotors, settings) -> tuple[np.ndarray, np.ndarray]:
    """The re-plan's model, the controller's plant constants with the rotor limits lifted (the derivatives
    at a bound are the model's, not the clip's), and its constants rc (RC_SIZE,) from ``settings`` (a
    RecoverySettings)."""
    from ftquad_sim.compiled_plant import PC_THRUST_MAX, PC_THRUST_MIN, plant_constants

    model = plant_constants(vehicle, rotors)
    model[PC_THRUST_MIN], model[PC_THRUST_MAX] = -math.inf, math.inf
    rc = np.zeros(RC_SIZE)
    rc[[RC_INTERVAL, RC_STEPS, RC_WD, RC_WV, RC_WW, RC_WT, RC_SLEW, RC_SCALE, RC_LIMIT]] = (
        settings.interval, max(1, int(math.ceil(settings.interval / settings.substep - 1e-9))),
        settings.distance_weight, settings.velocity_weight, settings.rate_weight, settings.tilt_weight,
        settings.slew_weight, settings.distance_scale, settings.step_limit)
    return model, rc


@kernel
def _advance(pc, health, z, u, interval, steps, out, x, f, saturated, ws):
    """out (16,) = Φ(z, u): the extended state z (16,) after ``interval`` s of u (4,), N."""
    for j in range(12):
        x[j] = z[j]
    for j in range(4):
        f[j] = z[12 + j]
    _interval(pc, health, x, f, u, interval / steps, steps, saturated, ws)
    for j in range(12):
        out[j] = x[j]
    for j in range(4):
        out[12 + j] = f[j]


@kernel
def _sensitivity_stage(pc, health, z, tangent, out_k, out_t):
    """One RK4 stage of the model and of its variational equation at the stage point z (16,) with the
    stage's tangent T = ∂z/∂(z0, u) (16, 20): out_k = ż (16,), out_t = J_z T + J_u [0 I] (16, 20), with the
    sparse Jacobian of eq. (1), the mixer and the lag written out (laws/recovery_mpc.extended_jacobian).
    Without lag (τ_m = 0) the caller keeps the thrust rows of z and T at the command and its identity."""
    ix, iy, iz, kr = pc[PC_INERTIA_X], pc[PC_INERTIA_Y], pc[PC_INERTIA_Z], pc[PC_ROTATIONAL_DRAG]
    m, tau = pc[PC_MASS], pc[PC_TIME_CONSTANT]
    drag = pc[PC_TRANSLATIONAL_DRAG] / m
    phi, theta, psi, p, q, r = z[0], z[1], z[2], z[3], z[4], z[5]
    c1, s1 = math.cos(phi), math.sin(phi)
    c2, s2 = math.cos(theta), math.sin(theta)
    c3, s3 = math.cos(psi), math.sin(psi)
    a, b = q * s1 + r * c1, q * c1 - r * s1
    t2, sec = s2 / c2, 1.0 / c2
    w0 = w1 = w2 = w3 = 0.0
    for i in range(4):
        fi = z[12 + i] * health[i]
        w0 += fi * pc[PC_MIXER + i]
        w1 += fi * pc[PC_MIXER + 4 + i]
        w2 += fi * pc[PC_MIXER + 8 + i]
        w3 += fi * pc[PC_MIXER + 12 + i]
    d0, d1, d2 = c1 * s2 * c3 + s1 * s3, c1 * s2 * s3 - s1 * c3, c1 * c2  # R e3
    out_k[0] = p + a * t2
    out_k[1] = b
    out_k[2] = a * sec
    out_k[3] = ((iy - iz) * q * r - kr * p + w1) / ix
    out_k[4] = ((iz - ix) * p * r - kr * q + w2) / iy
    out_k[5] = ((ix - iy) * p * q - kr * r + w3) / iz
    for j in range(3):
        out_k[6 + j] = z[9 + j]
    out_k[9] = -drag * z[9] - (w0 / m) * d0
    out_k[10] = -drag * z[10] - (w0 / m) * d1
    out_k[11] = -drag * z[11] - (w0 / m) * d2 + pc[PC_GRAVITY]
    e00, e01, e02 = -s1 * s2 * c3 + c1 * s3, c1 * c2 * c3, -c1 * s2 * s3 + s1 * c3  # ∂(R e3)/∂(φ, θ, ψ)
    e10, e11, e12 = -s1 * s2 * s3 - c1 * c3, c1 * c2 * s3, c1 * s2 * c3 + s1 * s3
    e20, e21 = -s1 * c2, -c1 * s2
    g = w0 / m
    for c in range(DIRECTIONS):
        dw0 = dw1 = dw2 = dw3 = 0.0
        for i in range(4):
            dfi = tangent[12 + i, c] * health[i]
            dw0 += dfi * pc[PC_MIXER + i]
            dw1 += dfi * pc[PC_MIXER + 4 + i]
            dw2 += dfi * pc[PC_MIXER + 8 + i]
            dw3 += dfi * pc[PC_MIXER + 12 + i]
        t0, t1, tp, tq, tr = tangent[0, c], tangent[1, c], tangent[3, c], tangent[4, c], tangent[5, c]
        out_t[0, c] = b * t2 * t0 + a * sec * sec * t1 + tp + s1 * t2 * tq + c1 * t2 * tr
        out_t[1, c] = -a * t0 + c1 * tq - s1 * tr
        out_t[2, c] = b * sec * t0 + a * t2 * sec * t1 + s1 * sec * tq + c1 * sec * tr
        out_t[3, c] = (-kr * tp + (iy - iz) * (r * tq + q * tr) + dw1) / ix
        out_t[4, c] = ((iz - ix) * (r * tp + p * tr) - kr * tq + dw2) / iy
        out_t[5, c] = ((ix - iy) * (q * tp + p * tq) - kr * tr + dw3) / iz
        for j in range(3):
            out_t[6 + j, c] = tangent[9 + j, c]
        t2c = tangent[2, c]
        out_t[9, c] = -drag * tangent[9, c] - g * (e00 * t0 + e01 * t1 + e02 * t2c) - dw0 * d0 / m
        out_t[10, c] = -drag * tangent[10, c] - g * (e10 * t0 + e11 * t1 + e12 * t2c) - dw0 * d1 / m
        out_t[11, c] = -drag * tangent[11, c] - g * (e20 * t0 + e21 * t1) - dw0 * d2 / m
        for i in range(4):
            if tau > 0.0:
                out_t[12 + i, c] = ((1.0 if c == STATE + i else 0.0) - tangent[12 + i, c]) / tau
            else:
                out_t[12 + i, c] = 0.0
    for i in range(4):
        out_k[12 + i] = 0.0  # the thrusts' ż is the plant step's business (Φ itself comes from _advance)


@kernel
def _sensitivity(pc, health, z0, u, interval, steps, a_out, b_out, work):
    """a_out (16, 16) = ∂Φ/∂z and b_out (16, 4) = ∂Φ/∂u at (z0, u): the derivatives of ``steps`` RK4 steps
    of interval/steps s (the model's own steps; Φ itself is :func:`_advance`'s). ``work`` (≥ 11 + 5·16
    rows, 20 columns) is scratch."""
    dt = interval / steps
    tau = pc[PC_TIME_CONSTANT]
    z, zs = work[0], work[1]  # the state (first 16 columns) and a stage point
    ks = work[2:6]  # the four stages' ż (16 columns)
    t = work[6:6 + STATE]  # the tangent ∂z/∂(z0, u)
    ts = work[6 + STATE:6 + 2 * STATE]  # a stage's tangent
    kt = work[6 + 2 * STATE:6 + 6 * STATE].reshape((4, STATE, DIRECTIONS))
    for j in range(STATE):
        z[j] = z0[j]
        for c in range(DIRECTIONS):
            t[j, c] = 1.0 if c == j else 0.0
    for _ in range(steps):
        if tau <= 0.0:  # the plant step sets the thrusts to the command before its stages
            for i in range(4):
                z[12 + i] = u[i]
                for c in range(DIRECTIONS):
                    t[12 + i, c] = 1.0 if c == STATE + i else 0.0
        for stage in range(4):
            h = 0.0 if stage == 0 else (dt if stage == 3 else 0.5 * dt)
            for j in range(STATE):
                zs[j] = z[j] + h * ks[stage - 1, j] if stage > 0 else z[j]
                for c in range(DIRECTIONS):
                    ts[j, c] = t[j, c] + h * kt[stage - 1, j, c] if stage > 0 else t[j, c]
            _sensitivity_stage(pc, health, zs, ts, ks[stage], kt[stage])
            if tau > 0.0:
                for i in range(4):
                    ks[stage, 12 + i] = (u[i] - zs[12 + i]) / tau
        for j in range(STATE):
            z[j] += (dt / 6.0) * (ks[0, j] + 2.0 * ks[1, j] + 2.0 * ks[2, j] + ks[3, j])
            for c in range(DIRECTIONS):
                t[j, c] += (dt / 6.0) * (kt[0, j, c] + 2.0 * kt[1, j, c] + 2.0 * kt[2, j, c] + kt[3, j, c])
    if tau <= 0.0:
        for i in range(4):
            for c in range(DIRECTIONS):
                t[12 + i, c] = 1.0 if c == STATE + i else 0.0
    for j in range(STATE):
        for c in range(STATE):
            a_out[j, c] = t[j, c]
        for c in range(4):
            b_out[j, c] = t[j, STATE + c]


@kernel
def _rollout(pc, health, z0, plan, interval, steps, out, x, f, saturated, ws):
    """out (n + 1, 16): the prediction from z0 (16,) under plan (n, 4)."""
    for j in range(STATE):
        out[0, j] = z0[j]
    for k in range(plan.shape[0]):
        _advance(pc, health, out[k], plan[k], interval, steps, out[k + 1], x, f, saturated, ws)


@kernel
def _stage(law, rc, node, lam_guess, res, jac, with_jacobian, W):
    """The stage residuals res (9,) at the extended state node (16,) and, ``with_jacobian``, their Jacobian
    jac (9, 16) with respect to it (RecoveryMPC._residuals for one node); returns the closest point λ*."""
    h = rc[RC_INTERVAL]
    wd, wv = math.sqrt(h * rc[RC_WD]), math.sqrt(h * rc[RC_WV])
    ww, wt = math.sqrt(h * rc[RC_WW]), math.sqrt(h * rc[RC_WT])
    y = W[L.W_RECOVERY_POINT]
    for j in range(3):
        y[j] = node[6 + j]
    lam = project(law, y[:3], lam_guess, W)
    sigma_coefficients(law, lam, np.int64(2), W)
    sig = W[L.W_RECOVERY_FRAME]  # σ(λ*) in columns 0..2, the unit tangent in 3..5
    norm = 0.0
    for j in range(3):
        row = W[L.W_TAPE + law.info[L.SIGMA_OUT + j]]
        sig[j] = row[0]
        sig[3 + j] = row[1]
        norm += row[1] * row[1]
    norm = math.sqrt(norm)
    for j in range(3):
        sig[3 + j] /= norm
    v_ref = desired_speed(law, arc_length(law, lam, W), W)
    distance = 0.0
    for j in range(3):
        distance += (node[6 + j] - sig[j]) ** 2
    distance = math.sqrt(distance)
    huber = math.sqrt(min(1.0, rc[RC_SCALE] / max(distance, 1e-300)))
    for j in range(3):
        res[j] = wd * huber * (node[6 + j] - sig[j])
        res[3 + j] = wv * (node[9 + j] - v_ref * sig[3 + j])
    res[6] = ww * node[3]
    res[7] = ww * node[4]
    res[8] = wt * (1.0 - math.cos(node[0]) * math.cos(node[1]))
    if with_jacobian:
        for a in range(RESIDUALS):
            for b in range(STATE):
                jac[a, b] = 0.0
        for a in range(3):
            for b in range(3):
                # d|p − σ(λ*(p))|²/2 / dp = p − σ(λ*): the normal projector is the distance residual's Jacobian
                jac[a, 6 + b] = wd * huber * ((1.0 if a == b else 0.0) - sig[3 + a] * sig[3 + b])
            jac[3 + a, 9 + a] = wv
        jac[6, 3] = ww
        jac[7, 4] = ww
        jac[8, 0] = wt * math.sin(node[0]) * math.cos(node[1])
        jac[8, 1] = wt * math.cos(node[0]) * math.sin(node[1])
    return lam


@jit
def _objective(law, rc, live, nodes, plan, lam, previous, W):
    """RecoveryMPC.cost of one prediction nodes (n + 1, 16) under its plan (n, 4)."""
    res = np.empty(RESIDUALS)
    unused = np.empty((RESIDUALS, STATE))
    total = 0.0
    for k in range(1, nodes.shape[0]):
        _stage(law, rc, nodes[k], lam[k], res, unused, False, W)
        for a in range(RESIDUALS):
            total += res[a] * res[a]
    if rc[RC_SLEW] > 0.0:
        slew = 0.0
        for k in range(plan.shape[0]):
            for j in live:
                before = previous[j] if k == 0 else plan[k - 1, j]
                slew += (plan[k, j] - before) ** 2
        total += rc[RC_SLEW] * slew
    return total


@jit
def box_qp_compiled(hessian, gradient, lower, upper, iterations, tolerance):
    """laws/recovery_mpc.box_qp: argmin ½ dᵀ H d + gᵀ d on lower ≤ d ≤ upper, by projected Newton."""
    size = gradient.shape[0]
    d = np.minimum(np.maximum(np.zeros(size), lower), upper)
    free = np.empty(size, dtype=np.bool_)
    step = np.empty(size)
    trial = np.empty(size)
    for _ in range(iterations):
        g = hessian @ d + gradient
        count = 0
        for a in range(size):
            span = max(upper[a] - lower[a], 1.0)
            held = (d[a] <= lower[a] + 1e-12 * span and g[a] > 0.0) or (d[a] >= upper[a] - 1e-12 * span and g[a] < 0.0)
            free[a] = not held
            count += free[a]
            step[a] = 0.0
        if count > 0:
            index = np.flatnonzero(free)
            h_ff = np.empty((count, count))
            g_f = np.empty(count)
            for a in range(count):
                g_f[a] = g[index[a]]
                for b in range(count):
                    h_ff[a, b] = hessian[index[a], index[b]]
            try:
                solution = np.linalg.solve(h_ff, g_f)
            except Exception:  # singular to machine precision (box_qp: LinAlgError): no step, the caller holds
                return np.full(size, math.nan)
            for a in range(count):
                step[index[a]] = -solution[a]
        c0 = 0.5 * (d @ (hessian @ d)) + gradient @ d
        alpha = 1.0
        while True:
            for a in range(size):
                trial[a] = min(max(d[a] + alpha * step[a], lower[a]), upper[a])
            cost = 0.5 * (trial @ (hessian @ trial)) + gradient @ trial
            if cost <= c0 + 1e-4 * (g @ (trial - d)) or alpha < 1e-10:
                break
            alpha *= 0.5
        moved = 0.0
        largest = 0.0
        for a in range(size):
            moved = max(moved, abs(trial[a] - d[a]))
            largest = max(largest, abs(trial[a]))
            d[a] = trial[a]
        if moved <= tolerance * (1.0 + largest):
            break
    return d


@jit
def replan_compiled(pc, health, law, rc, live, lower, upper, z0, plan, nodes, lam, previous, W):
    """One real-time iteration from the extended state z0 (16,) (RecoveryMPC.replan); returns the commands
    (4,), N, to hold over the next interval.

    The vehicle's recovery state is updated in place as the reference updates its attributes: plan (n, 4),
    N; nodes (n + 1, 16), the multiple-shooting nodes (any non-finite entry: none, start from a rollout);
    lam (n + 1,), the nodes' projection warm starts; previous (4,), the last command, N. ``pc`` is the
    model's plant constants (limits lifted), ``live`` the live rotors' indices, lower/upper (4,) the
    command bounds, N.
    """
    n = plan.shape[0]
    m = live.shape[0]
    nm = n * m
    interval = rc[RC_INTERVAL]
    steps = np.int64(rc[RC_STEPS])
    ws = new_plant_scratch()
    saturated = np.zeros(4, dtype=np.int64)
    x = np.empty(12)
    f = np.empty(4)
    if not np.all(np.isfinite(nodes)):
        _rollout(pc, health, z0, plan, interval, steps, nodes, x, f, saturated, ws)
    work = nodes.copy()
    work[0] = z0
    # Linearize: Φ and its exact derivatives at every node (RecoveryMPC.linearize).
    base = np.empty((n, STATE))
    a_mat = np.empty((n, STATE, STATE))
    b_mat = np.empty((n, STATE, 4))
    scratch = np.empty((6 + 6 * STATE, DIRECTIONS))
    finite = True
    for k in range(n):
        _advance(pc, health, work[k], plan[k], interval, steps, base[k], x, f, saturated, ws)
        _sensitivity(pc, health, work[k], plan[k], interval, steps, a_mat[k], b_mat[k], scratch)
        for i in range(STATE):
            finite = finite and math.isfinite(base[k, i])
            for c in range(STATE):
                finite = finite and math.isfinite(a_mat[k, i, c])
            for c in range(4):
                finite = finite and math.isfinite(b_mat[k, i, c])
    if not finite:
        return _hold(plan, nodes, previous)
    # Condense (RecoveryMPC.condense): z_k ≈ z̄_k + S_k δU + s_k.
    sens = np.zeros((n + 1, STATE, nm))
    affine = np.zeros((n + 1, STATE))
    for k in range(n):
        affine[k + 1] = a_mat[k] @ affine[k]
        for i in range(STATE):
            affine[k + 1, i] += base[k, i] - work[k + 1, i]
        if k > 0:
            sens[k + 1, :, :k * m] = a_mat[k] @ np.ascontiguousarray(sens[k, :, :k * m])
        for i in range(STATE):
            for c in range(m):
                sens[k + 1, i, k * m + c] += b_mat[k, i, live[c]]
    # The Gauss-Newton QP of the stage residuals (and the slew), H = Σ GᵀG, g = Σ Gᵀ r.
    res = np.empty(RESIDUALS)
    jac = np.empty((RESIDUALS, STATE))
    hessian = np.zeros((nm, nm))
    gradient = np.zeros(nm)
    for k in range(1, n + 1):
        lam[k] = _stage(law, rc, work[k], lam[k], res, jac, True, W)
        r_k = res + jac @ affine[k]
        cols = k * m
        g_k = jac @ np.ascontiguousarray(sens[k, :, :cols])
        hessian[:cols, :cols] += g_k.T @ g_k
        gradient[:cols] += g_k.T @ r_k
    current = np.empty(nm)
    lo = np.empty(nm)
    hi = np.empty(nm)
    for k in range(n):
        for c in range(m):
            current[k * m + c] = plan[k, live[c]]
            lo[k * m + c] = lower[live[c]]
            hi[k * m + c] = upper[live[c]]
    if rc[RC_SLEW] > 0.0:
        ws2 = rc[RC_SLEW]  # (√w_s)²: D is √w_s times the first difference of the live commands
        slew = np.empty(nm)
        for a in range(nm):
            slew[a] = math.sqrt(ws2) * (current[a] - (previous[live[a % m]] if a < m else current[a - m]))
        for a in range(nm):
            hessian[a, a] += ws2
            gradient[a] += math.sqrt(ws2) * slew[a]
            if a + m < nm:
                hessian[a, a] += ws2
                hessian[a, a + m] -= ws2
                hessian[a + m, a] -= ws2
                gradient[a] -= math.sqrt(ws2) * slew[a + m]
    for a in range(nm):
        hessian[a, a] += 1e-9
    if not (np.all(np.isfinite(hessian)) and np.all(np.isfinite(gradient))):
        return _hold(plan, nodes, previous)  # e.g. body rates far beyond any flight: no QP to solve
    limit = rc[RC_LIMIT]
    step_lo = np.maximum(lo - current, -limit)
    step_hi = np.minimum(hi - current, limit)
    delta = box_qp_compiled(hessian, gradient, step_lo, step_hi, 100, 1e-10)
    if not np.all(np.isfinite(delta)):
        return _hold(plan, nodes, previous)
    # A line search on the nonlinear prediction from z0: the step, or a fraction of it, or none.
    fractions = np.array([1.0, 0.5, 0.25, 0.0])
    best_cost = math.inf
    candidate = np.empty((n, 4))
    prediction = np.empty((n + 1, STATE))
    chosen = plan.copy()
    chosen_nodes = np.empty((n + 1, STATE))
    for c in range(fractions.shape[0]):
        candidate[:] = plan
        for k in range(n):
            for j in range(m):
                a = k * m + j
                candidate[k, live[j]] = min(max(current[a] + fractions[c] * delta[a], lo[a]), hi[a])
        _rollout(pc, health, z0, candidate, interval, steps, prediction, x, f, saturated, ws)
        cost = _objective(law, rc, live, prediction, candidate, lam, previous, W)
        if not math.isfinite(cost):
            cost = math.inf
        if cost < best_cost or c == 0:  # np.argmin: the first of equals
            best_cost = cost
            chosen[:] = candidate
            chosen_nodes[:] = prediction
    command = chosen[0].copy()
    # Shift by one interval: the plan's last command held once more, the prediction extended by it.
    for k in range(n):
        nodes[k] = chosen_nodes[k + 1]
    _advance(pc, health, chosen_nodes[n], chosen[n - 1], interval, steps, nodes[n], x, f, saturated, ws)
    for k in range(n - 1):
        plan[k] = chosen[k + 1]
    plan[n - 1] = chosen[n - 1]
    for k in range(n):
        lam[k] = lam[k + 1]
    previous[:] = command
    return command


@jit
def _hold(plan, nodes, previous):
    """The previous command again, the plan restarted from it and no nodes (RecoveryMPC._hold)."""
    for k in range(plan.shape[0]):
        plan[k] = previous
    nodes[0, 0] = math.nan
    return previous.copy()
