"""Taylor-mode arithmetic on fixed-size coefficient arrays, compiled.

The same truncated series as :mod:`ftquad_control.jets`, for one state: a jet is a 1-D array ``c``
with ``c[k] = q⁽ᵏ⁾/k!`` for k < n (n = order + 1 ≤ :data:`MAX_COEFFS`). Every function writes its
result into ``out`` (which must not alias an input) and uses only the scratch arrays it is given,
so nothing is allocated per call. The formulas are jets.py's: products by the Cauchy rule, every
elementary function by composing its Taylor coefficients at c[0] with δ = c − c[0] (``compose``),
tan/tanh as quotients, atan by integrating x′/(1 + x²).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ._numba import jit

__all__ = ["MAX_COEFFS", "FACTORIALS", "TaylorScratch", "new_scratch"]

#: Coefficients per jet: orders 0..5 (the σ derivative table needs σ⁽⁵⁾).
MAX_COEFFS = 6
FACTORIALS = np.array([float(math.factorial(k)) for k in range(MAX_COEFFS)])


class TaylorScratch(NamedTuple):
    """Work arrays of the elementary functions (each (MAX_COEFFS,), ``j``: (6, MAX_COEFFS))."""

    coef: np.ndarray
    delta: np.ndarray
    power: np.ndarray
    nxt: np.ndarray
    j: np.ndarray


@jit
def new_scratch() -> TaylorScratch:
    n = MAX_COEFFS
    return TaylorScratch(np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros((6, n)))


@jit
def mul(a, b, out, n):
    """out = a·b truncated to n coefficients (Cauchy product)."""
    for k in range(n):
        acc = 0.0
        for i in range(k + 1):
            acc += a[i] * b[k - i]
        out[k] = acc


@jit
def compose(x, coef, out, n, ts):
    """g(x(t)) from g's Taylor coefficients at x[0] (``coef[k] = g⁽ᵏ⁾(x0)/k!``); jets.py ``_compose``."""
    delta, power, nxt = ts.delta, ts.power, ts.nxt
    for k in range(n):
        delta[k] = x[k]
        power[k] = x[k]
        out[k] = 0.0
    delta[0] = 0.0
    power[0] = 0.0
    out[0] = coef[0]
    for k in range(1, n):
        for i in range(n):
            out[i] += coef[k] * power[i]
        if k < n - 1:
            mul(power, delta, nxt, n)
            for i in range(n):
                power[i] = nxt[i]


@jit
def sin(x, out, n, ts):
    s, c = math.sin(x[0]), math.cos(x[0])
    for k in range(n):
        r = k % 4
        ts.coef[k] = (s if r == 0 else c if r == 1 else -s if r == 2 else -c) / FACTORIALS[k]
    compose(x, ts.coef, out, n, ts)


@jit
def cos(x, out, n, ts):
    s, c = math.sin(x[0]), math.cos(x[0])
    for k in range(n):
        r = k % 4
        ts.coef[k] = (c if r == 0 else -s if r == 1 else -c if r == 2 else s) / FACTORIALS[k]
    compose(x, ts.coef, out, n, ts)


@jit
def exp(x, out, n, ts):
    e0 = math.exp(x[0])
    for k in range(n):
        ts.coef[k] = e0 / FACTORIALS[k]
    compose(x, ts.coef, out, n, ts)


@jit
def log(x, out, n, ts):
    x0 = x[0]
    ts.coef[0] = math.log(x0) if x0 > 0 else (-math.inf if x0 == 0 else math.nan)
    for k in range(1, n):
        ts.coef[k] = (-1.0) ** (k + 1) / (k * x0**k)
    compose(x, ts.coef, out, n, ts)


@jit
def power(x, e, out, n, ts):
    """x**e for a real exponent e (binomial series at x0); jets.py ``_power``."""
    x0 = x[0]
    binom = 1.0
    for k in range(n):
        ts.coef[k] = binom * x0 ** (e - k)
        binom *= (e - k) / (k + 1)
    compose(x, ts.coef, out, n, ts)


@jit
def power_int(x, e, out, n, ts):
    """x**e for e = 0..4 by repeated products (as jets.py does for small integer exponents)."""
    for k in range(n):
        out[k] = 0.0
    if e == 0:
        out[0] = 1.0
        return
    for k in range(n):
        out[k] = x[k]
    for _ in range(e - 1):
        mul(out, x, ts.nxt, n)
        for k in range(n):
            out[k] = ts.nxt[k]


@jit
def tan(x, out, n, ts):
    sin(x, ts.j[0], n, ts)
    cos(x, ts.j[1], n, ts)
    power(ts.j[1], -1.0, ts.j[2], n, ts)
    mul(ts.j[0], ts.j[2], out, n)


@jit
def atan(x, out, n, ts):
    """atan by integrating x′/(1 + x²) (one order lower); jets.py ``atan``."""
    dx, den, inv, deriv = ts.j[0], ts.j[1], ts.j[2], ts.j[3]
    m = n - 1
    for k in range(m):
        dx[k] = x[k + 1] * (k + 1)
    mul(x, x, den, m)
    den[0] += 1.0
    power(den, -1.0, inv, m, ts)
    mul(dx, inv, deriv, m)
    out[0] = math.atan(x[0])
    for k in range(1, n):
        out[k] = deriv[k - 1] / k


@jit
def _exp_pair(x, plus, minus, n, ts):
    """exp(x) into ``plus`` and exp(−x) into ``minus`` (uses ts.j[0])."""
    neg = ts.j[0]
    for k in range(n):
        neg[k] = -x[k]
    exp(x, plus, n, ts)
    exp(neg, minus, n, ts)


@jit
def sinh(x, out, n, ts):
    _exp_pair(x, ts.j[1], ts.j[2], n, ts)
    for k in range(n):
        out[k] = (ts.j[1][k] - ts.j[2][k]) * 0.5


@jit
def cosh(x, out, n, ts):
    _exp_pair(x, ts.j[1], ts.j[2], n, ts)
    for k in range(n):
        out[k] = (ts.j[1][k] + ts.j[2][k]) * 0.5


@jit
def tanh(x, out, n, ts):
    sinh(x, ts.j[3], n, ts)
    cosh(x, ts.j[4], n, ts)
    power(ts.j[4], -1.0, ts.j[5], n, ts)
    mul(ts.j[3], ts.j[5], out, n)


@jit
def power_jet(x, e, out, n, ts):
    """x**e with both jets: exp(e·log x), as jets.py."""
    log(x, ts.j[4], n, ts)
    mul(e, ts.j[4], ts.j[5], n)
    exp(ts.j[5], out, n, ts)
