"""Rotor fault detection and isolation from model residuals (no ROS, no injected truth).

The diagnoser sees what the vehicle sees: the measured body rates ω (odometry) at every control
tick and the rotor thrust commands it sent. Over each control period T the command is held, and
the body-rate dynamics of the model (eq. 1, :func:`ftquad_sim.dynamics.body_rate_derivative`)

    I ω̇ = −ω × I ω − k_r ω + τ(f),   τ = torque rows of the mixer M (eq. 2) times f

depend on ω and the rotor thrusts only. So from the measured ω_{k−1} and the command c_{k−1} the
model predicts ω̂_k (RK4, with the rotors' first-order lag when ``rotors.time_constant`` > 0), and

    δ_k = ω_k − ω̂_k                                       (one-period residual, rad/s)

is zero up to sensor noise and integration error while every rotor delivers its command. If
rotor i delivers only h·f_i (health h, lost fraction a = 1 − h), to first order

    δ_k ≈ a · g_i,k,   g_i,k = −∫_period I⁻¹ M_τ,i f_i dt   (rotor i's signature, rad/s)

where M_τ,i is rotor i's column of the torque rows: M2's loss gives Δτ = (l, 0, d)·f2, M4's
(−l, 0, d)·f4, M1's (0, l, −d)·f1, M3's (0, −l, −d)·f3 — four distinct directions. Summing over a
sliding window of W periods, R = Σ δ_k and G_i = Σ g_i,k, the least-squares loss estimate of
each rotor is a_i = R·G_i / |G_i|², and the rotor is isolated by the best match:

    match_i = 1 − |R − a_i G_i|² / |R|²       (fraction of the residual the signature explains)
    z_i     = a_i |G_i| / σ_R                 (significance; σ_R² = 2 σ_ω² + W ε²)

σ_ω is the body-rate noise of the sensor and ε a per-period model-error floor. (The window sum
telescopes: R ≈ ω_k − ω_{k−W} − Σ model terms, so the noise on R is √2 σ_ω whatever W.)
Rotor i is *detected* when, for ``persistence`` consecutive ticks, it is the best match with
a_i ≥ ``min_loss``, match_i ≥ ``min_match`` and z_i ≥ ``min_significance``.

Latency. The fault is applied at tick k_f and first shows in ω at k_f + 1. After m faulty periods
(m ≤ W) the window holds m of them, so a_i ≈ a·m/W; the loss test passes at
m = ⌈W·min_loss/a⌉ and the decision after ``persistence`` − 1 more ticks:

    nominal latency L(a) = (⌈W·min_loss/a⌉ + P − 1)·T,        bound L_max = (W + P − 1)·T

(the bound holds for losses a clearly above min_loss, when the full-window estimate passes every
test). With the defaults (W = 10, P = 3, min_loss = 0.45, T = 2 ms): a total loss is announced
14 ms after injection, the bound is 24 ms. Losses a < min_loss are not announced (the nominal law
still flies them); a rotor commanded to zero thrust has no signature and cannot be diagnosed
(so recovery of a rotor the three-rotor law has switched off is not observable here).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .mixing import mixer_matrix
from .rotors import RotorParams
from .vehicle import ParameterError, VehicleParams

__all__ = ["DiagnoserParams", "DiagnoserStep", "ResidualDiagnoser"]


@dataclass(frozen=True)
class DiagnoserParams:
    """Tuning of the residual diagnoser (params-file keys ``diagnoser.<field>``).

    Attributes:
        window: W, control periods summed in the residual window (≥ 1).
        persistence: P, consecutive ticks the detection test must hold (≥ 1).
        min_loss: lowest lost thrust fraction announced, in (0, 1].
        min_match: lowest fraction of the residual the rotor's signature must explain, [0, 1].
        min_significance: lowest residual along the signature, in noise standard deviations (≥ 0).
        body_rate_noise: σ_ω, standard deviation of the measured body rates, rad/s (≥ 0).
        residual_floor: ε, model-error allowance per period, rad/s (> 0).
        substeps: RK4 steps per control period for the prediction (≥ 1).
    """

    window: int = 10
    persistence: int = 3
    min_loss: float = 0.45
    min_match: float = 0.8
    min_significance: float = 8.0
    body_rate_noise: float = 0.0
    residual_floor: float = 1e-4
    substeps: int = 2

    def __post_init__(self):
        for name, lo in (("window", 1), ("persistence", 1), ("substeps", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < lo:
                raise ParameterError(f"diagnoser.{name}: must be an integer ≥ {lo}, got {value!r}")
        checks = (
            ("min_loss", 0.0, 1.0, True),
            ("min_match", 0.0, 1.0, False),
            ("min_significance", 0.0, math.inf, False),
            ("body_rate_noise", 0.0, math.inf, False),
            ("residual_floor", 0.0, math.inf, True),
        )
        for name, lo, hi, lo_open in checks:
            value = getattr(self, name)
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
            if not ok or value < lo or value > hi or (lo_open and value == lo):
                interval = f"{'(' if lo_open else '['}{lo}, {hi}{')' if math.isinf(hi) else ']'}"
                raise ParameterError(f"diagnoser.{name}: must be in {interval}, got {value!r}")

    @classmethod
    def from_params(cls, params: Mapping) -> DiagnoserParams:
        """From flattened params; ``diagnoser.body_rate_noise`` defaults to ``noise.body_rate``."""
        kwargs = {}
        for name in ("window", "persistence", "substeps"):
            if f"diagnoser.{name}" in params:
                kwargs[name] = params[f"diagnoser.{name}"]
        def number(value):
            return float(value) if isinstance(value, int) and not isinstance(value, bool) else value

        for name in ("min_loss", "min_match", "min_significance", "residual_floor", "body_rate_noise"):
            if f"diagnoser.{name}" in params:
                kwargs[name] = number(params[f"diagnoser.{name}"])
        if "body_rate_noise" not in kwargs and "noise.body_rate" in params:
            kwargs["body_rate_noise"] = number(params["noise.body_rate"])
        return cls(**kwargs)

    def nominal_latency(self, loss: float, period: float) -> float:
        """L(a) = (⌈W·min_loss/a⌉ + P − 1)·T, s, for a lost fraction a (inf if a < min_loss)."""
        if loss < self.min_loss:
            return math.inf
        return (math.ceil(self.window * self.min_loss / loss - 1e-9) + self.persistence - 1) * period

    def latency_bound(self, period: float) -> float:
        """L_max = (W + P − 1)·T, s."""
        return (self.window + self.persistence - 1) * period


@dataclass(frozen=True)
class DiagnoserStep:
    """The diagnoser's view after one tick.

    Attributes:
        best_rotor: 1..4, rotor whose signature best explains the residual (0: none usable).
        loss_estimate: a of best_rotor (lost thrust fraction, 1 − health).
        match: fraction of |R|² explained by best_rotor's signature.
        significance: z of best_rotor.
        persistence: consecutive ticks the detection test has held for best_rotor.
        residual: R, the window residual (p, q, r), rad/s.
        detected_now: True on the tick the detection latches.
    """

    best_rotor: int = 0
    loss_estimate: float = 0.0
    match: float = 0.0
    significance: float = 0.0
    persistence: int = 0
    residual: tuple[float, float, float] = (0.0, 0.0, 0.0)
    detected_now: bool = False


def _dot3(u: np.ndarray, v: np.ndarray) -> float:
    """u · v of two 3-vectors, summed left to right: ``u @ v`` goes to BLAS, whose kernel (and its
    FMA use) depends on the CPU, and the compiled diagnoser must equal this one bit for bit on any."""
    return float(u[0]) * float(v[0]) + float(u[1]) * float(v[1]) + float(u[2]) * float(v[2])


class ResidualDiagnoser:
    """Windowed body-rate residual test for one vehicle.

    Args:
        vehicle: the model's rigid-body constants.
        rotors: motor lag (``time_constant``) of the model; limits are not needed (commands are
            already within them).
        period: control period T, s.
        params: tuning.
        initial_thrust: each rotor's thrust before the first command, N (hover m g / 4 by default).

    Call :meth:`update` once per tick with the measured body rates and the command held over the
    period that just ended (None for the first tick or after a gap).
    """

    def __init__(self, vehicle: VehicleParams, rotors: RotorParams, period: float,
                 params: DiagnoserParams | None = None, initial_thrust: float | None = None):
        if not (isinstance(period, (int, float)) and period > 0 and math.isfinite(period)):
            raise ParameterError(f"controller.period: must be > 0 s, got {period!r}")
        self.vehicle = vehicle
        self.rotors = rotors
        self.period = float(period)
        self.params = params or DiagnoserParams()
        self._torque_cols = mixer_matrix(vehicle)[1:, :]  # (3, 4): torque per unit thrust of each rotor
        self._cols = [[float(x) for x in row] for row in self._torque_cols]
        self._inv_inertia = 1.0 / vehicle.inertia
        self._hover = vehicle.hover_thrust / 4.0 if initial_thrust is None else float(initial_thrust)
        self.reset()

    def reset(self) -> None:
        """Forget the window, the previous sample and any detection."""
        self._omega_prev: np.ndarray | None = None
        self._thrust_model = np.full(4, self._hover)
        self._window: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=self.params.window)
        self._candidate = 0
        self._count = 0
        self.detected_rotor = 0
        self.detection: DiagnoserStep | None = None

    def clear_detection(self) -> None:
        """Re-arm the detector (after a recovery was announced); the window is kept."""
        self._candidate = 0
        self._count = 0
        self.detected_rotor = 0
        self.detection = None

    @property
    def noise_scale(self) -> float:
        """σ_R, rad/s."""
        p = self.params
        return math.sqrt(2.0 * p.body_rate_noise**2 + len(self._window) * p.residual_floor**2)

    def _predict(self, omega: np.ndarray, command: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """ω̂ after one period, the rotor-thrust model after it, and ∫ f dt over it.

        RK4 of the body-rate equation of :func:`ftquad_sim.dynamics.body_rate_derivative` (with the
        rotor lag when ``time_constant`` > 0), written on scalars: it runs every control tick.
        """
        n = self.params.substeps
        h = self.period / n
        tau_m = float(self.rotors.time_constant)
        v = self.vehicle
        ix, iy, iz, kr = float(v.inertia_x), float(v.inertia_y), float(v.inertia_z), float(v.rotational_drag)
        (a0, a1, a2, a3), (b0, b1, b2, b3), (c0, c1, c2, c3) = self._cols
        u = [float(c) for c in command]
        f = [float(x) for x in self._thrust_model] if tau_m > 0 else list(u)

        def deriv(p, q, r, g):
            tp = a0 * g[0] + a1 * g[1] + a2 * g[2] + a3 * g[3]
            tq = b0 * g[0] + b1 * g[1] + b2 * g[2] + b3 * g[3]
            tr = c0 * g[0] + c1 * g[1] + c2 * g[2] + c3 * g[3]
            dp = ((iy - iz) * q * r - kr * p + tp) / ix
            dq = ((iz - ix) * p * r - kr * q + tq) / iy
            dr = ((ix - iy) * p * q - kr * r + tr) / iz
            dg = [(u[i] - g[i]) / tau_m for i in range(4)] if tau_m > 0 else [0.0, 0.0, 0.0, 0.0]
            return dp, dq, dr, dg

        p, q, r = (float(x) for x in omega)
        integral = [0.0, 0.0, 0.0, 0.0]
        for _ in range(n):
            k1 = deriv(p, q, r, f)
            k2 = deriv(p + 0.5 * h * k1[0], q + 0.5 * h * k1[1], r + 0.5 * h * k1[2],
                       [f[i] + 0.5 * h * k1[3][i] for i in range(4)])
            k3 = deriv(p + 0.5 * h * k2[0], q + 0.5 * h * k2[1], r + 0.5 * h * k2[2],
                       [f[i] + 0.5 * h * k2[3][i] for i in range(4)])
            k4 = deriv(p + h * k3[0], q + h * k3[1], r + h * k3[2], [f[i] + h * k3[3][i] for i in range(4)])
            f_next = [f[i] + (h / 6.0) * (k1[3][i] + 2 * k2[3][i] + 2 * k3[3][i] + k4[3][i]) for i in range(4)]
            for i in range(4):
                integral[i] += 0.5 * h * (f[i] + f_next[i])
            p += (h / 6.0) * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            q += (h / 6.0) * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            r += (h / 6.0) * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
            f = f_next
        return np.array([p, q, r]), np.array(f), np.array(integral)

    def update(self, omega: np.ndarray, previous_command: np.ndarray | None) -> DiagnoserStep:
        """One tick.

        Args:
            omega: measured body rates (p, q, r) at this tick, rad/s, shape (3,).
            previous_command: rotor thrust commands (4,) held since the previous tick, N; None when
                unknown (first tick, or a missing command): the window restarts.
        """
        omega = np.asarray(omega, dtype=float).reshape(3)
        if not np.all(np.isfinite(omega)):
            self._omega_prev = None
            self._window.clear()
            return DiagnoserStep()
        if previous_command is None or self._omega_prev is None:
            if previous_command is not None:
                self._thrust_model = np.asarray(previous_command, dtype=float).reshape(4).copy()
            self._omega_prev = omega
            self._window.clear()
            self._count = 0
            return DiagnoserStep()
        command = np.asarray(previous_command, dtype=float).reshape(4)
        predicted, self._thrust_model, thrust_integral = self._predict(self._omega_prev, command)
        self._omega_prev = omega
        delta = omega - predicted
        # Signature of each rotor: −I⁻¹ M_τ,i ∫ f_i dt, shape (4, 3).
        signatures = -(self._torque_cols * thrust_integral).T * self._inv_inertia
        self._window.append((delta, signatures))
        R = np.sum([d for d, _ in self._window], axis=0)
        G = np.sum([g for _, g in self._window], axis=0)
        return self._decide(R, G)

    def _decide(self, R: np.ndarray, G: np.ndarray) -> DiagnoserStep:
        p = self.params
        sigma = self.noise_scale
        r2 = _dot3(R, R)
        best = (0, 0.0, 0.0, 0.0)
        for i in range(4):
            g2 = _dot3(G[i], G[i])
            # A signature below the noise cannot be told apart from it (e.g. a rotor commanded to 0).
            if g2 <= 0.0 or math.sqrt(g2) * p.min_loss < sigma:
                continue
            a = _dot3(R, G[i]) / g2
            if a <= 0.0:
                continue
            e = R - a * G[i]
            match = 1.0 - _dot3(e, e) / r2 if r2 > 0 else 0.0
            z = a * math.sqrt(g2) / sigma
            if match > best[2]:
                best = (i + 1, a, match, z)
        rotor, loss, match, z = best
        passed = rotor != 0 and loss >= p.min_loss and match >= p.min_match and z >= p.min_significance
        if passed and rotor == self._candidate:
            self._count += 1
        elif passed:
            self._candidate, self._count = rotor, 1
        else:
            self._candidate, self._count = 0, 0
        detected_now = False
        if self.detected_rotor == 0 and self._count >= p.persistence:
            self.detected_rotor = rotor
            detected_now = True
        step = DiagnoserStep(
            best_rotor=rotor,
            loss_estimate=loss,
            match=match,
            significance=z,
            persistence=self._count,
            residual=(float(R[0]), float(R[1]), float(R[2])),
            detected_now=detected_now,
        )
        if detected_now:
            self.detection = step
        return step
