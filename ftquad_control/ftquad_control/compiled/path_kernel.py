"""Compiled :meth:`ftquad_control.geometry.paths.Path.evaluate` for one state.

Same steps and formulas as the reference: Newton projection with warm start (global grid search
when the guess is NaN), the derivative table σ⁽ʲ⁾(λ*) for j ≤ 5, the Taylor coefficients of λ*(y(t))
from the closest-point condition order by order, s(y(t)) and π(y(t)) to 4th order, and the rows ds1,
ds2, dπ. σ, s and the speed profile are tapes (:mod:`.tape`), so one compiled kernel serves every
path, built-in or user expression, with s given or derived from σ.

``law`` is a :class:`~ftquad_control.compiled.law_kernel.LawData`; ``W`` the thread's scratch.
"""

from __future__ import annotations

import math

import numpy as np
import sympy

from ftquad_control.geometry.paths import LAMBDA, MAX_ORDER, POSITION, Path

from . import layout as L
from . import taylor
from ._numba import kernel
from .tape import Tape, build_tape, eval_tape
from .taylor import FACTORIALS

__all__ = ["PathArrays", "path_arrays", "evaluate"]

TABLE_LEN = MAX_ORDER + 2  # σ⁽⁰…⁵⁾


class PathArrays:
    """The parts of LawData that describe a path (built once per path, in Python)."""

    def __init__(self, path: Path):
        self.sigma = build_tape(path.sigma_expr, [LAMBDA])
        self.s: Tape | None = None
        self.ds: Tape | None = None  # the symbolic gradient of s, as the reference's Path._ds
        if path.s_expr is not None:
            ys = [sympy.Symbol(name, real=True) for name in POSITION]
            self.s = build_tape(path.s_expr, POSITION)
            self.ds = build_tape([sympy.diff(e, v) for e in path.s_expr for v in ys], POSITION)
        lo, hi = path.lambda_range
        # The reference's global-search grid (Path._global_guess), sampled once.
        n = 512 if path.closed else int(min(20001, max(512, 64 * (hi - lo))))
        grid = np.linspace(lo, hi, n, endpoint=not path.closed)
        self.guess = np.ascontiguousarray(np.column_stack([grid, path.sample(grid)]), dtype=float)
        unit = path.unit_scale is not None
        if unit:
            self.arc = np.zeros((2, 1))
        else:  # the reference's arc-length table, so A(λ) agrees to rounding
            self.arc = np.ascontiguousarray(np.stack([path._table_lam, path._table_arc]), dtype=float)
        self.closed = path.closed
        self.scalars = {
            L.PERIOD: float(path.period) if path.closed else math.nan,
            L.LAM_LO: float(lo),
            L.LAM_HI: float(hi),
            L.UNIT_SCALE: float(path.unit_scale) if unit else math.nan,
            L.ARC_OFFSET: 0.0 if unit else float(path._arc_offset),
        }
        axis = np.asarray(getattr(path, "_axis", (0.0, 0.0, 1.0)), dtype=float)
        self.vectors = {L.AXIS: axis, L.GL_NODES: np.asarray(Path._GL_NODES),
                        L.GL_WEIGHTS: np.asarray(Path._GL_WEIGHTS)}


def path_arrays(path: Path) -> PathArrays:
    """Arrays of a path (raises TapeError for an expression node the tapes do not support)."""
    return PathArrays(path)


# --- σ and the derivative table ------------------------------------------------------------------


@kernel
def sigma_coefficients(law, lam, n, W):
    """Run the σ tape on the jet λ + h (n coefficients); σ_i's coefficients end in the output rows."""
    inp = W[L.W_INPUTS]
    for k in range(taylor.MAX_COEFFS):
        inp[k] = 0.0
    inp[0] = lam
    inp[1] = 1.0
    info = law.info
    eval_tape(law.code, law.value, info[L.SIGMA_START], info[L.SIGMA_STOP], W[L.W_INPUTS:L.W_INPUTS + 3], n,
              W[L.W_TAPE:], W)


@kernel
def derivative_table(law, lam, W):
    """σ⁽ʲ⁾(λ) for j = 0..5 into the table rows (row i = coordinate, column j)."""
    sigma_coefficients(law, lam, np.int64(TABLE_LEN), W)
    table = W[L.W_TABLE:L.W_TABLE + 3]
    for i in range(3):
        row = W[L.W_TAPE + law.info[L.SIGMA_OUT + i]]
        for j in range(TABLE_LEN):
            table[i, j] = row[j] * FACTORIALS[j]


