"""The laws' linearization against symbolic Lie derivatives of an independently written model.

The extended vector field ẋ = f(x) + Σ g_i(x) u_i on the 14 states is built here in sympy from
the equations themselves, not from the project's code:

* attitude kinematics and body rates: the seed's eq. (1);
* translational dynamics: MISSION.md fact 1, v̇ = g e3 − (k_t/m) v − (τf/m) R e3;
* dynamic extension: x13 = τf, x14 = τ̇f, ẋ14 = u_d (fact 3);
* torques: the seed's eq. (2) solved by sympy with the failed rotor's thrust set to 0, which gives
  the dependent torque (M2: τp = (l/2)(τf − τr/d), fact 2; M1: τq = (l/2)(τf + τr/d)).

f and the g_i are read off the affine field, the outputs are s(h(x)) with s written from the path
definitions (conftest), and π = arc length of the closest point: closed forms for the line and the
circle, and for the paper curve and the helix the implicit-function theorem on
F(λ, y) = σ′(λ)·(y − σ(λ)) = 0, i.e. the state augmented with λ, λ̇ = −(∂F/∂y · ẏ)/(∂F/∂λ), evaluated
at λ = λ* found by scipy. Lie derivatives L_f^0..3 are symbolic; L_f^4 and L_g L_f^3 are the
symbolic gradient of L_f^3 dotted (numerically) with f and g_i. This split is exact because
L_f^3 of a function of position never involves the rows ω̇ (checked in test_lower_chain_is_law_independent),
which are the only rows where the laws' drifts differ.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import sympy as sp
from conftest import (
    GENERIC_VEHICLE,
    LAM,
    LINE_DIRECTION,
    LINE_POINT,
    Y,
    exact,
    project_path,
    random_states_near,
    ref_path,
)
from ftquad_control.geometry.speed_profile import SpeedProfile
from ftquad_control.laws.gains import Gains
from ftquad_control.laws.nominal_law import NominalLaw
from ftquad_control.laws.three_rotor_law import ThreeRotorLaw
from ftquad_sim.vehicle import VehicleParams

X = sp.symbols("phi theta psi p q r x y z vx vy vz tf tfd", real=True)
PHI, THETA, PSI, P, Q, R, PX, PY, PZ, VX, VY, VZ, TF, TFD = X
POS = (PX, PY, PZ)
UD = sp.Symbol("u_d", real=True)
TAU_SYMBOLS = {name: sp.Symbol(name, real=True) for name in ("tau_p", "tau_q", "tau_r")}
K = {key: exact(value) for key, value in GENERIC_VEHICLE.items()}  # exact rationals of the vehicle
VEHICLE = VehicleParams(**GENERIC_VEHICLE)
LAWS = ("M2", "nominal", "M1")
PATHS = ("paper_curve", "line", "circle", "helix")
N_STATES = 6


# --- the model ---------------------------------------------------------------------------------------


def dependent_torque(failed: int):
    """Solve eq. (2) with f_failed = 0: (name of the dependent torque, its expression in
    (Tf, the independent torque, Tr), the symbols used)."""
    f = sp.symbols("f1:5", real=True)
    Tf, Tp, Tq, Tr = sp.symbols("Tf Tp Tq Tr", real=True)
    arm, d = K["arm_length"], K["drag_thrust_ratio"]
    eqs = [
        sp.Eq(Tf, f[0] + f[1] + f[2] + f[3]),
        sp.Eq(Tp, arm * (f[3] - f[1])),
        sp.Eq(Tq, arm * (f[2] - f[0])),
        sp.Eq(Tr, d * (f[0] - f[1] + f[2] - f[3])),
    ]
    eqs = [e.subs(f[failed - 1], 0) for e in eqs]
    alive = [f[i] for i in range(4) if i != failed - 1]
    # The torque whose rotor pair lost a member can no longer be chosen.
    dep_name, dep_sym = ("tau_p", Tp) if failed in (2, 4) else ("tau_q", Tq)
    sol = sp.solve(eqs, alive + [dep_sym], dict=True)
    assert len(sol) == 1
    return dep_name, sp.simplify(sol[0][dep_sym]), (Tf, Tp, Tq, Tr)


class Model:
    """Extended field of one law: ``f`` (14 sympy), ``g`` (m lists of 14), input order as the law's."""

    def __init__(self, law: str):
        self.law = law
        arm, d = K["arm_length"], K["drag_thrust_ratio"]
        if law == "nominal":
            names = ("tau_p", "tau_q", "tau_r")
            torques = dict(TAU_SYMBOLS)
        else:
            failed = {"M2": 2, "M1": 1}[law]
            dep_name, dep_expr, (Tf, Tp, Tq, Tr) = dependent_torque(failed)
            names = tuple(n for n in ("tau_p", "tau_q", "tau_r") if n != dep_name)
            torques = dict(TAU_SYMBOLS)
            torques[dep_name] = dep_expr.subs(
                {Tf: TF, Tp: TAU_SYMBOLS["tau_p"], Tq: TAU_SYMBOLS["tau_q"], Tr: TAU_SYMBOLS["tau_r"]}
            )
            # MISSION fact 2 and its M1 analogue, derived above from eq. (2) alone:
            expected = {
                "M2": arm / 2 * (TF - TAU_SYMBOLS["tau_r"] / d),
                "M1": arm / 2 * (TF + TAU_SYMBOLS["tau_r"] / d),
            }[law]
            assert sp.simplify(torques[dep_name] - expected) == 0
        self.input_names = ("u_d",) + names
        self.inputs = [UD] + [TAU_SYMBOLS[n] for n in names]
        m, Ix, Iy, Iz = K["mass"], K["inertia_x"], K["inertia_y"], K["inertia_z"]
        kt, kr, g = K["translational_drag"], K["rotational_drag"], K["gravity"]
        tp, tq, tr = torques["tau_p"], torques["tau_q"], torques["tau_r"]
        S1, C1, S2, C2, S3, C3 = sp.sin(PHI), sp.cos(PHI), sp.sin(THETA), sp.cos(THETA), sp.sin(PSI), sp.cos(PSI)
        T2 = S2 / C2
        F = [
            # seed eq. (1), attitude and body rates
            P + Q * S1 * T2 + R * C1 * T2,
            Q * C1 - R * S1,
            (Q * S1 + R * C1) / C2,
            -((Iz - Iy) / Ix) * Q * R - kr * P / Ix + tp / Ix,
            -((Ix - Iz) / Iy) * P * R - kr * Q / Iy + tq / Iy,
            -((Iy - Ix) / Iz) * P * Q - kr * R / Iz + tr / Iz,
            VX,
            VY,
            VZ,
            # MISSION fact 1: thrust along −z_body
            -kt * VX / m - (TF / m) * (C1 * S2 * C3 + S1 * S3),
            -kt * VY / m - (TF / m) * (C1 * S2 * S3 - S1 * C3),
            -kt * VZ / m + g - (TF / m) * (C1 * C2),
            # dynamic extension (fact 3)
            TFD,
            UD,
        ]
        zero = {u: 0 for u in self.inputs}
        self.f = [e.subs(zero) for e in F]
        self.g = [[sp.diff(e, u) for e in F] for u in self.inputs]
        for i, e in enumerate(F):  # the field is affine in the inputs
            assert sp.expand(e - self.f[i] - sum(gi[i] * u for gi, u in zip(self.g, self.inputs, strict=True))) == 0
        self.f_fn = sp.lambdify(X, self.f, "numpy")
        self.g_fn = sp.lambdify(X, self.g, "numpy")

    def f_num(self, x: np.ndarray) -> np.ndarray:
        return np.array(self.f_fn(*x), dtype=float)

    def g_num(self, x: np.ndarray) -> np.ndarray:
        return np.array(self.g_fn(*x), dtype=float)  # (m, 14)


