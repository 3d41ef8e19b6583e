"""Compiled :meth:`ftquad_control.paths.Path.evaluate` for one state.

Same steps and formulas as the reference: Newton projection with warm start (global grid search
when the guess is NaN), the derivative table σ⁽ʲ⁾(λ*) for j ≤ 5, the Taylor coefficients of λ*(y(t))
from the closest-point condition order by order, s(y(t)) and π(y(t)) to 4th order, and the rows ds1,
ds2, dπ. σ, s and the speed profile are :class:`~ftquad_control.compiled.tape.Tape` s, so one
compiled kernel serves every path (built-in or user expression, with s given or derived from σ).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import sympy

from ..paths import LAMBDA, MAX_ORDER, POSITION, Path
from . import taylor
from ._numba import jit
from .tape import Tape, build_tape, empty_tape, eval_tape
from .taylor import FACTORIALS, MAX_COEFFS

__all__ = ["PathData", "path_data", "PathScratch", "new_path_scratch"]

TABLE_LEN = MAX_ORDER + 2  # σ⁽⁰…⁵⁾


class PathData(NamedTuple):
    """A :class:`~ftquad_control.paths.Path` as arrays for the kernels."""

    sigma: Tape  # σ(λ), 3 outputs, variable lam
    s: Tape  # s(y), 2 outputs, variables y1, y2, y3 (empty when s is derived from σ)
    has_s: bool
    closed: bool
    period: float  # λ-period (closed curves), else NaN
    lam_lo: float
    lam_hi: float
    unit_scale: float  # |σ′| when constant, else NaN
    axis: np.ndarray  # (3,) reference axis of the derived normal frame
    arc_lam: np.ndarray  # arc-length table nodes (λ), empty when unit_scale is set
    arc_cum: np.ndarray  # A at the nodes
    arc_offset: float
    gl_nodes: np.ndarray  # 8-point Gauss–Legendre rule on [−1, 1]
    gl_weights: np.ndarray
    guess_lam: np.ndarray  # grid of the global projection search
    guess_points: np.ndarray  # σ on that grid, (n, 3)
    tape_rows: int  # work rows the tapes need


def path_data(path: Path) -> PathData:
    """Arrays of a path (raises TapeError for an expression node the tapes do not support)."""
    sigma = build_tape(path.sigma_expr, [LAMBDA])
    s = build_tape(path.s_expr, POSITION) if path.s_expr is not None else empty_tape()
    lo, hi = path.lambda_range
    # The reference's global-search grid (Path._global_guess), sampled once.
    n = 512 if path.closed else int(min(20001, max(512, 64 * (hi - lo))))
    grid = np.linspace(lo, hi, n, endpoint=not path.closed)
    unit = path.unit_scale is not None
    return PathData(
        sigma=sigma,
        s=s,
        has_s=path.s_expr is not None,
        closed=path.closed,
        period=float(path.period) if path.closed else math.nan,
        lam_lo=float(lo),
        lam_hi=float(hi),
        unit_scale=float(path.unit_scale) if unit else math.nan,
        axis=np.array(getattr(path, "_axis", np.array([0.0, 0.0, 1.0])), dtype=float),
        arc_lam=np.zeros(0) if unit else np.ascontiguousarray(path._table_lam, dtype=float),
        arc_cum=np.zeros(0) if unit else np.ascontiguousarray(path._table_arc, dtype=float),
        arc_offset=0.0 if unit else float(path._arc_offset),
        gl_nodes=np.ascontiguousarray(Path._GL_NODES, dtype=float),
        gl_weights=np.ascontiguousarray(Path._GL_WEIGHTS, dtype=float),
        guess_lam=grid,
        guess_points=np.ascontiguousarray(path.sample(grid), dtype=float),
        tape_rows=max(len(sigma.op), len(s.op), 1),
    )


def speed_tape(expr: sympy.Expr) -> Tape:
    """The speed profile v_d(arc) as a tape (variable ``arc``)."""
    return build_tape([expr], ["arc"])


class PathScratch(NamedTuple):
    """Work arrays of one evaluation (no allocation per state)."""

    ts: taylor.TaylorScratch
    work: np.ndarray  # (tape rows, MAX_COEFFS)
    inputs: np.ndarray  # (3, MAX_COEFFS) tape variables
    table: np.ndarray  # (TABLE_LEN, 3) σ⁽ʲ⁾(λ0)
    sig: np.ndarray  # (3, MAX_COEFFS) jets of σ(λ(t)) / σ^(shift)(λ(t))
    dsig: np.ndarray  # (3, MAX_COEFFS)
    diff: np.ndarray  # (3, MAX_COEFFS)
    point: np.ndarray  # (3,) the position being projected
    lam_c: np.ndarray  # (MAX_COEFFS,) λ*(y(t)) coefficients
    lam_g: np.ndarray  # (MAX_COEFFS,) order-1 λ jet for gradients
    y_g: np.ndarray  # (3, MAX_COEFFS) order-1 position jets for gradients
    s_c: np.ndarray  # (2, MAX_COEFFS) s coefficients
    frame: np.ndarray  # (8, 3, MAX_COEFFS) normal-frame jets of the derived s
    row: np.ndarray  # (8, MAX_COEFFS) single-jet temporaries
    delta: np.ndarray  # (MAX_COEFFS,) compose_table temporaries
    power: np.ndarray
    nxt: np.ndarray


@jit
def new_path_scratch(tape_rows):
    n = MAX_COEFFS
    return PathScratch(
        taylor.new_scratch(),
        np.zeros((tape_rows, n)),
        np.zeros((3, n)),
        np.zeros((TABLE_LEN, 3)),
        np.zeros((3, n)),
        np.zeros((3, n)),
        np.zeros((3, n)),
        np.zeros(3),
        np.zeros(n),
        np.zeros(n),
        np.zeros((3, n)),
        np.zeros((2, n)),
        np.zeros((8, 3, n)),
        np.zeros((8, n)),
        np.zeros(n),
        np.zeros(n),
        np.zeros(n),
    )


# --- σ and the derivative table ------------------------------------------------------------------


@jit
def sigma_coefficients(path, lam, n, ps):
    """Run the σ tape on the jet λ + h (n coefficients); σ's coefficients are the output rows."""
    inp = ps.inputs[0]
    for k in range(MAX_COEFFS):
        inp[k] = 0.0
    inp[0] = lam
    inp[1] = 1.0
    eval_tape(path.sigma, ps.inputs, n, ps.work, ps.ts)