@kernel
def _newton_terms(law, y, lam, W):
    """F = σ′·(y − σ), |σ′|² and ∂F/∂λ = σ″·(y − σ) − |σ′|² at λ."""
    sigma_coefficients(law, lam, np.int64(3), W)
    F = 0.0
    speed_sq = 0.0
    dF = 0.0
    for i in range(3):
        row = W[L.W_TAPE + law.info[L.SIGMA_OUT + i]]
        diff = y[i] - row[0]
        d1 = row[1]
        d2 = 2.0 * row[2]
        F += d1 * diff
        speed_sq += d1 * d1
        dF += d2 * diff
    return F, speed_sq, dF - speed_sq


@kernel
def global_guess(law, y):
    """The grid point nearest to y (first of equals), as Path._global_guess."""
    best = 0
    best_d = math.inf
    g = law.guess
    for j in range(g.shape[0]):
        d = (g[j, 1] - y[0]) ** 2 + (g[j, 2] - y[1]) ** 2 + (g[j, 3] - y[2]) ** 2
        if d < best_d:
            best_d = d
            best = j
    return g[best, 0]


@kernel
def project(law, y, lam_guess, W):
    """λ*(y) by Newton on the closest-point condition (Path.project for one state)."""
    P = law.params
    closed = law.info[L.CLOSED] != 0
    lam = lam_guess if math.isfinite(lam_guess) else global_guess(law, y)
    for _ in range(30):
        F, speed_sq, dF = _newton_terms(law, y, lam, W)
        # Away from the tube dF may be ≥ 0: fall back to a gradient step so λ still descends.
        if not dF < -1e-9:
            dF = -max(speed_sq, 1e-9)
        step = -F / dF
        lam = lam + step
        if not closed:
            lam = min(max(lam, P[L.LAM_LO]), P[L.LAM_HI])
        if abs(step) < 1e-13 * (1.0 + abs(lam)):
            break
    if closed:
        lam = lam % P[L.PERIOD]  # numpy.mod semantics (numba's float % follows Python)
    return lam


# --- jets along λ*(y(t)) ------------------------------------------------------------------------


@kernel
def compose_table(table, lam_c, shift, order, out, W):
    """Jets of σ^(shift)(λ(t)), out (3, ≥ order+1), from the table (Path._compose_table).

    g(λ0 + δ) = Σ_j g⁽ʲ⁾(λ0)/j! δʲ, and δʲ has no terms below tʲ, so j ≤ order suffices.
    """
    n = order + 1
    delta, pw, nxt = W[L.W_CDELTA], W[L.W_CPOWER], W[L.W_CNXT]
    for k in range(n):
        delta[k] = lam_c[k]
        pw[k] = lam_c[k]
    delta[0] = 0.0
    pw[0] = 0.0
    for i in range(3):
        for k in range(n):
            out[i, k] = 0.0
        out[i, 0] = table[i, shift]
    for j in range(1, n):
        for i in range(3):
            g = table[i, shift + j] / FACTORIALS[j]
            for k in range(n):
                out[i, k] += g * pw[k]
        if j < order:
            taylor.mul(pw, delta, nxt, n)
            for k in range(n):
                pw[k] = nxt[k]


@kernel
def compose_table_pair(table, lam_c, order, sig, dsig, W):
    """compose_table for σ (shift 0) and σ′ (shift 1) together: one set of powers of δ."""
    n = order + 1
    delta, pw, nxt = W[L.W_CDELTA], W[L.W_CPOWER], W[L.W_CNXT]
    for k in range(n):
        delta[k] = lam_c[k]
        pw[k] = lam_c[k]
    delta[0] = 0.0
    pw[0] = 0.0
    for i in range(3):
        for k in range(n):
            sig[i, k] = 0.0
            dsig[i, k] = 0.0
        sig[i, 0] = table[i, 0]
        dsig[i, 0] = table[i, 1]
    for j in range(1, n):
        for i in range(3):
            g0 = table[i, j] / FACTORIALS[j]
            g1 = table[i, 1 + j] / FACTORIALS[j]
            for k in range(j, n):  # δʲ has no terms below tʲ
                sig[i, k] += g0 * pw[k]
                dsig[i, k] += g1 * pw[k]
        if j < order:
            taylor.mul(pw, delta, nxt, n)
            for k in range(n):
                pw[k] = nxt[k]


@kernel
def closest_point_coefficients(y_c, lam0, dF, order, lam_c, W):
    """Taylor coefficients of λ*(y(t)) solving ⟨σ′(λ), y − σ(λ)⟩ = 0 order by order.

    The k-th coefficient of F(λ(t), y(t)) is affine in λ_k with slope ∂F/∂λ = dF, so each order
    costs one composition of σ and σ′ with λ_k = 0.
    """
    table = W[L.W_TABLE:L.W_TABLE + 3]
    sig, dsig = W[L.W_SIG:L.W_SIG + 3], W[L.W_DSIG:L.W_DSIG + 3]
    for k in range(taylor.MAX_COEFFS):
        lam_c[k] = 0.0
    lam_c[0] = lam0
    for k in range(1, order + 1):
        compose_table_pair(table, lam_c, k, sig, dsig, W)
        F_k = 0.0
        for i in range(3):
            for j in range(k + 1):
                F_k += dsig[i, j] * (y_c[i, k - j] - sig[i, k - j])
        lam_c[k] = -F_k / dF