@functools.cache
def model(law: str) -> Model:
    return Model(law)


def lie(expr: sp.Expr, field, variables) -> sp.Expr:
    return sp.Add(*[sp.diff(expr, v) * fv for v, fv in zip(variables, field, strict=True) if fv != 0])


# --- outputs and their chains ---------------------------------------------------------------------------


@functools.cache
def lambda_field(path_name: str) -> sp.Expr:
    """λ̇ of the closest point by the implicit-function theorem on F = σ′·(y − σ) (y → state)."""
    ref = ref_path(path_name)
    sig = sp.Matrix(ref.sigma)
    yv = sp.Matrix(POS)
    F = sig.diff(LAM).dot(yv - sig)
    dF_dy = [sp.diff(F, v) for v in POS]
    dF_dlam = sp.diff(F, LAM)
    return -(dF_dy[0] * VX + dF_dy[1] * VY + dF_dy[2] * VZ) / dF_dlam


@functools.cache
def lambda_field_fn(path_name: str):
    return sp.lambdify(list(X) + [LAM], lambda_field(path_name), "numpy")


@functools.cache
def lambda_gradient(path_name: str):
    """∂λ*/∂y = −(∂F/∂y)/(∂F/∂λ), sympy in (POS, LAM)."""
    ref = ref_path(path_name)
    sig = sp.Matrix(ref.sigma)
    F = sig.diff(LAM).dot(sp.Matrix(POS) - sig)
    dF_dlam = sp.diff(F, LAM)
    return [-sp.diff(F, v) / dF_dlam for v in POS]


