"""Shared fixtures: the reference curves of the math-core verification suite, and ``ex`` (a fresh
rclpy executor) for the ROS node tests.

The reference curves below are written from the path *definitions* (the seed's Section VII curve
and the docstring of ``ftquad_control.geometry.paths.path_from_params``), never read back from a ``Path``
object, so tests can compare the project's paths against them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
import sympy as sp
from ftquad_control.geometry.paths import path_from_params
from ftquad_sim.vehicle import VehicleParams
from scipy.optimize import brentq, minimize_scalar

LAM = sp.Symbol("lam", real=True)
Y1, Y2, Y3 = sp.symbols("y1 y2 y3", real=True)
Y = (Y1, Y2, Y3)


def exact(value: float) -> sp.Rational:
    """The decimal a params file would hold, as an exact rational (0.177 -> 177/1000)."""
    return sp.Rational(repr(float(value)))


@dataclass
class RefPath:
    """A path written independently from its definition.

    sigma: σ(λ) (sympy, in LAM); s: s(y) (sympy in Y) or None (line: see test_laws_lie, derived s);
    arc: A(λ) arc length from λ = 0 (sympy) or None (compute by quadrature);
    pi_closed: π(y) in closed form (sympy in Y) or None (implicit closest point);
    closed/period: λ-period of closed curves; lam_box: λ interval where test states are drawn.
    """

    name: str
    params: dict
    sigma: list
    s: list | None
    arc: sp.Expr | None
    pi_closed: sp.Expr | None
    closed: bool
    period: float | None
    lam_box: tuple[float, float]
    curvature_radius: float  # smallest radius of curvature (bounds the tube), m

    def __post_init__(self):
        self._sigma_fn = sp.lambdify(LAM, self.sigma, "numpy")
        d1 = [sp.diff(e, LAM) for e in self.sigma]
        d2 = [sp.diff(e, LAM) for e in d1]
        self._d1_fn = sp.lambdify(LAM, d1, "numpy")
        self._d2_fn = sp.lambdify(LAM, d2, "numpy")
        self._speed_fn = sp.lambdify(LAM, sp.sqrt(sum(e**2 for e in d1)), "numpy")

    def sigma_np(self, lam) -> np.ndarray:
        lam = np.asarray(lam, dtype=float)
        return np.stack(np.broadcast_arrays(lam, *self._sigma_fn(lam))[1:], axis=-1)

    def dsigma_np(self, lam) -> np.ndarray:
        lam = np.asarray(lam, dtype=float)
        return np.stack(np.broadcast_arrays(lam, *self._d1_fn(lam))[1:], axis=-1)

    def ddsigma_np(self, lam) -> np.ndarray:
        lam = np.asarray(lam, dtype=float)
        return np.stack(np.broadcast_arrays(lam, *self._d2_fn(lam))[1:], axis=-1)

    def speed(self, lam: float) -> float:
        return float(self._speed_fn(lam))

    def closest_lambda(self, y: np.ndarray, lam_near: float, half_width: float = 0.6) -> float:
        """λ* by scipy: bounded minimize_scalar of |y − σ(λ)|², polished by brentq on
        F(λ) = σ′(λ)·(y − σ(λ)) (full double precision)."""
        y = np.asarray(y, dtype=float)

        def dist2(lam):
            return float(np.sum((y - self.sigma_np(lam)) ** 2))

        def F(lam):
            return float(np.dot(self.dsigma_np(lam), y - self.sigma_np(lam)))

        res = minimize_scalar(dist2, bounds=(lam_near - half_width, lam_near + half_width), method="bounded",
                              options={"xatol": 1e-10})
        lam0 = float(res.x)
        for width in (1e-6, 1e-4, 1e-2):
            a, b = lam0 - width, lam0 + width
            if F(a) * F(b) < 0:
                return float(brentq(F, a, b, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200))
        return lam0

    def arc_length(self, lam: float) -> float:
        """A(λ) = ∫_0^λ |σ′| by scipy.integrate.quad (or the closed form when known)."""
        if self.arc is not None:
            return float(self.arc.subs(LAM, lam))
        from scipy.integrate import quad

        val, _ = quad(self.speed, 0.0, float(lam), epsabs=1e-13, epsrel=1e-13, limit=200)
        return val


def _paper() -> RefPath:
    # Seed Section VII, s2 sign corrected (MISSION fact 4); |σ'| = √2.
    return RefPath(
        name="paper_curve",
        params={"path.type": "paper_curve"},
        sigma=[LAM, sp.cos(LAM), sp.sin(LAM) + 3],
        s=[Y2 - sp.cos(Y1), Y3 - sp.sin(Y1) - 3],
        arc=sp.sqrt(2) * LAM,
        pi_closed=None,
        closed=False,
        period=None,
        lam_box=(-3.0, 6.0),
        curvature_radius=2.0,
    )


LINE_POINT = (0.5, -1.0, -2.0)
LINE_DIRECTION = (1.0, 2.0, -0.5)


def _line() -> RefPath:
    p = [exact(v) for v in LINE_POINT]
    d = [exact(v) for v in LINE_DIRECTION]
    norm = sp.sqrt(sum(v**2 for v in d))
    u = [v / norm for v in d]
    return RefPath(
        name="line",
        params={"path.type": "line", "path.point": list(LINE_POINT), "path.direction": list(LINE_DIRECTION)},
        sigma=[p[i] + u[i] * LAM for i in range(3)],
        s=None,  # the normal pair is a free choice of the implementation (see test_laws_lie)
        arc=LAM,
        pi_closed=sum(u[i] * (Y[i] - p[i]) for i in range(3)),
        closed=False,
        period=None,
        lam_box=(-2.0, 2.0),
        curvature_radius=math.inf,
    )


CIRCLE_CENTER = (1.0, -0.5, -2.0)
CIRCLE_RADIUS = 1.5


def _circle() -> RefPath:
    c = [exact(v) for v in CIRCLE_CENTER]
    R = exact(CIRCLE_RADIUS)
    return RefPath(
        name="circle",
        params={"path.type": "circle", "path.center": list(CIRCLE_CENTER), "path.radius": CIRCLE_RADIUS},
        # horizontal circle, unit speed: σ(λ) = c + R (cos(λ/R), sin(λ/R), 0)
        sigma=[c[0] + R * sp.cos(LAM / R), c[1] + R * sp.sin(LAM / R), c[2]],
        s=[((Y1 - c[0]) ** 2 + (Y2 - c[1]) ** 2 - R**2) / (2 * R), Y3 - c[2]],
        arc=LAM,
        # arc length of the closest point, before wrapping into [0, 2πR)
        pi_closed=R * sp.atan2(Y2 - c[1], Y1 - c[0]),
        closed=True,
        period=2 * math.pi * CIRCLE_RADIUS,
        lam_box=(0.0, 2 * math.pi * CIRCLE_RADIUS),
        curvature_radius=CIRCLE_RADIUS,
    )


HELIX_CENTER = (0.5, 1.0, -1.0)
HELIX_RADIUS = 1.2
HELIX_CLIMB = -0.25


def _helix() -> RefPath:
    c = [exact(v) for v in HELIX_CENTER]
    R, C = exact(HELIX_RADIUS), exact(HELIX_CLIMB)
    return RefPath(
        name="helix",
        params={"path.type": "helix", "path.center": list(HELIX_CENTER), "path.radius": HELIX_RADIUS,
                "path.climb": HELIX_CLIMB},
        # vertical axis through the center, C metres of z per radian
        sigma=[c[0] + R * sp.cos(LAM), c[1] + R * sp.sin(LAM), c[2] + C * LAM],
        s=[Y1 - c[0] - R * sp.cos((Y3 - c[2]) / C), Y2 - c[1] - R * sp.sin((Y3 - c[2]) / C)],
        arc=sp.sqrt(R**2 + C**2) * LAM,
        pi_closed=None,
        closed=False,
        period=None,
        lam_box=(-3.0, 6.0),
        curvature_radius=(HELIX_RADIUS**2 + HELIX_CLIMB**2) / HELIX_RADIUS,
    )


_REF_BUILDERS = {"paper_curve": _paper, "line": _line, "circle": _circle, "helix": _helix}
_REF_CACHE: dict[str, RefPath] = {}
_PATH_CACHE: dict[str, object] = {}


def ref_path(name: str) -> RefPath:
    if name not in _REF_CACHE:
        _REF_CACHE[name] = _REF_BUILDERS[name]()
    return _REF_CACHE[name]


def project_path(name: str):
    """The project's Path built from the same params (cached: building compiles sympy)."""
    if name not in _PATH_CACHE:
        _PATH_CACHE[name] = path_from_params(ref_path(name).params)
    return _PATH_CACHE[name]