@jit
def derivative_table(path, lam, ps):
    """σ⁽ʲ⁾(λ) for j = 0..5 into ps.table (TABLE_LEN, 3)."""
    sigma_coefficients(path, lam, TABLE_LEN, ps)
    for i in range(3):
        row = ps.work[path.sigma.outputs[i]]
        for j in range(TABLE_LEN):
            ps.table[j, i] = row[j] * FACTORIALS[j]


@jit
def _newton_terms(path, y, lam, ps):
    """F = σ′·(y − σ), |σ′|², ∂F/∂λ = σ″·(y − σ) − |σ′|² at λ."""
    sigma_coefficients(path, lam, 3, ps)
    F = 0.0
    speed_sq = 0.0
    dF = 0.0
    for i in range(3):
        row = ps.work[path.sigma.outputs[i]]
        diff = y[i] - row[0]
        d1 = row[1]
        d2 = 2.0 * row[2]
        F += d1 * diff
        speed_sq += d1 * d1
        dF += d2 * diff
    return F, speed_sq, dF - speed_sq


@jit
def global_guess(path, y):
    """The grid point nearest to y (first of equals), as Path._global_guess."""
    best = 0
    best_d = math.inf
    pts = path.guess_points
    for j in range(pts.shape[0]):
        d = (pts[j, 0] - y[0]) ** 2 + (pts[j, 1] - y[1]) ** 2 + (pts[j, 2] - y[2]) ** 2
        if d < best_d:
            best_d = d
            best = j
    return path.guess_lam[best]


@jit
def py_mod(a, b):
    """a mod b with the sign of b (numpy.mod; numba's float % follows Python, which agrees)."""
    return a % b


@jit
def project(path, y, lam_guess, ps, iterations=30):
    """λ*(y) by Newton on the closest-point condition (Path.project for one state)."""
    lam = lam_guess if math.isfinite(lam_guess) else global_guess(path, y)
    for _ in range(iterations):
        F, speed_sq, dF = _newton_terms(path, y, lam, ps)
        if not dF < -1e-9:
            dF = -max(speed_sq, 1e-9)
        step = -F / dF
        lam = lam + step
        if not path.closed:
            lam = min(max(lam, path.lam_lo), path.lam_hi)
        if abs(step) < 1e-13 * (1.0 + abs(lam)):
            break
    if path.closed:
        lam = py_mod(lam, path.period)
    return lam


# --- jets along λ*(y(t)) ------------------------------------------------------------------------