@kernel
def _cross(a, b, out, n, tmp):
    """Jet cross product a × b of (3, n) rows."""
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        taylor.mul(a[j], b[k], out[i], n)
        taylor.mul(a[k], b[j], tmp, n)
        for c in range(n):
            out[i, c] -= tmp[c]


@kernel
def _normalize(v, out, n, W):
    """out = v / |v| for a jet 3-vector."""
    sq, tmp, norm = W[L.W_ROW], W[L.W_ROW + 1], W[L.W_ROW + 2]
    for c in range(n):
        sq[c] = 0.0
    for i in range(3):
        taylor.mul(v[i], v[i], tmp, n)
        for c in range(n):
            sq[c] += tmp[c]
    taylor.power(sq, 0.5, norm, n)
    for i in range(3):
        taylor.div(v[i], norm, out[i], n)


@kernel
def derived_s(law, lam_c, diff, order, out, W):
    """s = (n1·(y − σ), n2·(y − σ)), n1 ∝ a × σ′ and n2 = σ′/|σ′| × n1 (Path._derived_s)."""
    n = order + 1
    f = L.W_FRAME
    t, a_t, n1, tu, n2 = W[f:f + 3], W[f + 3:f + 6], W[f + 6:f + 9], W[f + 9:f + 12], W[f + 12:f + 15]
    compose_table(W[L.W_TABLE:L.W_TABLE + 3], lam_c, np.int64(1), order, t, W)
    a = law.params[L.AXIS:L.AXIS + 3]
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        for c in range(n):
            a_t[i, c] = a[j] * t[k, c] - a[k] * t[j, c]
    _normalize(a_t, n1, n, W)
    _normalize(t, tu, n, W)
    _cross(tu, n1, n2, n, W[L.W_ROW + 3])
    tmp = W[L.W_ROW + 4]
    for r in range(2):
        frame = n1 if r == 0 else n2
        for c in range(n):
            out[r, c] = 0.0
        for i in range(3):
            taylor.mul(frame[i], diff[i], tmp, n)
            for c in range(n):
                out[r, c] += tmp[c]


@kernel
def arc_length(law, lam, W):
    """A(λ), m: unit-speed scaling, or the table node below λ plus Gauss–Legendre (Path.arc_length)."""
    P = law.params
    if math.isfinite(P[L.UNIT_SCALE]):
        return P[L.UNIT_SCALE] * lam
    nodes = law.arc[0]
    idx = np.searchsorted(nodes, lam, side="right") - 1
    idx = min(max(idx, 0), nodes.shape[0] - 1)
    a = nodes[idx]
    mid, half = 0.5 * (a + lam), 0.5 * (lam - a)
    total = 0.0
    two = np.int64(2)
    for q in range(8):
        sigma_coefficients(law, mid + half * P[L.GL_NODES + q], two, W)
        sq = 0.0
        for i in range(3):
            d1 = W[L.W_TAPE + law.info[L.SIGMA_OUT + i], 1]
            sq += d1 * d1
        total += math.sqrt(sq) * P[L.GL_WEIGHTS + q]
    return law.arc[1, idx] + half * total - P[L.ARC_OFFSET]


