"""Taylor-mode arithmetic on fixed-size coefficient arrays, compiled.

The same truncated series as :mod:`ftquad_control.jets`, for one state: a jet is a 1-D array ``c``
with ``c[k] = q⁽ᵏ⁾/k!`` for k < n (n = order + 1 ≤ :data:`MAX_COEFFS`). Every function writes its
result into ``out`` (which must not alias an input) and uses only the scratch arrays it is given,
so nothing is allocated per call. The formulas are jets.py's: products by the Cauchy rule, every
elementary function by composing its Taylor coefficients at c[0] with δ = c − c[0] (``compose``),
tan/tanh as quotients, atan by integrating x′/(1 + x²). ``W`` is the thread's scratch array; these
functions use its rows T_* (:mod:`.layout`).
"""

from __future__ import annotations

import math

from ._numba import jit
from .layout import T_COEF, T_DELTA, T_J, T_NXT, T_POWER

__all__ = ["MAX_COEFFS", "FACTORIALS"]

#: Coefficients per jet: orders 0..5 (the σ derivative table needs σ⁽⁵⁾).
MAX_COEFFS = 6
FACTORIALS = tuple(float(math.factorial(k)) for k in range(MAX_COEFFS))  # a tuple: a compile-time constant


@jit
def mul(a, b, out, n):
    """out = a·b truncated to n coefficients (Cauchy product)."""
    for k in range(n):
        acc = 0.0
        for i in range(k + 1):
            acc += a[i] * b[k - i]
        out[k] = acc


@jit
def compose(x, coef, out, n, W):
    """g(x(t)) from g's Taylor coefficients at x[0] (``coef[k] = g⁽ᵏ⁾(x0)/k!``); jets.py ``_compose``."""
    delta, pw, nxt = W[T_DELTA], W[T_POWER], W[T_NXT]  # δ and its powers δᵏ
    for k in range(n):
        delta[k] = x[k]
        pw[k] = x[k]
        out[k] = 0.0
    delta[0] = 0.0
    pw[0] = 0.0
    out[0] = coef[0]
    for k in range(1, n):
        for i in range(n):
            out[i] += coef[k] * pw[i]
        if k < n - 1:
            mul(pw, delta, nxt, n)
            for i in range(n):
                pw[i] = nxt[i]


@jit
def sin(x, out, n, W):
    coef = W[T_COEF]
    s, c = math.sin(x[0]), math.cos(x[0])
    for k in range(n):
        r = k % 4
        coef[k] = (s if r == 0 else c if r == 1 else -s if r == 2 else -c) / FACTORIALS[k]
    compose(x, coef, out, n, W)


@jit
def cos(x, out, n, W):
    coef = W[T_COEF]
    s, c = math.sin(x[0]), math.cos(x[0])
    for k in range(n):
        r = k % 4
        coef[k] = (c if r == 0 else -s if r == 1 else -c if r == 2 else s) / FACTORIALS[k]
    compose(x, coef, out, n, W)


@jit
def exp(x, out, n, W):
    coef = W[T_COEF]
    e0 = math.exp(x[0])
    for k in range(n):
        coef[k] = e0 / FACTORIALS[k]
    compose(x, coef, out, n, W)


@jit
def log(x, out, n, W):
    coef = W[T_COEF]
    x0 = x[0]
    coef[0] = math.log(x0) if x0 > 0 else (-math.inf if x0 == 0 else math.nan)
    for k in range(1, n):
        coef[k] = (-1.0) ** (k + 1) / (k * x0**k)
    compose(x, coef, out, n, W)


@jit
def power(x, e, out, n, W):
    """x**e for a real exponent e (binomial series at x0); jets.py ``_power``."""
    coef = W[T_COEF]
    x0 = x[0]
    binom = 1.0
    for k in range(n):
        coef[k] = binom * x0 ** (e - k)
        binom *= (e - k) / (k + 1)
    compose(x, coef, out, n, W)


@jit
def power_int(x, e, out, n, W):
    """x**e for e = 0..4 by repeated products (as jets.py does for small integer exponents)."""
    for k in range(n):
        out[k] = 0.0
    if e == 0:
        out[0] = 1.0
        return
    for k in range(n):
        out[k] = x[k]
    nxt = W[T_NXT]
    for _ in range(e - 1):
        mul(out, x, nxt, n)
        for k in range(n):
            out[k] = nxt[k]


@jit
def tan(x, out, n, W):
    s, c, inv = W[T_J], W[T_J + 1], W[T_J + 2]
    sin(x, s, n, W)
    cos(x, c, n, W)
    power(c, -1.0, inv, n, W)
    mul(s, inv, out, n)


@jit
def atan(x, out, n, W):
    """atan by integrating x′/(1 + x²) (one order lower); jets.py ``atan``."""
    dx, den, inv, deriv = W[T_J], W[T_J + 1], W[T_J + 2], W[T_J + 3]
    m = n - 1
    for k in range(m):
        dx[k] = x[k + 1] * (k + 1)
    mul(x, x, den, m)
    den[0] += 1.0
    power(den, -1.0, inv, m, W)
    mul(dx, inv, deriv, m)
    out[0] = math.atan(x[0])
    for k in range(1, n):
        out[k] = deriv[k - 1] / k


@jit
def _exp_pair(x, plus, minus, n, W):
    """exp(x) into ``plus`` and exp(−x) into ``minus`` (uses W[T_J])."""
    neg = W[T_J]
    for k in range(n):
        neg[k] = -x[k]
    exp(x, plus, n, W)
    exp(neg, minus, n, W)


@jit
def sinh(x, out, n, W):
    plus, minus = W[T_J + 1], W[T_J + 2]
    _exp_pair(x, plus, minus, n, W)
    for k in range(n):
        out[k] = (plus[k] - minus[k]) * 0.5


@jit
def cosh(x, out, n, W):
    plus, minus = W[T_J + 1], W[T_J + 2]
    _exp_pair(x, plus, minus, n, W)
    for k in range(n):
        out[k] = (plus[k] + minus[k]) * 0.5


@jit
def tanh(x, out, n, W):
    sh, ch, inv = W[T_J + 3], W[T_J + 4], W[T_J + 5]
    sinh(x, sh, n, W)
    cosh(x, ch, n, W)
    power(ch, -1.0, inv, n, W)
    mul(sh, inv, out, n)


@jit
def power_jet(x, e, out, n, W):
    """x**e with both jets: exp(e·log x), as jets.py."""
    lg, prod = W[T_J + 4], W[T_J + 5]
    log(x, lg, n, W)
    mul(e, lg, prod, n)
    exp(prod, out, n, W)
