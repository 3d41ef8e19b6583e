"""Paths for transverse feedback linearization: the implicit map s(y) and the tangential ϖ(y).

A path is a regular curve γ ⊂ R³ (world NED, metres) given by a parametrization σ(λ) and an
implicit description γ = s⁻¹(0), s: R³ → R² with rank-2 Jacobian on γ (the seed's Assumption 1).
The tangential output is the seed's ϖ (eq. 8) measured in arc length: π(y) = A(λ*(y)) where
λ*(y) = argmin_λ |y − σ(λ)| and A(λ) = ∫₀^λ |σ′|. On closed curves λ and π wrap (π ∈ [0, L)).

Everything the laws need is returned by :meth:`Path.evaluate` from a :class:`~ftquad_control.geometry.jets.Jet`
of the position y(t): the time derivatives of s(y(t)) and π(y(t)), exactly (Taylor mode; the
closest-point condition ⟨σ′(λ), y − σ(λ)⟩ = 0 is solved order by order), plus the λ* found.

If the params give only σ, s is built from it: s(y) = N(λ*)ᵀ(y − σ(λ*)) with N an orthonormal
normal frame obtained from a fixed reference axis (rank 2 on γ as long as σ′ is never parallel to it).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import sympy

from .expressions import (
    ExpressionError,
    compile_expression,
    compile_vector,
    derivative_table,
    parse_expression,
    tree_size,
)
from .jets import Jet, _cauchy, sqrt

__all__ = ["PathError", "Path", "PathEvaluation", "path_from_params", "PATH_TYPES"]

LAMBDA = "lam"
MAX_ORDER = 4  # highest time derivative the laws need (relative degree 4)
POSITION = ("y1", "y2", "y3")



def _golden_minimum(fn: Callable[[float], float], a: float, b: float, xatol: float = 1e-12) -> tuple[float, float]:
    """(x, fn(x)) at a minimum of ``fn`` on [a, b] by golden-section search, to ``xatol``.

    Used to refine where |σ′|² is smallest between grid points (a regularity check); written here
    rather than taken from scipy.optimize, whose import alone costs every node process ~0.5 s.
    """
    ratio = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = b - ratio * (b - a), a + ratio * (b - a)
    fc, fd = fn(c), fn(d)
    best = min((fc, c), (fd, d))
    while b - a > xatol:
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - ratio * (b - a)
            fc = fn(c)
            best = min(best, (fc, c))
        else:
            a, c, fc = c, d, fd
            d = a + ratio * (b - a)
            fd = fn(d)
            best = min(best, (fd, d))
        if c >= d:  # the interval is below float resolution
            break
    return best[1], best[0]


def _looks_constant(fn: Callable, lambda_range: tuple[float, float], samples: int = 33) -> bool:
    """Whether ``fn`` takes the same value (to 1e-12 relative) at ``samples`` points of the range."""
    lo, hi = lambda_range
    with np.errstate(all="ignore"):
        values = np.broadcast_to(np.asarray(fn(np.linspace(lo, hi, samples)), dtype=float), (samples,))
    if not np.all(np.isfinite(values)):
        return False
    return bool(np.ptp(values) <= 1e-12 * max(1.0, float(np.max(np.abs(values)))))

#: Largest |σ′|² (sympy tree nodes) handed to sympy.simplify; beyond, constancy is settled numerically.
SIMPLIFY_MAX_NODES = 120


def _numeric_constant(expr: sympy.Expr, lam: sympy.Symbol, lambda_range: tuple[float, float]) -> sympy.Expr:
    """``expr`` as a constant if it evaluates to one value (to 30 digits) at five points of the
    range with 50-digit arithmetic, else ``expr`` unchanged. Bounded: five evaluations of an
    expression whose size derivative_table bounded."""
    lo, hi = lambda_range
    points = [lo + (hi - lo) * f for f in (0.0917, 0.2843, 0.5, 0.7311, 0.9613)]
    try:
        values = [sympy.N(expr.subs(lam, sympy.Float(p, 50)), 50) for p in points]
    except (TypeError, ValueError, ZeroDivisionError, OverflowError):
        return expr
    if not all(v.is_real and v.is_finite for v in values):
        return expr
    scale = max(abs(v) for v in values)
    if all(abs(v - values[0]) <= sympy.Float("1e-30") * max(scale, 1) for v in values):
        return sympy.Float(values[0], 50)
    return expr


class PathError(ValueError):
    """Invalid path parameters; the message names the parameter and what is accepted."""


@dataclass
class PathEvaluation:
    """Result of :meth:`Path.evaluate` for a batch of positions.

    Attributes:
        s: time derivatives of (s1, s2), shape (2, K+1, *batch), entry [j, k] = d^k s_j/dt^k.
        pi: time derivatives of π (arc length of the closest point, m), shape (K+1, *batch).
        lam: closest-point parameter λ*, shape batch.
        tube_margin: 1 on the curve, → 0 at the edge of the tube where ϖ stops being smooth
            (−∂F/∂λ / |σ′|², F the closest-point condition), shape batch.
        distance: |y − σ(λ*)|, the transversal error (m), shape batch.
        gradients: rows ds1, ds2, dπ (N, 3, 3) when requested, else None.
    """

    s: np.ndarray
    pi: np.ndarray
    lam: np.ndarray
    tube_margin: np.ndarray
    distance: np.ndarray
    gradients: np.ndarray | None = None


class Path:
    """A curve with exact derivatives of its implicit and tangential functions.

    Args:
        name: label used in messages and plots.
        sigma: three sympy expressions of ``lam`` (the parametrization σ(λ), m).
        s: two sympy expressions of ``y1, y2, y3`` (s(y), zero exactly on the curve), or None to
            derive s from σ.
        closed: True for a closed curve; then ``period`` (in λ) is required.
        period: λ-period of a closed curve.
        lambda_range: (min, max) of λ searched by the global projection on an open curve.
        reference_axis: axis used to build the normal frame when s is derived from σ.
    """

    def __init__(
        self,
        name: str,
        sigma: Sequence[sympy.Expr],
        s: Sequence[sympy.Expr] | None,
        closed: bool = False,
        period: float | None = None,
        lambda_range: tuple[float, float] = (-100.0, 100.0),
        reference_axis: Sequence[float] = (0.0, 0.0, 1.0),
    ):
        self.name = name
        self.closed = bool(closed)
        if self.closed:
            if period is None or not math.isfinite(period) or period <= 0:
                raise PathError(f"path.period: a closed path needs a period > 0 in λ, got {period}")
            self.period = float(period)
            self.lambda_range = (0.0, self.period)
        else:
            lo, hi = (float(v) for v in lambda_range)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise PathError(f"path.lambda_range: need finite min < max, got {lambda_range}")
            self.period = None
            self.lambda_range = (lo, hi)
        lam = sympy.Symbol(LAMBDA, real=True)
        self.sigma_expr = [sympy.sympify(e) for e in sigma]
        # σ⁽ʲ⁾ for j = 0..MAX_ORDER+1: the Taylor coefficients of σ and σ′ at λ*, from which the
        # closest-point jet is composed (one call per evaluation instead of one per order). Each
        # order can multiply an expression's size: derivative_table refuses a σ whose table would
        # exceed its budget before sympy is asked for it.
        try:
            table = derivative_table(self.sigma_expr, lam, MAX_ORDER + 1, "path.sigma")
        except ExpressionError as exc:
            raise PathError(str(exc)) from None
        d1, d2 = table[1], table[2]
        self._sigma = compile_vector(self.sigma_expr, [LAMBDA])
        self._dsigma = compile_vector(d1, [LAMBDA])
        self._ddsigma = compile_vector(d2, [LAMBDA])
        self._sigma_all = compile_vector(self.sigma_expr + d1 + d2, [LAMBDA])
        self._table_len = len(table)
        self._sigma_table = compile_vector([e for row in table for e in row], [LAMBDA])
        speed_sq = sum(e**2 for e in d1)
        # sympy.simplify can take minutes on a long user expression (7 s for 430 nodes of
        # trigonometric identities): it is only asked to prove |σ′|² constant when samples along the
        # range say it is, and only for a small expression; a larger one is settled numerically.
        if _looks_constant(compile_expression(speed_sq, [LAMBDA]), self.lambda_range):
            if tree_size(speed_sq) <= SIMPLIFY_MAX_NODES:
                speed_sq = sympy.simplify(speed_sq)
            if speed_sq.free_symbols:
                speed_sq = _numeric_constant(speed_sq, lam, self.lambda_range)
        self.unit_scale: float | None = None  # |σ′| when it is constant
        if not speed_sq.free_symbols:
            value = float(speed_sq)
            if value <= 0:
                raise PathError(f"path.sigma: σ′ vanishes identically for path {name!r}")
            self.unit_scale = math.sqrt(value)
        self._speed_sq = compile_expression(speed_sq, [LAMBDA])
        self._check_regular()
        self._build_arc_length_table()
        self.s_expr = None if s is None else [sympy.sympify(e) for e in s]
        if s is not None:
            if len(s) != 2:
                raise PathError(f"path.s: need exactly 2 expressions, got {len(s)}")
            self._s = [compile_expression(e, POSITION) for e in self.s_expr]
            ys = [sympy.Symbol(n, real=True) for n in POSITION]
            try:
                grads = [derivative_table([e], v, 1, f"path.s[{i}]")[1][0]
                         for i, e in enumerate(self.s_expr) for v in ys]
            except ExpressionError as exc:
                raise PathError(str(exc)) from None
            self._ds = compile_vector(grads, POSITION)
            self._check_s_on_curve()
        else:
            axis = np.asarray(reference_axis, dtype=float)
            if axis.shape != (3,) or not np.all(np.isfinite(axis)) or np.linalg.norm(axis) == 0:
                raise PathError(f"path.reference_axis: need a non-zero 3-vector, got {reference_axis}")
            self._axis = axis / np.linalg.norm(axis)
            self._s = None
        self.length = self.arc_length(np.array(self.period)) if self.closed else None

    # --- σ and its derivatives ------------------------------------------------------------
    def sigma(self, lam):
        """σ(λ) as a list of three components (arrays, jets, or floats where constant), m."""
        return self._sigma(lam)

    def dsigma(self, lam):
        """σ′(λ), three components."""
        return self._dsigma(lam)

    def ddsigma(self, lam):
        """σ″(λ), three components."""
        return self._ddsigma(lam)

    def _frame(self, lam: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """σ, σ′, σ″ at λ as arrays of shape (3, *batch)."""
        parts = np.broadcast_arrays(lam, *self._sigma_all(lam))[1:]
        return np.stack(parts[0:3]), np.stack(parts[3:6]), np.stack(parts[6:9])

    def sample(self, lam: np.ndarray) -> np.ndarray:
        """Points σ(λ), shape (len(lam), 3), m."""
        lam = np.asarray(lam, dtype=float)
        return np.stack(np.broadcast_arrays(lam, *self.sigma(lam))[1:], axis=-1)

    def _check_regular(self) -> None:
        lo, hi = self.lambda_range
        grid = np.linspace(lo, hi, 4001)
        speed_sq = self._speed_sq(grid)
        pts = self.sample(grid)
        if not np.all(np.isfinite(pts)) or not np.all(np.isfinite(speed_sq)):
            raise PathError(f"path.sigma: σ(λ) is not finite on λ ∈ [{lo}, {hi}] for path {self.name!r}")
        # Refine the smallest grid values: σ′ may vanish between grid points.
        step = grid[1] - grid[0]
        for i in np.argsort(speed_sq)[:8]:
            x, fx = _golden_minimum(lambda v: float(self._speed_sq(np.array(v))),
                                    max(lo, grid[i] - step), min(hi, grid[i] + step))
            speed_sq = np.append(speed_sq, fx)
            grid = np.append(grid, x)
        if np.min(speed_sq) <= 1e-12:
            where = grid[int(np.argmin(speed_sq))]
            raise PathError(f"path.sigma: σ′(λ) = 0 at λ ≈ {where:.4g}: the curve is not regular")
        if self.closed and np.linalg.norm(pts[0] - pts[-1]) > 1e-6 * (1 + np.abs(pts).max()):
            raise PathError(
                f"path.period: σ(λ + period) ≠ σ(λ) (gap {np.linalg.norm(pts[0] - pts[-1]):.3g} m) "
                f"for the closed path {self.name!r}"
            )

    def _check_s_on_curve(self) -> None:
        lo, hi = self.lambda_range
        grid = np.linspace(lo, hi, 997)
        pts = self.sample(grid)
        values = np.stack(np.broadcast_arrays(pts[:, 0], *(f(pts[:, 0], pts[:, 1], pts[:, 2]) for f in self._s))[1:])
        scale = 1.0 + np.abs(pts).max()
        worst = float(np.max(np.abs(values)))
        if not np.isfinite(worst) or worst > 1e-8 * scale:
            raise PathError(
                f"path.s: s(σ(λ)) ≠ 0 on the curve (max |s| = {worst:.3g}): s and σ describe different curves"
            )
        # Rank of ds on the curve (Assumption 1), by the exact first-order jets.
        grad = self._s_gradient(pts.T)
        sv = np.linalg.svd(np.moveaxis(grad, -1, 0), compute_uv=False)
        if np.min(sv[:, 1]) < 1e-8:
            where = grid[int(np.argmin(sv[:, 1]))]
            raise PathError(f"path.s: ds has rank < 2 at λ ≈ {where:.4g} (Assumption 1 fails)")

    def _s_gradient(self, y: np.ndarray) -> np.ndarray:
        """ds at points y (3, *batch): shape (2, 3, *batch). For validation only."""
        eye = np.eye(3).reshape((3, 3) + (1,) * (y.ndim - 1))
        comps = [Jet(np.stack([np.broadcast_to(y[i], (3,) + y.shape[1:]), eye[i] + 0 * y[i]])) for i in range(3)]
        return np.stack([f(*comps).c[1] for f in self._s])

    # --- arc length -----------------------------------------------------------------------
    _GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(8)

    def _build_arc_length_table(self) -> None:
        if self.unit_scale is not None:
            return
        lo, hi = self.lambda_range
        n = 4096
        self._table_lam = np.linspace(lo, hi, n + 1)
        pieces = self._gauss_legendre(self._table_lam[:-1], self._table_lam[1:])
        self._table_arc = np.concatenate([[0.0], np.cumsum(pieces)])
        # The origin of arc length is λ = 0 when it lies in the range, otherwise λ = min.
        self._arc_offset = 0.0
        if lo <= 0.0 <= hi:
            self._arc_offset = float(self.arc_length(np.array(0.0)))

    def _gauss_legendre(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        mid, half = 0.5 * (a + b), 0.5 * (b - a)
        nodes = mid[..., None] + half[..., None] * self._GL_NODES
        speed = np.sqrt(self._speed_sq(nodes))
        return half * np.sum(speed * self._GL_WEIGHTS, axis=-1)

    def arc_length(self, lam: np.ndarray) -> np.ndarray:
        """A(λ) = ∫₀^λ |σ′(t)| dt, m (8-point Gauss–Legendre from the nearest table node)."""
        lam = np.asarray(lam, dtype=float)
        if self.unit_scale is not None:
            return self.unit_scale * lam
        idx = np.clip(np.searchsorted(self._table_lam, lam, side="right") - 1, 0, len(self._table_lam) - 1)
        return self._table_arc[idx] + self._gauss_legendre(self._table_lam[idx], lam) - self._arc_offset

    # --- projection -----------------------------------------------------------------------
    def project(self, y: np.ndarray, lam_guess: np.ndarray | None = None, iterations: int = 30) -> np.ndarray:
        """λ*(y) = argmin |y − σ(λ)| by Newton on the closest-point condition.

        Args:
            y: positions, shape (3, *batch), m.
            lam_guess: warm start, shape batch; None for a global search over ``lambda_range``
                (or one period on a closed curve).
        Returns λ*, shape batch (wrapped into [0, period) on a closed curve).
        """
        y = np.asarray(y, dtype=float)
        batch = y.shape[1:]
        if lam_guess is None:
            lam = self._global_guess(y)
        else:
            lam = np.broadcast_to(np.asarray(lam_guess, dtype=float), batch).copy()
            missing = ~np.isfinite(lam)
            if np.any(missing):
                lam[missing] = self._global_guess(y[:, missing])
        lo, hi = self.lambda_range
        for _ in range(iterations):
            sig, d1, d2 = self._frame(lam)
            diff = y - sig
            F = np.sum(d1 * diff, axis=0)
            speed_sq = np.sum(d1 * d1, axis=0)
            dF = np.sum(d2 * diff, axis=0) - speed_sq
            # Away from the tube dF may be ≥ 0: fall back to a gradient step so λ still descends.
            dF = np.where(dF < -1e-9, dF, -np.maximum(speed_sq, 1e-9))
            step = -F / dF
            lam = lam + step
            if not self.closed:
                lam = np.clip(lam, lo, hi)
            if np.all(np.abs(step) < 1e-13 * (1.0 + np.abs(lam))):
                break
        if self.closed:
            lam = np.mod(lam, self.period)
            lam = np.where(lam >= self.period, 0.0, lam)  # np.mod(-tiny, L) rounds to L
        return lam

    def _global_guess(self, y: np.ndarray) -> np.ndarray:
        lo, hi = self.lambda_range
        n = 512 if self.closed else int(min(20001, max(512, 64 * (hi - lo))))
        grid = np.linspace(lo, hi, n, endpoint=not self.closed)
        pts = self.sample(grid)  # (n, 3)
        flat = y.reshape(3, -1)
        best = np.empty(flat.shape[1])
        for j in range(flat.shape[1]):  # per state, to keep memory bounded on long grids
            best[j] = grid[np.argmin(np.sum((pts - flat[:, j]) ** 2, axis=1))]
        return best.reshape(y.shape[1:])

    # --- exact time derivatives -------------------------------------------------------------
    def _derivative_table(self, lam0: np.ndarray) -> np.ndarray:
        """σ⁽ʲ⁾(λ0) for j = 0..MAX_ORDER+1, shape (J, 3, *batch)."""
        parts = np.broadcast_arrays(lam0, *self._sigma_table(lam0))[1:]
        return np.reshape(np.stack(parts), (self._table_len, 3) + np.shape(lam0))

    @staticmethod
    def _compose_table(table: np.ndarray, lam_c: np.ndarray, shift: int, order: int) -> np.ndarray:
        """Jets of σ⁽ˢʰⁱᶠᵗ⁾(λ(t)) from the derivative table, shape (3, order+1, *batch).

        g(λ0 + δ) = Σ_j g⁽ʲ⁾(λ0)/j! δʲ, and δʲ has no terms below tʲ, so j ≤ order suffices.
        """
        delta = lam_c[: order + 1].copy()
        delta[0] = 0.0
        out = np.zeros((3, order + 1) + lam_c.shape[1:])
        out[:, 0] = table[shift]
        power = delta
        for j in range(1, order + 1):
            out += (table[shift + j] / math.factorial(j))[:, None] * power[None]
            if j < order:
                power = _cauchy(power, delta)
        return out

    def evaluate(
        self, y: Sequence[Jet], lam_guess: np.ndarray | None = None, gradients: bool = False
    ) -> PathEvaluation:
        """Time derivatives of s(y(t)) and π(y(t)) from the jet of y(t).

        Args:
            y: three jets (the coordinates y1, y2, y3 of the position, m) of a common order
                K ≤ MAX_ORDER and batch shape.
            lam_guess: warm start for the projection, shape batch.
            gradients: also return the rows ds1, ds2, dπ (batch must then be 1-D (N,)).
        """
        order = y[0].order
        y_c = np.stack([c.c for c in y])  # (3, K+1, *batch)
        y0 = y_c[:, 0]
        lam0 = self.project(y0, lam_guess)
        table = self._derivative_table(lam0)
        sig0, d1, d2 = table[0], table[1], table[2]
        diff0 = y0 - sig0
        speed_sq0 = np.sum(d1 * d1, axis=0)
        dF = np.sum(d2 * diff0, axis=0) - speed_sq0
        lam_c = self._closest_point_coefficients(y_c, lam0, table, dF)
        tube_margin = -dF / speed_sq0
        distance = np.sqrt(np.sum(diff0**2, axis=0))
        lam_jet = Jet(lam_c)

        if self._s is not None:
            s_jets = [f(*y) for f in self._s]
        else:
            sig = self._compose_table(table, lam_c, 0, order)
            s_jets = self._derived_s(lam_jet, [y[i] - Jet(sig[i]) for i in range(3)])
        # π(t) = A(λ(t)): π_0 = A(λ0), dπ/dt = |σ′(λ(t))| dλ/dt.
        dlam = lam_jet.time_derivative()
        if order == 0:
            rate = dlam
        elif self.unit_scale is not None:
            rate = dlam * self.unit_scale
        else:
            ds_jet = np.moveaxis(self._compose_table(table, lam_c, 1, order - 1), 0, 1)  # (K, 3, *b)
            rate = sqrt(Jet(np.sum(_cauchy(ds_jet, ds_jet), axis=1))) * dlam
        pi_c = np.empty_like(lam_c)
        pi_c[0] = self.arc_length(lam0)
        for k in range(1, order + 1):
            pi_c[k] = rate.c[k - 1] / k
        s_deriv = np.stack([j.derivatives() for j in s_jets])
        grads = self._gradients(y0, lam0, table, dF) if gradients else None
        return PathEvaluation(
            s=s_deriv,
            pi=Jet(pi_c).derivatives(),
            lam=lam0,
            tube_margin=tube_margin,
            distance=distance,
            gradients=grads,
        )

    def gradients(self, y0: np.ndarray, lam0: np.ndarray) -> np.ndarray:
        """Rows ds1, ds2, dπ at positions y0 (3, N) with closest points lam0 (N,): shape (N, 3, 3)."""
        table = self._derivative_table(lam0)
        dF = np.sum(table[2] * (y0 - table[0]), axis=0) - np.sum(table[1] ** 2, axis=0)
        return self._gradients(y0, lam0, table, dF)

    def _gradients(self, y0: np.ndarray, lam0: np.ndarray, table: np.ndarray, dF: np.ndarray) -> np.ndarray:
        """dπ = −|σ′| σ′ᵀ / (∂F/∂λ) by the implicit-function theorem on the closest-point condition;
        ds from the symbolic gradient of s, or (s derived from σ) from first-order jets."""
        n = y0.shape[1]
        d1 = table[1]
        rows = np.empty((n, 3, 3))
        rows[:, 2, :] = (-np.sqrt(np.sum(d1 * d1, axis=0)) / dF)[:, None] * d1.T
        if self._s is not None:
            parts = np.broadcast_arrays(y0[0], *self._ds(y0[0], y0[1], y0[2]))[1:]
            rows[:, :2, :] = np.reshape(np.stack(parts), (2, 3, n)).transpose(2, 0, 1)
            return rows
        eye = np.eye(3)
        directions = np.stack(
            [np.stack([np.broadcast_to(y0[i], (3, n)), np.broadcast_to(eye[i][:, None], (3, n))]) for i in range(3)]
        )  # (3 coords, 2, 3 dirs, n)
        table3 = np.broadcast_to(table[:, :, None, :], table.shape[:2] + (3, n))
        lam_c = self._closest_point_coefficients(directions, np.broadcast_to(lam0, (3, n)), table3,
                                                 np.broadcast_to(dF, (3, n)))
        sig = self._compose_table(table3, lam_c, 0, 1)
        s_jets = self._derived_s(Jet(lam_c), [Jet(directions[i]) - Jet(sig[i]) for i in range(3)])
        for j in range(2):
            rows[:, j, :] = s_jets[j].c[1].T
        return rows

    def _closest_point_coefficients(
        self, y_c: np.ndarray, lam0: np.ndarray, table: np.ndarray, dF: np.ndarray
    ) -> np.ndarray:
        """Taylor coefficients of λ*(y(t)) solving F = ⟨σ′(λ), y − σ(λ)⟩ = 0 order by order.

        The k-th coefficient of F(λ(t), y(t)) is affine in λ_k with slope ∂F/∂λ = dF, so each
        order costs one composition of σ and σ′ with λ_k = 0.
        """
        order = y_c.shape[1] - 1
        c = np.zeros((order + 1,) + np.shape(lam0))
        c[0] = lam0
        for k in range(1, order + 1):
            sig = self._compose_table(table, c, 0, k)
            dsig = self._compose_table(table, c, 1, k)
            diff = y_c[:, : k + 1] - sig
            # coefficient k of Σ_i σ′_i (y_i − σ_i)
            F_k = np.sum(dsig * diff[:, ::-1], axis=(0, 1))
            c[k] = -F_k / dF
        return c

    def _derived_s(self, lam_jet: Jet, diff: Sequence[Jet]) -> list[Jet]:
        t = self.dsigma(lam_jet)
        a = self._axis
        # n1 ∝ a × t, n2 = t × n1 / |t|: an orthonormal normal frame moving with λ.
        n1 = [a[1] * t[2] - a[2] * t[1], a[2] * t[0] - a[0] * t[2], a[0] * t[1] - a[1] * t[0]]
        n1_norm = sqrt(sum(v * v for v in n1))
        n1 = [v / n1_norm for v in n1]
        t_norm = sqrt(sum(v * v for v in t))
        tu = [v / t_norm for v in t]
        n2 = [tu[1] * n1[2] - tu[2] * n1[1], tu[2] * n1[0] - tu[0] * n1[2], tu[0] * n1[1] - tu[1] * n1[0]]
        return [sum(n1[i] * diff[i] for i in range(3)), sum(n2[i] * diff[i] for i in range(3))]


# --- built-in paths and the params-file factory ------------------------------------------------

PATH_TYPES = ("paper_curve", "line", "circle", "helix", "expression")


def _vector(params: Mapping, key: str, default=None) -> np.ndarray:
    value = params.get(key, default)
    if value is None:
        raise PathError(f"{key}: required for this path type (a list of 3 numbers)")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise PathError(f"{key}: expected a list of 3 numbers, got {value!r}") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise PathError(f"{key}: expected a list of 3 finite numbers, got {value!r}")
    return arr


def _positive(params: Mapping, key: str, default=None) -> float:
    value = params.get(key, default)
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise PathError(f"{key}: expected a number > 0, got {value!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise PathError(f"{key}: expected a finite number > 0, got {value!r}")
    return v


def _finite(params: Mapping, key: str, default: float) -> float:
    value = params.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise PathError(f"{key}: expected a finite number, got {value!r}")
    return float(value)


def _normal_pair(direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    u = direction / np.linalg.norm(direction)
    helper = np.eye(3)[int(np.argmin(np.abs(u)))]
    n1 = np.cross(u, helper)
    n1 /= np.linalg.norm(n1)
    return n1, np.cross(u, n1)


def _num(v: float) -> sympy.Float:
    return sympy.Float(repr(float(v)), 17)


def path_from_params(params: Mapping) -> Path:
    """Build a path from flattened params (keys ``path.type``, ``path.radius``, ...).

    Types (see README for every key):
        ``paper_curve``: the seed's σ(λ) = (λ, cos λ, sin λ + 3), s1 = y2 − cos y1,
        s2 = y3 − sin y1 − 3 (the seed's s2 sign typo corrected).
        ``line``: ``path.point``, ``path.direction``.
        ``circle``: horizontal (constant z), ``path.center``, ``path.radius``; closed.
        ``helix``: vertical axis through ``path.center``, ``path.radius``, ``path.climb`` (m of z per rad).
        ``expression``: ``path.sigma`` (3 expressions of ``lam``), optional ``path.s`` (2 of
        ``y1, y2, y3``), ``path.closed``, ``path.period``, ``path.lambda_min``, ``path.lambda_max``.
    """
    kind = params.get("path.type", "paper_curve")
    lam = sympy.Symbol(LAMBDA, real=True)
    y1, y2, y3 = (sympy.Symbol(n, real=True) for n in POSITION)
    lrange = (_finite(params, "path.lambda_min", -100.0), _finite(params, "path.lambda_max", 100.0))
    if kind == "paper_curve":
        return Path(
            "paper_curve",
            [lam, sympy.cos(lam), sympy.sin(lam) + 3],
            [y2 - sympy.cos(y1), y3 - sympy.sin(y1) - 3],
            lambda_range=lrange,
        )
    if kind == "line":
        p = _vector(params, "path.point", [0.0, 0.0, 0.0])
        d = _vector(params, "path.direction", [1.0, 0.0, 0.0])
        if np.linalg.norm(d) < 1e-9:
            raise PathError("path.direction: must be a non-zero vector")
        u = d / np.linalg.norm(d)
        n1, n2 = _normal_pair(u)
        ys = [y1, y2, y3]
        return Path(
            "line",
            [_num(p[i]) + _num(u[i]) * lam for i in range(3)],
            [sum(_num(n[i]) * (ys[i] - _num(p[i])) for i in range(3)) for n in (n1, n2)],
            lambda_range=lrange,
        )
    if kind == "circle":
        c = _vector(params, "path.center", [0.0, 0.0, -2.0])
        r = _positive(params, "path.radius", 2.0)
        R = _num(r)
        return Path(
            "circle",
            [_num(c[0]) + R * sympy.cos(lam / R), _num(c[1]) + R * sympy.sin(lam / R), _num(c[2])],
            [((y1 - _num(c[0])) ** 2 + (y2 - _num(c[1])) ** 2 - R**2) / (2 * R), y3 - _num(c[2])],
            closed=True,
            period=2 * math.pi * r,
        )
    if kind == "helix":
        c = _vector(params, "path.center", [0.0, 0.0, 0.0])
        r = _positive(params, "path.radius", 2.0)
        climb = _finite(params, "path.climb", -0.2)
        if climb == 0:
            raise PathError(f"path.climb: expected a finite non-zero number (m per rad), got {climb!r}")
        R, C = _num(r), _num(climb)
        return Path(
            "helix",
            [_num(c[0]) + R * sympy.cos(lam), _num(c[1]) + R * sympy.sin(lam), _num(c[2]) + C * lam],
            [
                y1 - _num(c[0]) - R * sympy.cos((y3 - _num(c[2])) / C),
                y2 - _num(c[1]) - R * sympy.sin((y3 - _num(c[2])) / C),
            ],
            lambda_range=lrange,
        )
    if kind == "expression":
        sigma_text = params.get("path.sigma")
        if not isinstance(sigma_text, (list, tuple)) or len(sigma_text) != 3:
            raise PathError(f"path.sigma: expected a list of 3 expressions in 'lam', got {sigma_text!r}")
        s_text = params.get("path.s")
        if s_text in (None, [], ["", ""]):
            s_text = None
        elif not isinstance(s_text, (list, tuple)) or len(s_text) != 2:
            raise PathError(f"path.s: expected a list of 2 expressions in y1, y2, y3, got {s_text!r}")
        try:
            sigma = [parse_expression(t, [LAMBDA], f"path.sigma[{i}]") for i, t in enumerate(sigma_text)]
            s = None if s_text is None else [
                parse_expression(t, POSITION, f"path.s[{i}]") for i, t in enumerate(s_text)
            ]
        except ExpressionError as exc:
            raise PathError(str(exc)) from None
        closed = bool(params.get("path.closed", False))
        period = params.get("path.period") if closed else None
        if closed:
            period = _positive(params, "path.period", period)
        return Path(
            "expression",
            sigma,
            s,
            closed=closed,
            period=period,
            lambda_range=lrange,
            reference_axis=params.get("path.reference_axis", (0.0, 0.0, 1.0)),
        )
    raise PathError(f"path.type: unknown path type {kind!r}; accepted: {', '.join(PATH_TYPES)}")