@jit
def compose_table(path, table, lam_c, shift, order, out, ps):
    """Jets of σ^(shift)(λ(t)) (3, order+1) from the table (Path._compose_table)."""
    n = order + 1
    delta, power, nxt = ps.delta, ps.power, ps.nxt
    for k in range(n):
        delta[k] = lam_c[k]
        power[k] = lam_c[k]
    delta[0] = 0.0
    power[0] = 0.0
    for i in range(3):
        for k in range(n):
            out[i, k] = 0.0
        out[i, 0] = table[shift, i]
    for j in range(1, n):
        for i in range(3):
            g = table[shift + j, i] / FACTORIALS[j]
            for k in range(n):
                out[i, k] += g * power[k]
        if j < order:
            taylor.mul(power, delta, nxt, n)
            for k in range(n):
                power[k] = nxt[k]


@jit
def closest_point_coefficients(path, y_c, lam0, table, dF, order, lam_c, ps):
    """Taylor coefficients of λ*(y(t)) solving ⟨σ′(λ), y − σ(λ)⟩ = 0 order by order."""
    for k in range(MAX_COEFFS):
        lam_c[k] = 0.0
    lam_c[0] = lam0
    for k in range(1, order + 1):
        compose_table(path, table, lam_c, 0, k, ps.sig, ps)
        compose_table(path, table, lam_c, 1, k, ps.dsig, ps)
        F_k = 0.0
        for i in range(3):
            for j in range(k + 1):
                F_k += ps.dsig[i, j] * (y_c[i, k - j] - ps.sig[i, k - j])
        lam_c[k] = -F_k / dF


@jit
def _cross(a, b, out, n, tmp):
    """Jet cross product a × b (rows of (3, n) arrays)."""
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        taylor.mul(a[j], b[k], out[i], n)
        taylor.mul(a[k], b[j], tmp, n)
        for c in range(n):
            out[i, c] -= tmp[c]


@jit
def _normalize(v, out, n, ps):
    """out = v / |v| for a jet 3-vector (sqrt and inverse by the binomial series, as jets.py)."""
    sq, tmp, inv = ps.row[0], ps.row[1], ps.row[2]
    for c in range(n):
        sq[c] = 0.0
    for i in range(3):
        taylor.mul(v[i], v[i], tmp, n)
        for c in range(n):
            sq[c] += tmp[c]
    taylor.power(sq, 0.5, tmp, n, ps.ts)
    taylor.power(tmp, -1.0, inv, n, ps.ts)
    for i in range(3):
        taylor.mul(v[i], inv, out[i], n)


@jit
def derived_s(path, table, lam_c, diff, order, out, ps):
    """s = (n1·(y − σ), n2·(y − σ)) with n1 ∝ a × σ′, n2 = σ′/|σ′| × n1 (Path._derived_s)."""
    n = order + 1
    t, a_t, n1, tu, n2 = ps.frame[0], ps.frame[1], ps.frame[2], ps.frame[3], ps.frame[4]
    compose_table(path, table, lam_c, 1, order, t, ps)
    a = path.axis
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        for c in range(n):
            a_t[i, c] = a[j] * t[k, c] - a[k] * t[j, c]
    _normalize(a_t, n1, n, ps)
    _normalize(t, tu, n, ps)
    _cross(tu, n1, n2, n, ps.row[3])
    tmp = ps.row[4]
    for r in range(2):
        frame = n1 if r == 0 else n2
        for c in range(n):
            out[r, c] = 0.0
        for i in range(3):
            taylor.mul(frame[i], diff[i], tmp, n)
            for c in range(n):
                out[r, c] += tmp[c]


@jit
def arc_length(path, lam, ps):
    """A(λ), m: unit-speed scaling, or the table node below λ plus Gauss–Legendre (Path.arc_length)."""
    if math.isfinite(path.unit_scale):
        return path.unit_scale * lam
    nodes = path.arc_lam
    idx = np.searchsorted(nodes, lam, side="right") - 1
    idx = min(max(idx, 0), nodes.shape[0] - 1)
    a = nodes[idx]
    mid, half = 0.5 * (a + lam), 0.5 * (lam - a)
    total = 0.0
    for q in range(path.gl_nodes.shape[0]):
        sigma_coefficients(path, mid + half * path.gl_nodes[q], 2, ps)
        sq = 0.0
        for i in range(3):
            d1 = ps.work[path.sigma.outputs[i]][1]
            sq += d1 * d1
        total += math.sqrt(sq) * path.gl_weights[q]
    return path.arc_cum[idx] + half * total - path.arc_offset


