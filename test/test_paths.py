"""Paths: exact time derivatives vs finite differences of independent computations, arc length,
wrapping of closed curves, derived s, and the global projection.

References: s written from each path's definition (conftest), the closest point by scipy
(bounded minimize_scalar, polished with brentq on σ′·(y − σ) = 0), arc length in closed form or by
scipy.integrate.quad of |σ′|.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp
from conftest import LAM, RefPath, Y, project_path, ref_path
from ftquad_control.geometry.jets import Jet
from ftquad_control.geometry.paths import path_from_params
from scipy.integrate import quad

T = sp.Symbol("t", real=True)

#: Non-constant speed, s derived from σ (no s given): |σ′| = √(1 + λ²/4).
PARABOLA = {"path.type": "expression", "path.sigma": ["lam", "lam**2/4", "0"], "path.lambda_min": -20.0,
            "path.lambda_max": 20.0}


def parabola_ref() -> RefPath:
    return RefPath(name="parabola", params=PARABOLA, sigma=[LAM, LAM**2 / 4, sp.Integer(0)], s=None, arc=None,
                   pi_closed=None, closed=False, period=None, lam_box=(-2.0, 2.0), curvature_radius=2.0)


def trajectory(ref: RefPath, lam0: float, rate: float = 0.35, wobble: float = 0.08):
    """A smooth y(t) through the tube: σ(λ0 + rate t) plus a small wobble, sympy in T."""
    lam_t = lam0 + rate * T
    base = [e.subs(LAM, lam_t) for e in ref.sigma]
    off = [wobble * sp.sin(1.3 * T + 0.2), wobble * sp.cos(0.7 * T) - wobble / 2, wobble * sp.sin(2.1 * T - 0.5)]
    return [base[i] + off[i] for i in range(3)]


def jets_at(y_t, t0: float, order: int = 4) -> list[Jet]:
    out = []
    for comp in y_t:
        c, d = [], comp
        for k in range(order + 1):
            c.append(float(d.subs(T, t0)) / math.factorial(k))
            d = sp.diff(d, T)
        out.append(Jet(np.array(c)[:, None]))
    return out


def static_jets(points: np.ndarray, order: int = 1) -> list[Jet]:
    """Order-``order`` jets of motionless positions, points shape (n, 3)."""
    points = np.atleast_2d(points)
    out = []
    for i in range(3):
        c = np.zeros((order + 1, points.shape[0]))
        c[0] = points[:, i]
        out.append(Jet(c))
    return out


def stencil(values: np.ndarray, h: float) -> tuple[float, float]:
    """5-point central differences: f′ (error h⁴ f⁽⁵⁾/30) and f″ (error h⁴ f⁽⁶⁾/90)."""
    fm2, fm1, f0, fp1, fp2 = values
    d1 = (-fp2 + 8 * fp1 - 8 * fm1 + fm2) / (12 * h)
    d2 = (-fp2 + 16 * fp1 - 30 * f0 + 16 * fm1 - fm2) / (12 * h * h)
    return d1, d2


# FD tolerance: with h = 0.01 the truncation error is ≈ h⁴/30 · |f⁽⁵⁾| ≲ 1e-8 for these smooth,
# O(1)-derivative signals; round-off of the references (λ* to ~1e-15 by brentq, quad to 1e-13) is
# amplified by ≤ 6/h² ≈ 6e4 in f″, i.e. ≲ 1e-8. 1e-6 leaves a wide margin yet catches any error
# in the exact derivatives larger than a millionth.
H = 0.01
FD_TOL = 1e-6


@pytest.mark.parametrize(
    "name",
    ["paper_curve", "line", "circle", "helix",
     "parabola"],
)
def test_time_derivatives_vs_finite_differences(name):
    ref = parabola_ref() if name == "parabola" else ref_path(name)
    path = path_from_params(PARABOLA) if name == "parabola" else project_path(name)
    s_fns = None if ref.s is None else [sp.lambdify(Y, e, "numpy") for e in ref.s]
    rng = np.random.default_rng(7)
    for lam0 in rng.uniform(*ref.lam_box, 3):
        if ref.closed:  # keep the five samples away from the wrap at λ = 0
            lam0 = 0.2 * ref.period + 0.25 * lam0
        y_t = trajectory(ref, lam0)
        y_fn = sp.lambdify(T, y_t, "numpy")
        t0 = 0.3
        ev = path.evaluate(jets_at(y_t, t0), lam_guess=None)
        pis, ss, lam_prev = [], [], lam0 + 0.35 * t0
        for m in (-2, -1, 0, 1, 2):
            y = np.array(y_fn(t0 + m * H), dtype=float)
            lam_star = ref.closest_lambda(y, lam_prev)
            pis.append(ref.arc_length(lam_star))
            if s_fns is not None:
                ss.append([f(*y) for f in s_fns])
        if ref.closed:
            pis = np.unwrap(np.array(pis), period=ref.period)
            assert 0 <= ev.pi[0, 0] < ref.period
            assert ev.pi[0, 0] == pytest.approx(pis[2] % ref.period, abs=1e-10)
        else:
            assert ev.pi[0, 0] == pytest.approx(pis[2], abs=1e-10)
        d1, d2 = stencil(np.asarray(pis), H)
        assert ev.pi[1, 0] == pytest.approx(d1, rel=FD_TOL, abs=FD_TOL)
        assert ev.pi[2, 0] == pytest.approx(d2, rel=FD_TOL, abs=FD_TOL)
        if s_fns is not None:
            ss = np.array(ss)
            for j in range(2):
                assert ev.s[j, 0, 0] == pytest.approx(ss[2, j], abs=1e-12)
                d1, d2 = stencil(ss[:, j], H)
                assert ev.s[j, 1, 0] == pytest.approx(d1, rel=FD_TOL, abs=FD_TOL)
                assert ev.s[j, 2, 0] == pytest.approx(d2, rel=FD_TOL, abs=FD_TOL)


def test_derived_s_time_derivatives_are_those_of_its_values():
    """s derived from σ: the exact first/second time derivatives match finite differences of the
    path's own s values, and |s| equals the distance to the scipy closest point (the normal frame
    is orthonormal), with s2 = ±y3 for this planar curve (its second normal is vertical)."""
    ref, path = parabola_ref(), path_from_params(PARABOLA)
    y_t = trajectory(ref, 0.7)
    y_fn = sp.lambdify(T, y_t, "numpy")
    t0 = 0.3
    ev = path.evaluate(jets_at(y_t, t0))
    values = []
    for m in (-2, -1, 0, 1, 2):
        y = np.array(y_fn(t0 + m * H), dtype=float)
        e = path.evaluate(static_jets(y))
        values.append(e.s[:, 0, 0])
        lam_star = ref.closest_lambda(y, 0.7 + 0.35 * (t0 + m * H))
        dist = np.linalg.norm(y - ref.sigma_np(lam_star))
        assert np.linalg.norm(e.s[:, 0, 0]) == pytest.approx(dist, rel=1e-10)
        assert abs(e.s[1, 0, 0]) == pytest.approx(abs(y[2]), rel=1e-10)
        assert e.distance[0] == pytest.approx(dist, rel=1e-10)
    values = np.array(values)
    for j in range(2):
        d1, d2 = stencil(values[:, j], H)
        assert ev.s[j, 1, 0] == pytest.approx(d1, rel=FD_TOL, abs=FD_TOL)
        assert ev.s[j, 2, 0] == pytest.approx(d2, rel=FD_TOL, abs=FD_TOL)


@pytest.mark.parametrize("name", ["paper_curve", "helix", "parabola"])
def test_tangential_output_on_the_curve_is_arc_length(name):
    """ϖ(σ(λ)) = ∫_0^λ |σ′|: √2 λ (paper curve), √(R² + C²) λ (helix), quad (parabola)."""
    ref = parabola_ref() if name == "parabola" else ref_path(name)
    path = path_from_params(PARABOLA) if name == "parabola" else project_path(name)
    lams = np.array([-4.3, -1.0, 0.0, 0.37, 2.9, 7.5])
    pts = ref.sigma_np(lams)  # (n, 3)
    lam_code = path.project(pts.T)
    np.testing.assert_allclose(lam_code, lams, atol=1e-9)
    expected = np.array([quad(ref.speed, 0.0, lam, epsabs=1e-13, epsrel=1e-13)[0] for lam in lams])
    if ref.arc is not None:  # the closed form agrees with quadrature, and with the code
        np.testing.assert_allclose([ref.arc_length(v) for v in lams], expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(path.arc_length(lam_code), expected, rtol=1e-10, atol=1e-10)
    ev = path.evaluate(static_jets(pts))
    np.testing.assert_allclose(ev.pi[0], expected, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(ev.distance, 0, atol=1e-9)
    np.testing.assert_allclose(ev.tube_margin, 1, atol=1e-8)


def test_circle_wraps():
    ref, path = ref_path("circle"), project_path("circle")
    L = ref.period
    assert path.closed and path.period == pytest.approx(L, rel=1e-14)
    assert path.length == pytest.approx(L, rel=1e-12)
    lams = np.array([-2.5 * L + 0.1, -0.3, 1e-6, 1.0, L - 1e-3, 1.7 * L, 3.2 * L])
    pts = ref.sigma_np(lams).T
    lam_code = path.project(pts)
    assert np.all((lam_code >= 0) & (lam_code < L))
    expected = np.mod(lams, L)
    # λ* and λ* ± L are the same point: compare on the circle
    gap = np.abs(lam_code - expected)
    np.testing.assert_allclose(np.minimum(gap, L - gap), 0, atol=1e-9)
    ev = path.evaluate(static_jets(pts.T))
    assert np.all((ev.pi[0] >= 0) & (ev.pi[0] < L))
    np.testing.assert_allclose(ev.pi[0], lam_code, rtol=0, atol=1e-12)  # unit speed: π = λ*
    # a warm start one period off gives the same wrapped answer
    again = path.project(pts, lam_guess=lam_code + L)
    gap = np.abs(again - lam_code)
    np.testing.assert_allclose(np.minimum(gap, L - gap), 0, atol=1e-9)


def test_wrap_point_itself_maps_into_half_open_interval():
    ref, path = ref_path("circle"), project_path("circle")
    L = ref.period
    pts = ref.sigma_np(np.array([0.0, L, 2 * L, -L])).T
    lam = path.project(pts)
    assert np.all((lam >= 0) & (lam < L)), lam
    ev = path.evaluate(static_jets(pts.T))
    assert np.all((ev.pi[0] >= 0) & (ev.pi[0] < L)), ev.pi[0]


def test_order_zero_jets_on_non_constant_speed_path():
    path = path_from_params(PARABOLA)
    y = np.array([[0.5, 0.1, 0.05]])
    ev = path.evaluate(static_jets(y, order=0))
    assert ev.pi.shape == (1, 1)
    lam = parabola_ref().closest_lambda(y[0], 0.5)
    assert ev.pi[0, 0] == pytest.approx(parabola_ref().arc_length(lam), rel=1e-10)


ELLIPSE = {"path.type": "expression", "path.sigma": ["2*cos(lam)", "sin(lam)", "-1"], "path.closed": True,
           "path.period": 2 * math.pi}


def test_closed_expression_path_wraps_with_non_constant_speed():
    path = path_from_params(ELLIPSE)

    def speed(lam):
        return math.hypot(2 * math.sin(lam), math.cos(lam))

    perimeter = quad(speed, 0, 2 * math.pi, epsabs=1e-13, epsrel=1e-13)[0]
    assert path.length == pytest.approx(perimeter, rel=1e-10)
    for lam in (0.4, 2.0, 5.9, 0.4 + 2 * math.pi, 2.0 - 4 * math.pi):
        y = np.array([2 * math.cos(lam), math.sin(lam), -1.0])
        ev = path.evaluate(static_jets(y))
        expected = quad(speed, 0, lam % (2 * math.pi), epsabs=1e-13, epsrel=1e-13)[0]
        assert 0 <= ev.pi[0, 0] < perimeter
        assert ev.pi[0, 0] == pytest.approx(expected, rel=1e-10, abs=1e-10)


@pytest.mark.parametrize("params", [PARABOLA, ELLIPSE], ids=["parabola", "ellipse"])
def test_derived_s_vanishes_on_curve_with_rank_two(params):
    path = path_from_params(params)
    assert path.s_expr is None
    lams = np.linspace(-1.5, 5.5, 9) if params is PARABOLA else np.linspace(0, 6.2, 9)
    pts = path.sample(lams)
    tangents = np.array([[1.0, lam / 2, 0.0] if params is PARABOLA else [-2 * math.sin(lam), math.cos(lam), 0.0]
                         for lam in lams])
    ev = path.evaluate(static_jets(pts))
    np.testing.assert_allclose(ev.s[:, 0, :], 0, atol=1e-10)
    grads = path.gradients(pts.T, path.project(pts.T))
    for i in range(len(lams)):
        ds = grads[i, :2, :]
        assert np.linalg.svd(ds, compute_uv=False)[1] > 0.1  # rank 2 (Assumption 1)
        np.testing.assert_allclose(ds @ tangents[i], 0, atol=1e-10)  # s constant along γ
        unit = tangents[i] / np.linalg.norm(tangents[i])
        np.testing.assert_allclose(grads[i, 2], unit, atol=1e-10)  # dπ = unit tangent on γ


@pytest.mark.parametrize("name", ["paper_curve", "circle", "helix"])
def test_gradients_vs_finite_differences(name):
    """Path.gradients rows ds1, ds2, dπ at off-curve points vs central differences of the references."""
    ref, path = ref_path(name), project_path(name)
    s_fns = [sp.lambdify(Y, e, "numpy") for e in ref.s]
    rng = np.random.default_rng(3)
    h = 1e-5
    for lam0 in rng.uniform(*ref.lam_box, 3):
        y0 = ref.sigma_np(lam0) + 0.1 * rng.normal(size=3)
        lam_star = ref.closest_lambda(y0, lam0)
        grads = path.gradients(y0[:, None], np.array([path.project(y0[:, None])[0]]))[0]
        for i in range(3):
            e = np.zeros(3)
            e[i] = h
            lp, lm = ref.closest_lambda(y0 + e, lam_star), ref.closest_lambda(y0 - e, lam_star)
            dpi = (ref.arc_length(lp) - ref.arc_length(lm)) / (2 * h)
            assert grads[2, i] == pytest.approx(dpi, rel=1e-6, abs=1e-7)
            for j in range(2):
                ds = (s_fns[j](*(y0 + e)) - s_fns[j](*(y0 - e))) / (2 * h)
                assert grads[j, i] == pytest.approx(ds, rel=1e-6, abs=1e-7)


@pytest.mark.parametrize("name", ["paper_curve", "helix", "circle"])
def test_global_projection_finds_true_closest_point(name):
    """Points up to ~1.5 m off the curve (several local minima): the global search agrees with a
    brute-force scan of the whole λ range, polished by scipy."""
    ref, path = ref_path(name), project_path(name)
    rng = np.random.default_rng(11)
    lo, hi = path.lambda_range
    grid = np.linspace(lo, hi, 400_001)
    curve = ref.sigma_np(grid)
    pts = []
    for lam0 in rng.uniform(*ref.lam_box, 12):
        direction = rng.normal(size=3)
        pts.append(ref.sigma_np(lam0) + rng.uniform(0.2, 1.5) * direction / np.linalg.norm(direction))
    pts = np.array(pts)
    if name == "circle":  # stay away from the axis, where every λ is closest
        center = np.array([1.0, -0.5, -2.0])
        radial = pts[:, :2] - center[:2]
        keep = np.linalg.norm(radial, axis=1) > 0.3
        pts = pts[keep]
    lam_code = path.project(pts.T)
    for y, lc in zip(pts, lam_code, strict=True):
        d2 = np.sum((curve - y) ** 2, axis=1)
        best = grid[np.argmin(d2)]
        lam_bf = ref.closest_lambda(y, best, half_width=2 * (hi - lo) / 400_000)
        d_bf = np.linalg.norm(y - ref.sigma_np(lam_bf))
        d_code = np.linalg.norm(y - ref.sigma_np(lc))
        assert d_code == pytest.approx(d_bf, abs=1e-9)
        # unique minimizer unless another local minimum is (numerically) as close
        others = np.abs(grid - lam_bf) > 0.5
        if ref.closed:
            others &= np.abs(np.abs(grid - lam_bf) - ref.period) > 0.5
        if np.sqrt(d2[others].min()) > d_bf + 1e-3:
            gap = abs(lc - lam_bf)
            if ref.closed:
                gap = min(gap % ref.period, ref.period - gap % ref.period)
            assert gap < 1e-7


def test_a_long_sigma_only_expression_keeps_its_speed_finite_and_exact():
    """|σ′|² is built as written unless samples say it is constant: sympy.simplify rewrote this one
    (exp(−λ²/10) split into exp(λ/10)·exp(−λ/5)-like factors) into a form that overflows at λ = ±100
    and the path was refused as "not finite", after a long simplification."""
    flat = {"path.type": "expression", "path.lambda_min": -100.0, "path.lambda_max": 100.0,
            "path.sigma": ["lam + 0.3*sin(2*lam)*cos(lam/3) + 0.1*tanh(lam)",
                           "0.5*cos(lam)**3 + 0.2*sin(3*lam)*exp(-lam**2/10)", "-1 - 0.1*atan(lam)*sin(lam)"]}
    path = path_from_params(flat)
    assert path.unit_scale is None
    lam = np.linspace(-100.0, 100.0, 801)
    h = 1e-5
    fd = (path.sample(lam + h) - path.sample(lam - h)) / (2 * h)
    speed = np.linalg.norm(np.stack(np.broadcast_arrays(*path.dsigma(lam)), axis=-1), axis=-1)
    assert np.all(np.isfinite(speed))
    assert np.allclose(speed, np.linalg.norm(fd, axis=-1), rtol=1e-7, atol=1e-9)