@kernel
def evaluate(law, y_c, lam_guess, s_out, pi_out, grads, W):
    """Path.evaluate for one state, with gradients.

    Args:
        y_c: (3, ≥ 5) Taylor coefficients of the position jet (order 4).
        s_out: (2, ≥ 5) time derivatives of s1, s2 (output).
        pi_out: (≥ 5,) time derivatives of π (output).
        grads: (3, ≥ 3) rows ds1, ds2, dπ (output).
    Returns (λ*, tube margin, distance).
    """
    info = law.info
    order = np.int64(MAX_ORDER)
    n = order + 1
    y0 = W[L.W_POINT]
    for i in range(3):
        y0[i] = y_c[i, 0]
    lam0 = project(law, y0, lam_guess, W)
    derivative_table(law, lam0, W)
    table = W[L.W_TABLE:L.W_TABLE + 3]
    diff0 = (y0[0] - table[0, 0], y0[1] - table[1, 0], y0[2] - table[2, 0])
    speed_sq0 = table[0, 1] ** 2 + table[1, 1] ** 2 + table[2, 1] ** 2
    dF = table[0, 2] * diff0[0] + table[1, 2] * diff0[1] + table[2, 2] * diff0[2] - speed_sq0
    lam_c = W[L.W_LAMC]
    closest_point_coefficients(y_c, lam0, dF, order, lam_c, W)
    tube_margin = -dF / speed_sq0
    distance = math.sqrt(diff0[0] ** 2 + diff0[1] ** 2 + diff0[2] ** 2)

    # s(y(t)): the s tape on the position jets, or the normal frame of σ.
    work = W[L.W_TAPE:]
    if info[L.HAS_S]:
        eval_tape(law.code, law.value, info[L.S_START], info[L.S_STOP], y_c, n, work, W)
        for r in range(2):
            row = work[info[L.S_OUT + r]]
            for k in range(n):
                s_out[r, k] = row[k] * FACTORIALS[k]
    else:
        sig, diff, s_c = W[L.W_SIG:L.W_SIG + 3], W[L.W_DIFF:L.W_DIFF + 3], W[L.W_SC:L.W_SC + 2]
        compose_table(table, lam_c, np.int64(0), order, sig, W)
        for i in range(3):
            for k in range(n):
                diff[i, k] = y_c[i, k] - sig[i, k]
        derived_s(law, lam_c, diff, order, s_c, W)
        for r in range(2):
            for k in range(n):
                s_out[r, k] = s_c[r, k] * FACTORIALS[k]

    # π(t) = A(λ(t)): π_0 = A(λ0), dπ/dt = |σ′(λ(t))| dλ/dt.
    dlam, rate = W[L.W_ROW + 5], W[L.W_ROW + 6]
    for k in range(order):
        dlam[k] = lam_c[k + 1] * (k + 1)
    unit = law.params[L.UNIT_SCALE]
    if math.isfinite(unit):
        for k in range(order):
            rate[k] = dlam[k] * unit
    else:
        dsig = W[L.W_DSIG:L.W_DSIG + 3]
        compose_table(table, lam_c, np.int64(1), order - 1, dsig, W)
        sq, tmp, root = W[L.W_ROW], W[L.W_ROW + 1], W[L.W_ROW + 2]
        for k in range(order):
            sq[k] = 0.0
        for i in range(3):
            taylor.mul(dsig[i], dsig[i], tmp, order)
            for k in range(order):
                sq[k] += tmp[k]
        taylor.power(sq, 0.5, root, order)
        taylor.mul(root, dlam, rate, order)
    pi_out[0] = arc_length(law, lam0, W)
    for k in range(1, n):
        pi_out[k] = rate[k - 1] / k * FACTORIALS[k]

    gradients(law, lam0, dF, grads, W)
    return lam0, tube_margin, distance


@kernel
def gradients(law, lam0, dF, rows, W):
    """Rows ds1, ds2, dπ at the projected point (Path._gradients): dπ by the implicit-function
    theorem on the closest-point condition, ds from the symbolic gradient of s (or, s derived from
    σ, from first-order jets)."""
    info = law.info
    table = W[L.W_TABLE:L.W_TABLE + 3]
    y0 = W[L.W_POINT]
    speed = math.sqrt(table[0, 1] ** 2 + table[1, 1] ** 2 + table[2, 1] ** 2)
    for j in range(3):
        rows[2, j] = (-speed / dF) * table[j, 1]
    work = W[L.W_TAPE:]
    if info[L.HAS_S]:
        inputs = W[L.W_YG:L.W_YG + 3]
        for i in range(3):
            inputs[i, 0] = y0[i]
        eval_tape(law.code, law.value, info[L.DS_START], info[L.DS_STOP], inputs, np.int64(1), work, W)
        for r in range(2):
            for j in range(3):
                rows[r, j] = work[info[L.DS_OUT + 3 * r + j], 0]
        return
    # Derived s: first-order jets along each coordinate direction through the closest point.
    y_g = W[L.W_YG:L.W_YG + 3]
    lam_g = W[L.W_LAMG]
    sig, diff, s_c = W[L.W_SIG:L.W_SIG + 3], W[L.W_DIFF:L.W_DIFF + 3], W[L.W_SC:L.W_SC + 2]
    one = np.int64(1)  # a runtime int: a literal would compile its own copy of each callee
    for direction in range(3):
        for i in range(3):
            for k in range(taylor.MAX_COEFFS):
                y_g[i, k] = 0.0
            y_g[i, 0] = y0[i]
        y_g[direction, 1] = 1.0
        closest_point_coefficients(y_g, lam0, dF, one, lam_g, W)
        compose_table(table, lam_g, np.int64(0), one, sig, W)
        for i in range(3):
            for k in range(2):
                diff[i, k] = y_g[i, k] - sig[i, k]
        derived_s(law, lam_g, diff, one, s_c, W)
        for r in range(2):
            rows[r, direction] = s_c[r, 1]