def output_expr(path_name: str, output: str) -> tuple[sp.Expr, bool]:
    """(expression in X and possibly LAM, whether it uses the augmented λ)."""
    ref = ref_path(path_name)
    to_state = dict(zip(Y, POS, strict=True))
    if output in ("a1", "a2"):
        return ref.s[int(output[1]) - 1].subs(to_state), False
    if output.startswith("coord"):
        return POS[int(output[-1])], False
    if output == "psi":
        return PSI, False
    if output == "pi":
        if ref.pi_closed is not None:
            return ref.pi_closed.subs(to_state), False
        return ref.arc, True  # A(λ) along the augmented field
    raise KeyError(output)


@functools.cache
def chain(path_name: str, output: str, order: int):
    """Symbolic L_f^0..L_f^(order−1) of the output and the gradient of L_f^(order−1).

    The drift used is the nominal one; test_lower_chain_is_law_independent shows the result is the
    same for every law (the rows of f that differ never enter).
    Returns (list of sympy L^k, gradient list (15), uses_lam, lambdified fn(x..., lam) -> values).
    """
    expr, uses_lam = output_expr(path_name, output)
    field = list(model("nominal").f)
    variables = list(X)
    if uses_lam:
        field.append(lambda_field(path_name))
        variables.append(LAM)
    else:
        field.append(0)
        variables.append(LAM)
    chain_exprs = [expr]
    for _ in range(order - 1):
        chain_exprs.append(lie(chain_exprs[-1], field, variables))
    grad = [sp.diff(chain_exprs[-1], v) for v in variables]
    fn = sp.lambdify(list(X) + [LAM], chain_exprs + grad, "numpy", cse=True)
    return chain_exprs, grad, uses_lam, fn


@functools.cache
def y_gradient_fn(path_name: str, output: str):
    """d(output)/dy at (x, λ*) as a lambdified function: rows dα_j, dπ of the triple product."""
    expr, uses_lam = output_expr(path_name, output)
    grad = [sp.diff(expr, v) for v in POS]
    if uses_lam:
        dlam = [g.subs(dict(zip(Y, POS, strict=True))) for g in lambda_gradient(path_name)]
        grad = [grad[i] + sp.diff(expr, LAM) * dlam[i] for i in range(3)]
    return sp.lambdify(list(X) + [LAM], grad, "numpy")