# --- vehicles --------------------------------------------------------------------------------

#: Asymmetric inertia so that every gyroscopic term of the model is exercised (I_x ≠ I_y ≠ I_z).
GENERIC_VEHICLE = dict(mass=4.493, inertia_x=0.177, inertia_y=0.21, inertia_z=0.344, arm_length=0.1,
                       drag_thrust_ratio=0.016, translational_drag=0.12, rotational_drag=0.074, gravity=9.8)


@pytest.fixture(scope="session")
def vehicle() -> VehicleParams:
    return VehicleParams(**GENERIC_VEHICLE)


@pytest.fixture(scope="session")
def paper_vehicle() -> VehicleParams:
    """The seed's Section VII vehicle (I_x = I_y) with the project's documented drag constants."""
    return VehicleParams(mass=4.493, inertia_x=0.177, inertia_y=0.177, inertia_z=0.344, arm_length=0.1,
                         drag_thrust_ratio=0.016, translational_drag=0.12, rotational_drag=0.074, gravity=9.8)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240611)


def random_states_near(ref: RefPath, vehicle: VehicleParams, rng: np.random.Generator, n: int,
                       offset: float = 0.15, yaw_rate: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """n extended states (14,) near the path and the λ they were drawn at.

    Position σ(λ0) + a random offset (|offset| ≤ ``offset``, well inside the tube); velocity about
    0.3 m/s along the tangent plus noise; small attitude (|φ|, |θ| ≤ 0.3 rad), any yaw; body rates
    p, q ≤ 0.6 rad/s, r up to ``yaw_rate`` (the three-rotor law spins at ≈ 9.5 rad/s);
    τf = m g (1 ± 20 %), random τ̇f.
    """
    lo, hi = ref.lam_box
    lam0 = rng.uniform(lo, hi, n)
    x = np.zeros((n, 14))
    for i in range(n):
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        x[i, 6:9] = ref.sigma_np(lam0[i]) + offset * rng.uniform(0.2, 1.0) * direction
        t = ref.dsigma_np(lam0[i])
        x[i, 9:12] = 0.3 * t / np.linalg.norm(t) + rng.normal(scale=0.2, size=3)
    x[:, 0:2] = rng.uniform(-0.3, 0.3, (n, 2))
    x[:, 2] = rng.uniform(-math.pi, math.pi, n)
    x[:, 3:5] = rng.uniform(-0.6, 0.6, (n, 2))
    x[:, 5] = rng.uniform(-yaw_rate, yaw_rate, n)
    x[:, 12] = vehicle.hover_thrust * rng.uniform(0.8, 1.2, n)
    x[:, 13] = rng.uniform(-5.0, 5.0, n)
    return x, lam0


@pytest.fixture
def states_near():
    """Factory fixture: ``states_near(ref, vehicle, rng, n)`` (see :func:`random_states_near`)."""
    return random_states_near


@pytest.fixture
def ex():
    """One rclpy SingleThreadedExecutor in a fresh context (the ROS node tests); every node added
    to it is destroyed afterwards."""
    import _ros_support as rs
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    rs.fresh_context()
    executor = SingleThreadedExecutor()
    yield executor
    for node in list(executor.get_nodes()):
        executor.remove_node(node)
        node.destroy_node()
    executor.shutdown()
    rclpy.try_shutdown()
