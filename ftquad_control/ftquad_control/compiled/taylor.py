"""Taylor-mode arithmetic on fixed-size coefficient arrays, compiled.

The same truncated series as :mod:`ftquad_control.geometry.jets`, for one state: a jet is a 1-D array ``c``
with ``c[k] = q⁽ᵏ⁾/k!`` for k < n (n = order + 1 ≤ :data:`MAX_COEFFS`). Every function writes its
result into ``out`` (which must not alias an input) and allocates nothing.

jets.py composes each elementary function with its Taylor coefficients (several Cauchy products per
call); here the standard recurrences give the same coefficients in one pass of n²/2 products
(Griewank & Walther, *Evaluating Derivatives*, 2nd ed., Table 13.2): from v′ = f′(u) u′,

    exp:   v_k = (1/k) Σ_{j=1..k} j u_j v_{k−j}
    sin/cos (together):  s_k = (1/k) Σ j u_j c_{k−j},  c_k = −(1/k) Σ j u_j s_{k−j}
    sinh/cosh (together): the same without the minus sign
    power u^r:  v_k = 1/(k u_0) Σ_{j=1..k} (r j − k + j) u_j v_{k−j}
    log:   v_k = (u_k − (1/k) Σ_{j=1..k−1} j v_j u_{k−j}) / u_0
    a / b: w_k = (a_k − Σ_{j=1..k} b_j w_{k−j}) / b_0

tan and tanh are quotients, atan integrates u′/(1 + u²), as in jets.py. The results agree with the
reference to rounding.
"""

from __future__ import annotations

import math

from ._numba import kernel

__all__ = ["MAX_COEFFS", "FACTORIALS"]

#: Coefficients per jet: orders 0..5 (the σ derivative table needs σ⁽⁵⁾).
MAX_COEFFS = 6
FACTORIALS = tuple(float(math.factorial(k)) for k in range(MAX_COEFFS))  # a tuple: a compile-time constant


@kernel
def mul(a, b, out, n):
    """out = a·b truncated to n coefficients (Cauchy product)."""
    for k in range(n):
        acc = 0.0
        for i in range(k + 1):
            acc += a[i] * b[k - i]
        out[k] = acc


@kernel
def div(a, b, out, n):
    """out = a / b."""
    inv0 = 1.0 / b[0]
    for k in range(n):
        acc = a[k]
        for j in range(1, k + 1):
            acc -= b[j] * out[k - j]
        out[k] = acc * inv0


@kernel
def sincos(u, s, c, n):
    """s = sin u and c = cos u together (one sin/cos evaluation)."""
    s[0] = math.sin(u[0])
    c[0] = math.cos(u[0])
    for k in range(1, n):
        acc_s = 0.0
        acc_c = 0.0
        for j in range(1, k + 1):
            ju = j * u[j]
            acc_s += ju * c[k - j]
            acc_c += ju * s[k - j]
        s[k] = acc_s / k
        c[k] = -acc_c / k


@kernel
def sinhcosh(u, sh, ch, n):
    """sh = sinh u and ch = cosh u together."""
    sh[0] = math.sinh(u[0])
    ch[0] = math.cosh(u[0])
    for k in range(1, n):
        acc_s = 0.0
        acc_c = 0.0
        for j in range(1, k + 1):
            ju = j * u[j]
            acc_s += ju * ch[k - j]
            acc_c += ju * sh[k - j]
        sh[k] = acc_s / k
        ch[k] = acc_c / k


@kernel
def exp(u, out, n):
    out[0] = math.exp(u[0])
    for k in range(1, n):
        acc = 0.0
        for j in range(1, k + 1):
            acc += j * u[j] * out[k - j]
        out[k] = acc / k


@kernel
def log(u, out, n):
    u0 = u[0]
    out[0] = math.log(u0) if u0 > 0 else (-math.inf if u0 == 0 else math.nan)
    for k in range(1, n):
        acc = 0.0
        for j in range(1, k):
            acc += j * out[j] * u[k - j]
        out[k] = (u[k] - acc / k) / u0


@kernel
def power(u, r, out, n):
    """u**r for a real exponent r."""
    u0 = u[0]
    out[0] = u0**r
    for k in range(1, n):
        acc = 0.0
        for j in range(1, k + 1):
            acc += (r * j - k + j) * u[j] * out[k - j]
        out[k] = acc / (k * u0)


@kernel
def power_int(u, e, out, n, tmp):
    """u**e for e = 0..4 by repeated products (as jets.py does for small integer exponents)."""
    for k in range(n):
        out[k] = 0.0
    if e == 0:
        out[0] = 1.0
        return
    for k in range(n):
        out[k] = u[k]
    for _ in range(e - 1):
        mul(out, u, tmp, n)
        for k in range(n):
            out[k] = tmp[k]


@kernel
def atan(u, out, n, du, den):
    """atan by integrating u′/(1 + u²) (one order lower); du, den: (n,) temporaries."""
    m = n - 1
    for k in range(m):
        du[k] = u[k + 1] * (k + 1)
    mul(u, u, den, m)
    den[0] += 1.0
    out[0] = math.atan(u[0])
    # out[1:] holds the quotient du/den (order m − 1), then is integrated in place
    for k in range(m):
        acc = du[k]
        for j in range(1, k + 1):
            acc -= den[j] * out[1 + k - j]
        out[1 + k] = acc / den[0]
    for k in range(1, n):
        out[k] = out[k] / k