def evaluate_chain(path_name: str, output: str, law: str, x: np.ndarray, lam: float, order: int = 4):
    """Numbers (L^0..L^order, L_g L^(order−1) (m,)) at one state."""
    _, _, uses_lam, fn = chain(path_name, output, order)
    vals = fn(*x, lam)
    lower = np.array(vals[:order], dtype=float)
    grad = np.array(np.broadcast_arrays(*vals[order:]), dtype=float).ravel()
    mdl = model(law)
    f_aug = np.append(mdl.f_num(x), float(lambda_field_fn(path_name)(*x, lam)) if uses_lam else 0.0)
    top = grad @ f_aug
    lg = mdl.g_num(x) @ grad[:14]
    return np.append(lower, top), lg


# --- the project's side ----------------------------------------------------------------------------------


def make_law(law: str, path_name: str):
    path = project_path(path_name)
    if law == "nominal":
        return NominalLaw(VEHICLE, path, SpeedProfile(0.3), Gains())
    return ThreeRotorLaw(VEHICLE, path, SpeedProfile(0.3), Gains(), failed_rotor={"M2": 2, "M1": 1}[law])


def closest_lambda(path_name: str, x: np.ndarray, lam_near: float) -> float:
    ref = ref_path(path_name)
    if ref.pi_closed is not None:
        return math.nan  # closed form, no λ needed
    return ref.closest_lambda(x[6:9], lam_near)


@functools.cache
def line_normals() -> np.ndarray:
    """The project's line s is N (y − p) for SOME normal pair N (a free choice); read N by probing
    α at p + e_i with the nominal law, then every Lie derivative is checked against N · L_f^k h."""
    law = make_law("nominal", "line")
    x = np.zeros((4, 14))
    x[:, 12] = VEHICLE.hover_thrust
    x[:, 6:9] = np.asarray(LINE_POINT)
    for i in range(3):
        x[i + 1, 6 + i] += 1.0
    alpha = law.linearize(x).xi[:, :, 0]  # (4, 2)
    N = (alpha[1:] - alpha[0]).T  # (2, 3)
    return N


