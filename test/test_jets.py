"""Taylor-mode jets against sympy's symbolic derivatives.

Every case composes the jet operations on random polynomials a(t), b(t), c(t) (b kept positive),
and compares the jet's derivatives d^k/dt^k (k ≤ 4) at a batch of expansion points t0 with
sympy's symbolic derivatives of the same composition, rtol 1e-10. The input jets are built from
sympy's own Taylor coefficients of the polynomials, so nothing of the jet module is reused on the
reference side.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp
from ftquad_control.geometry import jets
from ftquad_control.geometry.jets import Jet

T = sp.Symbol("t", real=True)
ORDER = 4
RTOL = 1e-10


def random_polynomials(seed: int):
    """Random cubics a, c and b in t (b = 1.2 + (quadratic)² > 0) and 5 expansion points t0 ∈ [−0.5, 0.5]."""
    rng = np.random.default_rng(seed)

    def poly(scale, degree=3):
        coeffs = [sp.Float(float(v)) for v in rng.uniform(-1, 1, degree + 1) * scale]
        return sp.expand(sum(cf * T**k for k, cf in enumerate(coeffs)))

    a = poly(0.8)
    b = sp.expand(sp.Rational(6, 5) + poly(0.7, 2) ** 2)
    c = poly(1.0)
    t0 = rng.uniform(-0.5, 0.5, 5)
    return a, b, c, t0


def sympy_derivatives(expr: sp.Expr, t0: np.ndarray, order: int = ORDER) -> np.ndarray:
    """[p(t0), p'(t0), ..., p^(order)(t0)] by symbolic differentiation (one lambdify, with cse)."""
    ds = [expr]
    for _ in range(order):
        ds.append(sp.diff(ds[-1], T))
    fn = sp.lambdify(T, ds, "numpy", cse=True)
    t0 = np.asarray(t0, dtype=float)
    return np.stack([np.broadcast_to(np.asarray(v, dtype=float), t0.shape) for v in fn(t0)])


def jet_of(poly: sp.Expr, t0: np.ndarray, order: int = ORDER) -> Jet:
    """Jet of a polynomial at t0: Taylor coefficients c_k = Σ_j a_j C(j, k) t0^(j−k) (binomial shift)."""
    a = [float(v) for v in reversed(sp.Poly(poly, T).all_coeffs())]
    t0 = np.asarray(t0, dtype=float)
    c = np.zeros((order + 1,) + t0.shape)
    for k in range(order + 1):
        for j in range(k, len(a)):
            c[k] += a[j] * math.comb(j, k) * t0 ** (j - k)
    return Jet(c)


def check(build, seed: int, order: int = ORDER):
    """``build(ns, a, b, c)`` written once, evaluated with ns = sympy and ns = the jet module."""
    a, b, c, t0 = random_polynomials(seed)
    ref = sympy_derivatives(build(sp, a, b, c), t0, order)
    got = build(jets, jet_of(a, t0, order), jet_of(b, t0, order), jet_of(c, t0, order))
    assert isinstance(got, Jet)
    assert got.c.shape == (order + 1,) + t0.shape
    deriv = got.derivatives()
    for k in range(order + 1):
        scale = float(np.max(np.abs(ref[k])))
        np.testing.assert_allclose(deriv[k], ref[k], rtol=RTOL, atol=1e-13 * max(scale, 1.0), err_msg=f"order {k}")


ELEMENTARY = {
    "sin": lambda ns, a, b, c: ns.sin(a),
    "cos": lambda ns, a, b, c: ns.cos(a),
    "tan": lambda ns, a, b, c: ns.tan(a * 0.5),
    "exp": lambda ns, a, b, c: ns.exp(a),
    "log": lambda ns, a, b, c: ns.log(b),
    "sqrt": lambda ns, a, b, c: ns.sqrt(b),
    "atan": lambda ns, a, b, c: ns.atan(c),
    "sinh": lambda ns, a, b, c: ns.sinh(c),
    "cosh": lambda ns, a, b, c: ns.cosh(c),
    "tanh": lambda ns, a, b, c: ns.tanh(c),
}


@pytest.mark.parametrize("seed", [1, 2])
@pytest.mark.parametrize("name", sorted(ELEMENTARY))
def test_elementary_function(name, seed):
    check(ELEMENTARY[name], seed)


@pytest.mark.parametrize("name", sorted(ELEMENTARY))
def test_elementary_function_of_composite(name):
    """Each function applied to a non-polynomial inner jet (so every coefficient of δ matters)."""
    fn = ELEMENTARY[name]

    def build(ns, a, b, c):
        inner_b = b + 0.3 * ns.sin(a) ** 2  # positive
        inner_a = 0.7 * ns.sin(a + c * 0.3)
        return fn(ns, inner_a, inner_b, inner_a * 1.3)

    check(build, 11)


@pytest.mark.parametrize("exponent", [0, 1, 2, 3, 4, 5, 7])
def test_integer_powers(exponent):
    check(lambda ns, a, b, c: c**exponent, 4)


@pytest.mark.parametrize("exponent", [-1, -2, -3, -5])
def test_negative_integer_powers(exponent):
    # c changes sign over the polynomials but is non-zero at the t0 drawn (checked)
    a, b, c, t0 = random_polynomials(5)
    assert np.all(np.abs(sp.lambdify(T, c)(t0)) > 1e-2)
    check(lambda ns, a, b, c: c**exponent, 5)
    check(lambda ns, a, b, c: b**exponent, 5)


@pytest.mark.parametrize("exponent", [0.5, 1.5, -0.5, 1 / 3, 2.5, -1.25])
def test_fractional_powers(exponent):
    e = sp.Rational(exponent).limit_denominator(1000)
    assert float(e) == pytest.approx(exponent, rel=1e-15)

    def build(ns, a, b, c):
        return b ** (e if ns is sp else exponent)

    check(build, 6)


@pytest.mark.parametrize("seed", [7])
def test_arithmetic(seed):
    check(lambda ns, a, b, c: a * b * c, seed)
    check(lambda ns, a, b, c: a / b, seed)
    check(lambda ns, a, b, c: (a + c) / (b * b), seed)
    check(lambda ns, a, b, c: 3.0 / b - a / 4.0 + 2.5 * c - 1.5, seed)
    check(lambda ns, a, b, c: 2.0 - a + (-c) + (+b), seed)


def test_numpy_scalars_on_the_left():
    check(lambda ns, a, b, c: np.float64(2.5) * a + np.float64(1.0) - c / np.float64(3.0) + np.float64(2.0) / b, 9)


def test_jet_power_of_jet_and_constant_base():
    check(lambda ns, a, b, c: b**a, 10)
    check(lambda ns, a, b, c: 2.0**c, 10)


def test_deep_composition():
    def build(ns, a, b, c):
        return ns.sqrt(1 + ns.tanh(a) ** 2) * ns.exp(-c * c) / (2 + ns.cos(b)) + ns.atan(a * c) * ns.log(b) ** 3

    check(build, 12)


def test_higher_order_jets():
    """The recurrences are not special to order 4 (order 6)."""
    check(lambda ns, a, b, c: ns.sin(a) * ns.sqrt(b), 13, order=6)
    check(lambda ns, a, b, c: ns.atan(c) + ns.log(b) * ns.tanh(a), 13, order=6)


def test_batch_shapes_broadcast():
    """Jets of batch (3, 1) and (1, 4) combine to batch (3, 4), each entry as if computed alone."""
    a, b, c, _ = random_polynomials(14)
    t_rows = np.array([-0.4, 0.1, 0.35]).reshape(3, 1)
    t_cols = np.array([-0.2, 0.0, 0.2, 0.45]).reshape(1, 4)
    ja, jb = jet_of(a, t_rows), jet_of(b, t_cols)
    # the binomial-shift jets agree with sympy's derivatives
    np.testing.assert_allclose(ja.derivatives(), sympy_derivatives(a, t_rows), rtol=1e-13, atol=1e-14)
    results = {
        "mul": ja * jb,
        "add": ja + jb,
        "div": ja / jb,
        "compose": jets.sin(ja * jb) + jets.sqrt(jb) * jets.exp(ja),
    }
    for name, res in results.items():
        assert res.c.shape == (ORDER + 1, 3, 4), name
    for i in range(3):
        for j in range(4):
            sa, sb = jet_of(a, t_rows[i]), jet_of(b, t_cols[0, j : j + 1])
            single = {
                "mul": sa * sb,
                "add": sa + sb,
                "div": sa / sb,
                "compose": jets.sin(sa * sb) + jets.sqrt(sb) * jets.exp(sa),
            }
            for name, res in results.items():
                np.testing.assert_allclose(res.c[:, i, j], single[name].c[:, 0], rtol=1e-14, atol=0, err_msg=name)
    # and against sympy for a product of two different expansion points
    ref_rows = sympy_derivatives(a, t_rows)
    ref_cols = sympy_derivatives(b, t_cols)
    # Leibniz rule for the product of functions of the same t (shifted expansion points):
    prod = results["mul"].derivatives()
    for k in range(ORDER + 1):
        leibniz = sum(math.comb(k, i) * ref_rows[i] * ref_cols[k - i] for i in range(k + 1))
        np.testing.assert_allclose(prod[k], leibniz, rtol=1e-12)


@pytest.mark.parametrize(
    "op",
    [
        pytest.param(lambda j, arr: j * arr, id="jet*array"),
        pytest.param(lambda j, arr: arr * j, id="array*jet"),
        pytest.param(lambda j, arr: j + arr, id="jet+array"),
        pytest.param(lambda j, arr: j - arr, id="jet-array"),
        pytest.param(lambda j, arr: j / arr, id="jet/array"),
    ],
)
def test_constant_array_operand_broadcasts_with_batch(op):
    """A constant array of shape (5, 4) combined with a jet of batch (4,) acts on every coefficient
    alike and gives batch (5, 4)."""
    a, b, c, _ = random_polynomials(15)
    t0 = np.array([-0.3, -0.1, 0.2, 0.4])
    j = jet_of(b, t0)
    arr = np.arange(1.0, 21.0).reshape(5, 4)
    res = op(j, arr)
    expected = op(Jet(np.broadcast_to(j.c[:, None, :], (ORDER + 1, 5, 4)).copy()), arr)  # same-batch operand
    assert res.c.shape == (ORDER + 1, 5, 4)
    np.testing.assert_allclose(res.c, expected.c, rtol=1e-15)


def test_from_derivatives_round_trip_and_time_derivative():
    a, b, c, t0 = random_polynomials(16)
    ref = sympy_derivatives(a, t0, 5)
    jet = Jet.from_derivatives(list(ref))
    np.testing.assert_allclose(jet.c, jet_of(a, t0, 5).c, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(jet.derivatives(), ref, rtol=1e-14)
    np.testing.assert_allclose(jet.time_derivative().derivatives(), ref[1:], rtol=1e-14)
    assert jet.order == 5 and jet[1:3].c.shape == (6, 2)


def test_functions_accept_plain_numbers():
    x = np.array([0.3, 1.1])
    for name in ELEMENTARY:
        fn = getattr(jets, name)
        expected = {"atan": np.arctan}.get(name, getattr(np, name, None))
        np.testing.assert_allclose(fn(x), expected(x), rtol=1e-15)
