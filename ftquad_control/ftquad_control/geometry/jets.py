"""Taylor-mode automatic differentiation (univariate jets) for the path functions.

A :class:`Jet` holds the truncated Taylor expansion of a quantity along time,

    q(t0 + h) = c[0] + c[1] h + c[2] h**2 + ... + c[K] h**K + O(h**(K+1)),

so ``c[k] = q^(k)(t0) / k!``.  Arithmetic and the elementary functions propagate the
coefficients exactly (recurrences from Griewank & Walther, *Evaluating Derivatives*,
ch. 13), which gives the time derivatives of ``s(y(t))`` and ``varpi(y(t))`` up to 4th order
without symbolic work per step and without finite differences.

Coefficients are numpy arrays with any batch shape; ``c.shape == (K+1, *batch)``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np

__all__ = [
    "Jet",
    "as_jet",
    "sin",
    "cos",
    "tan",
    "exp",
    "log",
    "sqrt",
    "atan",
    "sinh",
    "cosh",
    "tanh",
    "JET_FUNCTIONS",
]


_FACTORIALS = np.array([math.factorial(k) for k in range(21)], dtype=float)


class Jet:
    """Truncated Taylor series with coefficient array ``c`` of shape ``(K+1, *batch)``."""

    __slots__ = ("c",)
    __array_priority__ = 1000  # numpy scalars on the left defer to our reflected operators

    def __init__(self, coefficients: np.ndarray):
        self.c = coefficients

    # --- construction -------------------------------------------------------------------
    @classmethod
    def constant(cls, value, order: int) -> Jet:
        value = np.asarray(value, dtype=float)
        c = np.zeros((order + 1,) + value.shape)
        c[0] = value
        return cls(c)

    @classmethod
    def from_derivatives(cls, derivatives: Sequence[np.ndarray]) -> Jet:
        """Jet from ``[q, q', q'', ...]`` (derivatives, not Taylor coefficients)."""
        c = np.array(derivatives, dtype=float)
        c /= _FACTORIALS[: c.shape[0]].reshape((-1,) + (1,) * (c.ndim - 1))
        return cls(c)

    @property
    def order(self) -> int:
        return self.c.shape[0] - 1

    @property
    def value(self) -> np.ndarray:
        return self.c[0]

    def derivatives(self) -> np.ndarray:
        """``[q, q', ..., q^(K)]`` stacked along axis 0."""
        return self.c * _FACTORIALS[: self.c.shape[0]].reshape((-1,) + (1,) * (self.c.ndim - 1))

    def time_derivative(self) -> Jet:
        """Jet of dq/dt, one order lower."""
        k = np.arange(1, self.order + 1, dtype=float).reshape((-1,) + (1,) * (self.c.ndim - 1))
        return Jet(self.c[1:] * k)

    def __getitem__(self, index) -> Jet:
        if not isinstance(index, tuple):
            index = (index,)
        return Jet(self.c[(slice(None),) + index])

    def __repr__(self) -> str:
        return f"Jet(order={self.order}, batch={self.c.shape[1:]})"

    # --- arithmetic ---------------------------------------------------------------------
    def _coerce(self, other) -> Jet:
        if isinstance(other, Jet):
            return other
        return Jet.constant(other, self.order)

    def __add__(self, other):
        if isinstance(other, Jet):
            a, b = _aligned(self.c, other.c)
            return Jet(a + b)
        c, other = _with_constant(self.c, other)
        c[0] = c[0] + other
        return Jet(c)

    __radd__ = __add__

    def __neg__(self):
        return Jet(-self.c)

    def __pos__(self):
        return self

    def __sub__(self, other):
        if isinstance(other, Jet):
            a, b = _aligned(self.c, other.c)
            return Jet(a - b)
        c, other = _with_constant(self.c, other)
        c[0] = c[0] - other
        return Jet(c)

    def __rsub__(self, other):
        c, other = _with_constant(-self.c, other)
        c[0] = c[0] + other
        return Jet(c)

    def __mul__(self, other):
        if not isinstance(other, Jet):
            other = np.asarray(other, dtype=float)
            return Jet(_lift(self.c, other.ndim) * other)
        return Jet(_cauchy(self.c, other.c))

    __rmul__ = __mul__

    def __truediv__(self, other):
        if not isinstance(other, Jet):
            other = np.asarray(other, dtype=float)
            return Jet(_lift(self.c, other.ndim) / other)
        return self * _power(other, -1.0)

    def __rtruediv__(self, other):
        return _power(self, -1.0) * np.asarray(other, dtype=float)

    def __pow__(self, exponent):
        if isinstance(exponent, Jet):
            return exp(exponent * log(self))
        e = float(exponent)
        if e.is_integer() and 0 <= e <= 4:
            n = int(e)
            if n == 0:
                return Jet.constant(np.ones(self.c.shape[1:]), self.order)
            result = self
            for _ in range(n - 1):
                result = result * self
            return result
        return _power(self, e)

    def __rpow__(self, base):
        return exp(self * math.log(float(base)))


def as_jet(value, order: int) -> Jet:
    return value if isinstance(value, Jet) else Jet.constant(value, order)


@functools.lru_cache(maxsize=8)
def _cauchy_tensor(order: int) -> np.ndarray:
    """T[k, i, j] = 1 where i + j = k, so that (ab)_k = Σ_ij T[k, i, j] a_i b_j."""
    n = order + 1
    tensor = np.zeros((n, n, n))
    for i in range(n):
        for j in range(n - i):
            tensor[i + j, i, j] = 1.0
    return tensor


def _lift(c: np.ndarray, batch_ndim: int) -> np.ndarray:
    """Coefficients (K+1, *batch) with singleton batch axes inserted after the coefficient axis so
    that the batch has at least ``batch_ndim`` dimensions (numpy aligns the rest from the right)."""
    missing = batch_ndim - (c.ndim - 1)
    return c.reshape((c.shape[0],) + (1,) * missing + c.shape[1:]) if missing > 0 else c


def _aligned(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ndim = max(a.ndim, b.ndim) - 1
    return _lift(a, ndim), _lift(b, ndim)


def _with_constant(c: np.ndarray, other) -> tuple[np.ndarray, np.ndarray]:
    """A writable copy of c broadcast against a constant's shape, and the constant as an array."""
    other = np.asarray(other, dtype=float)
    c = _lift(c, other.ndim)
    shape = (c.shape[0],) + np.broadcast_shapes(c.shape[1:], other.shape)
    return np.broadcast_to(c, shape).copy(), other


def _cauchy(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Truncated product of two coefficient arrays (K+1, *batch)."""
    a, b = _aligned(a, b)
    return np.einsum("kij,i...,j...->k...", _cauchy_tensor(a.shape[0] - 1), a, b)


def _compose(x: Jet, taylor: Sequence[np.ndarray]) -> Jet:
    """g(x(t)) from g's Taylor coefficients at x0: taylor[k] = g⁽ᵏ⁾(x0)/k!.

    With δ = x − x0 (no constant term), g(x) = Σ_k taylor[k] δᵏ and δᵏ has no terms below tᵏ, so
    the sum stops at the jet's order. This one rule serves every elementary function.
    """
    K = x.order
    delta = x.c.copy()
    delta[0] = 0.0
    out = np.zeros_like(delta)
    out[0] = taylor[0]
    power = delta
    for k in range(1, K + 1):
        out = out + taylor[k] * power
        if k < K:
            power = _cauchy(power, delta)
    return Jet(out)


def _power(x: Jet, e: float) -> Jet:
    x0 = x.c[0]
    coef = []
    binom = 1.0
    for k in range(x.order + 1):
        coef.append(binom * x0 ** (e - k))
        binom *= (e - k) / (k + 1)
    return _compose(x, coef)


def _integrate(derivative_jet_c: np.ndarray, value0: np.ndarray) -> np.ndarray:
    """Coefficients of h from h(t0) and the coefficients of h' (one order lower)."""
    K = derivative_jet_c.shape[0]
    out = np.empty((K + 1,) + value0.shape)
    out[0] = value0
    for k in range(1, K + 1):
        out[k] = derivative_jet_c[k - 1] / k
    return out


def _sin_cos_taylor(x0: np.ndarray, order: int) -> tuple[list, list]:
    s, c = np.sin(x0), np.cos(x0)
    cycle_sin = [s, c, -s, -c]
    cycle_cos = [c, -s, -c, s]
    ts = [cycle_sin[k % 4] / math.factorial(k) for k in range(order + 1)]
    tc = [cycle_cos[k % 4] / math.factorial(k) for k in range(order + 1)]
    return ts, tc


def sin(x):
    if not isinstance(x, Jet):
        return np.sin(x)
    return _compose(x, _sin_cos_taylor(x.c[0], x.order)[0])


def cos(x):
    if not isinstance(x, Jet):
        return np.cos(x)
    return _compose(x, _sin_cos_taylor(x.c[0], x.order)[1])


def tan(x):
    if not isinstance(x, Jet):
        return np.tan(x)
    return sin(x) / cos(x)


def exp(x):
    if not isinstance(x, Jet):
        return np.exp(x)
    e0 = np.exp(x.c[0])
    return _compose(x, [e0 / math.factorial(k) for k in range(x.order + 1)])


def log(x):
    if not isinstance(x, Jet):
        return np.log(x)
    x0 = x.c[0]
    coef = [np.log(x0)] + [(-1.0) ** (k + 1) / (k * x0**k) for k in range(1, x.order + 1)]
    return _compose(x, coef)


def sqrt(x):
    if not isinstance(x, Jet):
        return np.sqrt(x)
    return _power(x, 0.5)


def atan(x):
    if not isinstance(x, Jet):
        return np.arctan(x)
    dx = x.time_derivative()
    lower = Jet(x.c[:-1])
    deriv = dx / (1.0 + lower * lower)
    return Jet(_integrate(deriv.c, np.arctan(x.c[0])))


def sinh(x):
    if not isinstance(x, Jet):
        return np.sinh(x)
    return (exp(x) - exp(-x)) * 0.5


def cosh(x):
    if not isinstance(x, Jet):
        return np.cosh(x)
    return (exp(x) + exp(-x)) * 0.5


def tanh(x):
    if not isinstance(x, Jet):
        return np.tanh(x)
    return sinh(x) / cosh(x)


#: Names usable in path expressions, mapped to functions that accept floats, arrays or jets.
JET_FUNCTIONS = {
    "sin": sin,
    "cos": cos,
    "tan": tan,
    "exp": exp,
    "log": log,
    "sqrt": sqrt,
    "atan": atan,
    "sinh": sinh,
    "cosh": cosh,
    "tanh": tanh,
}