@jit
def evaluate(path, y_c, lam_guess, s_out, pi_out, grads, ps):
    """Path.evaluate for one state with gradients.

    Args:
        y_c: (3, 5) Taylor coefficients of the position jet (order 4).
        s_out: (2, 5) time derivatives of s1, s2 (output).
        pi_out: (5,) time derivatives of π (output).
        grads: (3, 3) rows ds1, ds2, dπ (output).
    Returns (λ*, tube margin, distance).
    """
    order = MAX_ORDER
    n = order + 1
    y0 = ps.point
    for i in range(3):
        y0[i] = y_c[i, 0]
    lam0 = project(path, y0, lam_guess, ps)
    y_0, y_1, y_2 = y_c[0, 0], y_c[1, 0], y_c[2, 0]
    derivative_table(path, lam0, ps)
    table = ps.table
    diff0_0, diff0_1, diff0_2 = y_0 - table[0, 0], y_1 - table[0, 1], y_2 - table[0, 2]
    speed_sq0 = table[1, 0] ** 2 + table[1, 1] ** 2 + table[1, 2] ** 2
    dF = table[2, 0] * diff0_0 + table[2, 1] * diff0_1 + table[2, 2] * diff0_2 - speed_sq0
    lam_c = ps.lam_c
    closest_point_coefficients(path, y_c, lam0, table, dF, order, lam_c, ps)
    tube_margin = -dF / speed_sq0
    distance = math.sqrt(diff0_0**2 + diff0_1**2 + diff0_2**2)

    # s(y(t))
    if path.has_s:
        for i in range(3):
            for k in range(n):
                ps.inputs[i, k] = y_c[i, k]
        eval_tape(path.s, ps.inputs, n, ps.work, ps.ts)
        for r in range(2):
            row = ps.work[path.s.outputs[r]]
            for k in range(n):
                s_out[r, k] = row[k] * FACTORIALS[k]
    else:
        compose_table(path, table, lam_c, 0, order, ps.sig, ps)
        for i in range(3):
            for k in range(n):
                ps.diff[i, k] = y_c[i, k] - ps.sig[i, k]
        derived_s(path, table, lam_c, ps.diff, order, ps.s_c, ps)
        for r in range(2):
            for k in range(n):
                s_out[r, k] = ps.s_c[r, k] * FACTORIALS[k]

    # π(t) = A(λ(t)): π_0 = A(λ0), dπ/dt = |σ′(λ(t))| dλ/dt.
    dlam, rate = ps.row[5], ps.row[6]
    for k in range(order):
        dlam[k] = lam_c[k + 1] * (k + 1)
    if math.isfinite(path.unit_scale):
        for k in range(order):
            rate[k] = dlam[k] * path.unit_scale
    else:
        compose_table(path, table, lam_c, 1, order - 1, ps.dsig, ps)
        sq, tmp, root = ps.row[0], ps.row[1], ps.row[2]
        for k in range(order):
            sq[k] = 0.0
        for i in range(3):
            taylor.mul(ps.dsig[i], ps.dsig[i], tmp, order)
            for k in range(order):
                sq[k] += tmp[k]
        taylor.power(sq, 0.5, root, order, ps.ts)
        taylor.mul(root, dlam, rate, order)
    pi_out[0] = arc_length(path, lam0, ps)
    for k in range(1, n):
        pi_out[k] = rate[k - 1] / k * FACTORIALS[k]

    gradients(path, y_0, y_1, y_2, lam0, dF, grads, ps)
    return lam0, tube_margin, distance


@jit
def gradients(path, y_0, y_1, y_2, lam0, dF, rows, ps):
    """Rows ds1, ds2, dπ at y0 (Path._gradients): dπ by the implicit-function theorem, ds by
    first-order jets of the s tape (or of the derived s)."""
    table = ps.table
    speed = math.sqrt(table[1, 0] ** 2 + table[1, 1] ** 2 + table[1, 2] ** 2)
    for j in range(3):
        rows[2, j] = (-speed / dF) * table[1, j]
    y_g = ps.y_g
    for direction in range(3):
        for i in range(3):
            for k in range(MAX_COEFFS):
                y_g[i, k] = 0.0
        y_g[0, 0], y_g[1, 0], y_g[2, 0] = y_0, y_1, y_2
        y_g[direction, 1] = 1.0
        if path.has_s:
            eval_tape(path.s, y_g, 2, ps.work, ps.ts)
            for r in range(2):
                rows[r, direction] = ps.work[path.s.outputs[r]][1]
        else:
            closest_point_coefficients(path, y_g, lam0, table, dF, 1, ps.lam_g, ps)
            compose_table(path, table, ps.lam_g, 0, 1, ps.sig, ps)
            for i in range(3):
                for k in range(2):
                    ps.diff[i, k] = y_g[i, k] - ps.sig[i, k]
            derived_s(path, table, ps.lam_g, ps.diff, 1, ps.s_c, ps)
            for r in range(2):
                rows[r, direction] = ps.s_c[r, 1]