def states_for(path_name: str, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return random_states_near(ref_path(path_name), VEHICLE, rng, N_STATES)


def assert_close(actual, desired, rtol=1e-8, what=""):
    actual, desired = np.asarray(actual, dtype=float), np.asarray(desired, dtype=float)
    scale = max(float(np.max(np.abs(desired))), 1e-300)
    np.testing.assert_allclose(actual, desired, rtol=rtol, atol=1e-10 * scale, err_msg=what)


def reference(path_name: str, law: str, x: np.ndarray, lam: float):
    """(chains (3, 5) for α1, α2, π; L_g L_f^3 rows (3, m); y-gradients (3, 3))."""
    chains, rows, grads = [], [], []
    if path_name == "line":
        N = line_normals()
        coord = [evaluate_chain("line", f"coord{i}", law, x, lam) for i in range(3)]
        cchain = np.array([c[0] for c in coord])  # (3, 5)
        cchain[:, 0] -= np.asarray(LINE_POINT)
        crow = np.array([c[1] for c in coord])  # (3, m)
        for j in range(2):
            chains.append(N[j] @ cchain)
            rows.append(N[j] @ crow)
            grads.append(N[j])
    else:
        for out in ("a1", "a2"):
            c, lg = evaluate_chain(path_name, out, law, x, lam)
            chains.append(c)
            rows.append(lg)
            grads.append(np.array(y_gradient_fn(path_name, out)(*x, lam), dtype=float))
    c, lg = evaluate_chain(path_name, "pi", law, x, lam)
    chains.append(c)
    rows.append(lg)
    grads.append(np.array(y_gradient_fn(path_name, "pi")(*x, lam), dtype=float))
    return np.array(chains), np.array(rows), np.array(grads)


@functools.cache
def comparison(path_name: str, law: str):
    """Project linearization and the symbolic reference at N_STATES random states."""
    seed = 1000 + PATHS.index(path_name) * 10 + LAWS.index(law)
    xs, lam0 = states_for(path_name, seed)
    lin = make_law(law, path_name).linearize(xs)
    lam_star = np.array([closest_lambda(path_name, xs[i], lam0[i]) for i in range(N_STATES)])
    refs = [reference(path_name, law, xs[i], lam_star[i]) for i in range(N_STATES)]
    chains = np.array([r[0] for r in refs])  # (N, 3, 5)
    rows = np.array([r[1] for r in refs])  # (N, 3, m)
    grads = np.array([r[2] for r in refs])  # (N, 3, 3)
    return xs, lam_star, lin, chains, rows, grads


# --- tests ---------------------------------------------------------------------------------------------------


def test_line_normals_probe():
    """The probed line map N has rank 2 and annihilates the direction (s vanishes on the line)."""
    N = line_normals()
    u = np.asarray(LINE_DIRECTION) / np.linalg.norm(LINE_DIRECTION)
    assert np.linalg.svd(N, compute_uv=False)[1] > 0.1
    np.testing.assert_allclose(N @ u, 0, atol=1e-12)


@pytest.mark.parametrize("law", LAWS)
def test_input_order_matches_model(law):
    assert make_law(law, "paper_curve").input_names == model(law).input_names


def test_dependent_torques_from_eq2():
    """Fact 2 (M2) and the M1 analogue, both from eq. (2) with one thrust zeroed (sympy solve)."""
    arm, d = K["arm_length"], K["drag_thrust_ratio"]
    name, expr, (Tf, Tp, Tq, Tr) = dependent_torque(2)
    assert name == "tau_p" and sp.simplify(expr - arm / 2 * (Tf - Tr / d)) == 0
    name, expr, (Tf, Tp, Tq, Tr) = dependent_torque(1)
    assert name == "tau_q" and sp.simplify(expr - arm / 2 * (Tf + Tr / d)) == 0


def test_lower_chain_is_law_independent():
    """L_f^2 of a position function has no ω or τ̇f, so L_f^3 only uses rows of f that all laws share."""
    fs = [model(law).f for law in LAWS]
    for i in range(14):
        if i in (3, 4, 5):
            continue
        for other in fs[1:]:
            assert sp.simplify(fs[0][i] - other[i]) == 0, i
    assert sp.simplify(model("M2").f[3] - model("nominal").f[3]) != 0  # the dependent torque differs
    for path_name in PATHS:
        for out in ("pi",) + (("coord0", "coord1", "coord2") if path_name == "line" else ("a1", "a2")):
            exprs = chain(path_name, out, 4)[0]
            assert not exprs[2].free_symbols & {P, Q, R, TFD}, (path_name, out)


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("path_name", PATHS)
def test_relative_degree_symbolic(path_name, law):
    """L_g L_f^j h ≡ 0 for j < 3 (symbolically), and rows L_g L_f^3 nonzero, in model and code."""
    mdl = model(law)
    outs = ("coord0", "coord1", "coord2", "pi") if path_name == "line" else ("a1", "a2", "pi")
    for out in outs:
        exprs = chain(path_name, out, 4)[0]
        for j in range(3):
            for gi in mdl.g:
                assert sp.simplify(lie(exprs[j], gi + [0], list(X) + [LAM])) == 0, (out, j)
    xs, lam_star, lin, chains, rows, grads = comparison(path_name, law)
    assert np.all(np.linalg.norm(rows, axis=2) > 1e-3)
    assert np.all(np.linalg.norm(lin.decoupling[:, :3, :], axis=2) > 1e-3)


@pytest.mark.parametrize("law", LAWS)
@pytest.mark.parametrize("path_name", PATHS)
def test_xi_eta_drift_decoupling(path_name, law):
    xs, lam_star, lin, chains, rows, grads = comparison(path_name, law)
    ref = ref_path(path_name)
    if ref.pi_closed is None:
        np.testing.assert_allclose(lin.lam, lam_star, rtol=0, atol=1e-9)
    for j in range(2):
        for k in range(4):
            assert_close(lin.xi[:, j, k], chains[:, j, k], what=f"xi alpha{j + 1} L_f^{k}")
    # π: closed curves wrap into [0, L); compare the value modulo the period
    pi0 = chains[:, 2, 0]
    if ref.closed:
        pi0 = np.mod(pi0, ref.period)
        assert np.all((lin.eta[:, 0] >= 0) & (lin.eta[:, 0] < ref.period))
    assert_close(lin.eta[:, 0], pi0, what="eta pi")
    for k in range(1, 4):
        assert_close(lin.eta[:, k], chains[:, 2, k], what=f"eta L_f^{k} pi")
    for j in range(3):
        assert_close(lin.drift[:, j], chains[:, j, 4], what=f"L_f^4 output {j}")
        assert_close(lin.decoupling[:, j, :], rows[:, j, :], what=f"L_g L_f^3 output {j}")


@pytest.mark.parametrize("path_name", PATHS)
def test_nominal_yaw_row(path_name):
    """ψ: relative degree 2, L_f ψ (zeta), L_f² ψ (drift[:, 3]), L_g L_f ψ (decoupling[:, 3, :])."""
    xs, lam_star, lin, *_ = comparison(path_name, "nominal")
    exprs = chain(path_name, "psi", 2)[0]
    for gi in model("nominal").g:
        assert sp.simplify(lie(exprs[0], gi + [0], list(X) + [LAM])) == 0
    pairs = [evaluate_chain(path_name, "psi", "nominal", x, 0.0, order=2) for x in xs]
    ref_chain, ref_rows = np.array([p[0] for p in pairs]), np.array([p[1] for p in pairs])
    assert_close(lin.zeta[:, 0], ref_chain[:, 0], what="psi")
    assert_close(lin.zeta[:, 1], ref_chain[:, 1], what="L_f psi")
    assert_close(lin.drift[:, 3], ref_chain[:, 2], what="L_f^2 psi")
    assert_close(lin.decoupling[:, 3, :], ref_rows, what="L_g L_f psi")
    assert np.all(np.abs(ref_rows[:, 0]) == 0)  # u_d does not reach ψ̈


@pytest.mark.parametrize("law", ("M2", "nominal"))
@pytest.mark.parametrize("path_name", PATHS)
def test_det_matches_fact5(path_name, law):
    """det D = −l τf²/(2 Ix Iy m³ d)·det[dα1; dα2; dπ] (three-rotor, M2) and
    −τf² cos φ/(Ix Iy Iz m³ cos θ)·det[dα1; dα2; dπ] (nominal), the triple product from the
    symbolic gradients above."""
    xs, lam_star, lin, chains, rows, grads = comparison(path_name, law)
    v = VEHICLE
    triple = np.linalg.det(grads)
    tf = xs[:, 12]
    if law == "M2":
        factor = -v.arm_length * tf**2 / (2 * v.inertia_x * v.inertia_y * v.mass**3 * v.drag_thrust_ratio)
        ref_D = rows
    else:
        factor = -(tf**2) * np.cos(xs[:, 0]) / (v.inertia_x * v.inertia_y * v.inertia_z * v.mass**3 * np.cos(xs[:, 1]))
        yaw_rows = np.array([evaluate_chain(path_name, "psi", "nominal", x, 0.0, order=2)[1] for x in xs])
        ref_D = np.concatenate([rows, yaw_rows[:, None, :]], axis=1)
    formula = factor * triple
    assert np.all(np.abs(triple) > 1e-3)
    np.testing.assert_allclose(np.linalg.det(ref_D), formula, rtol=1e-9)  # the formula itself
    np.testing.assert_allclose(lin.det, formula, rtol=1e-8)


@pytest.mark.parametrize("path_name", ("paper_curve", "helix"))
def test_internal_coordinates_m2(path_name):
    """μ1 = ψ, μ2 = −p/I_z − l r/(2 I_x d) (eq. 13, L read as l); dμ·g_i ≡ 0; μ̇ = L_f μ."""
    xs, lam_star, lin, *_ = comparison(path_name, "M2")
    mdl = model("M2")
    arm, d, Ix, Iz = K["arm_length"], K["drag_thrust_ratio"], K["inertia_x"], K["inertia_z"]
    mu = [PSI, -P / Iz - arm * R / (2 * Ix * d)]
    for mu_k in mu:
        for gi in mdl.g:
            assert sp.simplify(lie(mu_k, gi, list(X))) == 0
    mu_fn = sp.lambdify(X, mu, "numpy")
    dmu_fn = sp.lambdify(X, [lie(mu_k, mdl.f, list(X)) for mu_k in mu], "numpy")
    ref_mu = np.array([np.array(mu_fn(*x), dtype=float) for x in xs])
    ref_dmu = np.array([np.array(dmu_fn(*x), dtype=float) for x in xs])
    assert_close(lin.mu, ref_mu, rtol=1e-12, what="mu")
    assert_close(lin.mu_dot, ref_dmu, rtol=1e-10, what="mu_dot")


def test_mu2_dot_vs_printed_eq17():
    """With every constant symbolic: L_f μ2 along the M2 field equals the seed's eq. (17) only with
    the x5 x6 term's sign flipped (and for I_x = I_y, which removes a p q term).

    Printed (17): μ̇2 = −l x13/(2 I_x I_z) + l k_r x6/(2 I_x I_z d) + (k_r x4 + x5 x6 (I_x − I_z))/(I_x I_z).
    Consistent:   ... + (k_r x4 + x5 x6 (I_z − I_x))/(I_x I_z)          (I_y = I_x).
    """
    Ix, Iy, Iz, arm, d, kr = sp.symbols("I_x I_y I_z l d k_r", positive=True)
    tq, tr = sp.symbols("tau_q tau_r", real=True)
    tp = arm / 2 * (TF - tr / d)
    pdot = (-(Iz - Iy) * Q * R - kr * P + tp) / Ix
    qdot = (-(Ix - Iz) * P * R - kr * Q + tq) / Iy
    rdot = (-(Iy - Ix) * P * Q - kr * R + tr) / Iz
    mu2 = -P / Iz - arm * R / (2 * Ix * d)
    mu2_dot = sp.diff(mu2, P) * pdot + sp.diff(mu2, Q) * qdot + sp.diff(mu2, R) * rdot
    assert sp.simplify(sp.diff(mu2_dot, tq)) == 0 and sp.simplify(sp.diff(mu2_dot, tr)) == 0
    mu2_dot = sp.simplify(mu2_dot.subs(Iy, Ix))
    printed = -arm * TF / (2 * Ix * Iz) + arm * kr * R / (2 * Ix * Iz * d) + (kr * P + Q * R * (Ix - Iz)) / (Ix * Iz)
    corrected = -arm * TF / (2 * Ix * Iz) + arm * kr * R / (2 * Ix * Iz * d) + (kr * P + Q * R * (Iz - Ix)) / (Ix * Iz)
    assert sp.simplify(mu2_dot - corrected) == 0
    assert sp.simplify(mu2_dot - printed - 2 * Q * R * (Iz - Ix) / (Ix * Iz)) == 0


def test_internal_coordinate_m1_annihilates_inputs():
    """M1 failed: the code's μ2 = n·ω has dμ2·g_i = 0 for the model's input columns, and μ̇ = L_f μ."""
    law = make_law("M1", "paper_curve")
    n = law.mu2_normal
    mdl = model("M1")
    xs, lam_star, lin, *_ = comparison("paper_curve", "M1")
    assert np.linalg.norm(n) > 0
    for x in xs:
        G = mdl.g_num(x)[:, 3:6]  # ω rows of each input column
        assert np.all(np.abs(G @ n) <= 1e-12 * np.linalg.norm(n) * np.max(np.abs(G)))
    ref_mu_dot = np.array([[model("M1").f_num(x)[2], model("M1").f_num(x)[3:6] @ n] for x in xs])
    assert_close(lin.mu_dot, ref_mu_dot, rtol=1e-10, what="mu_dot M1")
    np.testing.assert_allclose(lin.mu[:, 0], xs[:, 2], rtol=0, atol=0)
