"""Compiled residual diagnoser: :class:`ftquad_sim.diagnosis.ResidualDiagnoser` for one vehicle per call.

The same test as the reference (see :mod:`ftquad_sim.diagnosis` for the model, the signatures and
the latency formula), written for numba so the compiled closed loop
(:mod:`ftquad_control.compiled.closed_loop`) runs it inside its per-vehicle kernel. Every float
operation is the reference's, in the reference's order (RK4 of the body rates with the rotor lag,
window sums from the oldest period to the newest, dot products left to right), so the two give
the same decisions bit for bit except where a test value lands within rounding of its threshold.

Data, in two flat float arrays (numba's compile time grows with the number of arrays a kernel
receives, see ``ftquad_control/compiled/_numba.py``):

* constants ``dc`` (:func:`diagnoser_constants`, ``DC_*`` slots): vehicle inertia and drag, motor
  lag, period, tuning, and the torque rows of the mixer;
* per-vehicle state ``ds`` (:func:`new_diagnoser_state`, ``DS_*`` slots): the previous measured
  body rates, the rotor-thrust model, the residual window (a ring of W periods, each the residual
  δ (3) and the four rotor signatures g_i (4 × 3)), the persistence counter, the detected rotor and
  the evidence of the last tick (:class:`~ftquad_sim.diagnosis.DiagnoserStep` fields).

:class:`CompiledResidualDiagnoser` wraps the kernel with the reference's API (``update``,
``detected_rotor``, ``clear_detection``): the fault manager node runs it with ``sim.engine: compiled``
(the default when numba is installed), so its decisions are the compiled headless runner's bit for bit,
and the tests check it against the reference tick by tick. Needs numba.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .diagnosis import DiagnoserParams, DiagnoserStep
from .mixing import mixer_matrix
from .rotors import RotorParams
from .vehicle import ParameterError, VehicleParams

__all__ = ["diagnoser_constants", "new_diagnoser_state", "diagnoser_update", "diagnoser_update_batch",
           "CompiledResidualDiagnoser", "state_size"]

jit = numba.njit(cache=True, error_model="numpy", nogil=True)
# Non-allocating kernels run without reference counting (see ftquad_control/compiled/_numba.py).
kernel = numba.njit(cache=True, error_model="numpy", nogil=True, _nrt=False)

# --- constants dc ------------------------------------------------------------------------------
DC_IX, DC_IY, DC_IZ, DC_KR = 0, 1, 2, 3  # kg·m², N·m·s/rad
DC_TAU = 4  # rotor time constant, s (0: no lag)
DC_PERIOD = 5  # T, s
DC_SUBSTEPS, DC_WINDOW, DC_PERSISTENCE = 6, 7, 8  # integers stored as floats
DC_MIN_LOSS, DC_MIN_MATCH, DC_MIN_SIGNIFICANCE = 9, 10, 11
DC_NOISE_TERM = 12  # 2 σ_ω², (rad/s)²: computed in Python as the reference does
DC_FLOOR_SQ = 13  # ε², (rad/s)²
DC_HOVER = 14  # initial thrust of each rotor, N
DC_INV_I = 15  # 3: 1 / (I_x, I_y, I_z)
DC_COLS = 18  # 12: torque rows of the mixer (τp, τq, τr per unit thrust of each rotor), 3×4 row-major
DC_SIZE = 30

# --- per-vehicle state ds ----------------------------------------------------------------------
DS_OMEGA_PREV = 0  # 3: ω of the previous tick, rad/s
DS_HAVE_PREV = 3  # 1 when DS_OMEGA_PREV holds a sample
DS_THRUST = 4  # 4: rotor-thrust model (the lag's state), N
DS_LEN, DS_HEAD = 8, 9  # periods in the window, ring index of the oldest
DS_CANDIDATE, DS_COUNT = 10, 11  # rotor passing the test and for how many consecutive ticks
DS_DETECTED = 12  # latched detected rotor (0: none)
DS_BEST, DS_LOSS, DS_MATCH, DS_SIGNIFICANCE, DS_PERSISTENCE = 13, 14, 15, 16, 17  # last tick's evidence
DS_RESIDUAL = 18  # 3: R of the last tick, rad/s
DS_DETECTED_NOW = 21
DS_SUMS = 24  # ROW_SIZE: window sums R (3) and G_i (4 × 3) of the last tick, rad/s
DS_WINDOW = 40  # W rows of ROW_SIZE: δ (3), then g_i (rotor-major, 4 × 3), rad/s
ROW_SIZE = 15


def diagnoser_constants(vehicle: VehicleParams, rotors: RotorParams, period: float,
                        params: DiagnoserParams | None = None, initial_thrust: float | None = None) -> np.ndarray:
    """The constants array dc (DC_SIZE,) of the kernel; arguments as for ResidualDiagnoser.

    Args:
        vehicle: rigid-body constants (inertia kg·m², rotational drag N·m·s/rad, mixer geometry).
        rotors: motor lag (``time_constant``, s) of the model.
        period: control period T, s.
        params: tuning (default DiagnoserParams()).
        initial_thrust: each rotor's thrust before the first command, N (default m g / 4).
    """
    if not (isinstance(period, (int, float)) and period > 0 and math.isfinite(period)):
        raise ParameterError(f"controller.period: must be > 0 s, got {period!r}")
    p = params or DiagnoserParams()
    dc = np.zeros(DC_SIZE)
    dc[DC_IX], dc[DC_IY], dc[DC_IZ] = float(vehicle.inertia_x), float(vehicle.inertia_y), float(vehicle.inertia_z)
    dc[DC_KR] = float(vehicle.rotational_drag)
    dc[DC_TAU] = float(rotors.time_constant)
    dc[DC_PERIOD] = float(period)
    dc[DC_SUBSTEPS], dc[DC_WINDOW], dc[DC_PERSISTENCE] = p.substeps, p.window, p.persistence
    dc[DC_MIN_LOSS], dc[DC_MIN_MATCH], dc[DC_MIN_SIGNIFICANCE] = p.min_loss, p.min_match, p.min_significance
    # The reference's noise_scale: sqrt(2.0 * σ**2 + len(window) * ε**2); the powers are taken here
    # with Python's, so the kernel adds the same two numbers.
    dc[DC_NOISE_TERM] = 2.0 * p.body_rate_noise**2
    dc[DC_FLOOR_SQ] = p.residual_floor**2
    dc[DC_HOVER] = vehicle.hover_thrust / 4.0 if initial_thrust is None else float(initial_thrust)
    dc[DC_INV_I:DC_INV_I + 3] = 1.0 / vehicle.inertia
    dc[DC_COLS:DC_COLS + 12] = mixer_matrix(vehicle)[1:, :].ravel()
    return dc


def state_size(window: int) -> int:
    """Length of one vehicle's state row for a window of W periods."""
    return DS_WINDOW + ROW_SIZE * int(window)


def new_diagnoser_state(dc: np.ndarray, size: int = 1) -> np.ndarray:
    """(size, state_size(W)) fresh states (ResidualDiagnoser.reset): no sample, hover thrust model."""
    ds = np.zeros((int(size), state_size(int(dc[DC_WINDOW]))))
    ds[:, DS_THRUST:DS_THRUST + 4] = dc[DC_HOVER]
    return ds


@kernel
def _rates_dot(dc, p, q, r, g0, g1, g2, g3):
    """ω̇ of the body-rate equation at (p, q, r) with rotor thrusts g (ResidualDiagnoser._predict.deriv)."""
    c = DC_COLS
    tp = dc[c] * g0 + dc[c + 1] * g1 + dc[c + 2] * g2 + dc[c + 3] * g3
    tq = dc[c + 4] * g0 + dc[c + 5] * g1 + dc[c + 6] * g2 + dc[c + 7] * g3
    tr = dc[c + 8] * g0 + dc[c + 9] * g1 + dc[c + 10] * g2 + dc[c + 11] * g3
    ix, iy, iz, kr = dc[DC_IX], dc[DC_IY], dc[DC_IZ], dc[DC_KR]
    dp = ((iy - iz) * q * r - kr * p + tp) / ix
    dq = ((iz - ix) * p * r - kr * q + tq) / iy
    dr = ((ix - iy) * p * q - kr * r + tr) / iz
    return dp, dq, dr


@kernel
def _lag(tau, u, g):
    return (u - g) / tau if tau > 0 else 0.0


@kernel
def _predict(dc, ds, command, row):
    """One period of the model from ds's previous ω and thrust model under ``command`` (4,):
    writes δ's prediction ω̂ into row[0:3] (overwritten with δ by the caller), ∫ f dt into
    row[3:7] (temporarily), and advances the thrust model in ds."""
    n = int(dc[DC_SUBSTEPS])
    h = dc[DC_PERIOD] / n
    tau = dc[DC_TAU]
    u0, u1, u2, u3 = command[0], command[1], command[2], command[3]
    if tau > 0:
        f0, f1, f2, f3 = ds[DS_THRUST], ds[DS_THRUST + 1], ds[DS_THRUST + 2], ds[DS_THRUST + 3]
    else:
        f0, f1, f2, f3 = u0, u1, u2, u3
    p, q, r = ds[DS_OMEGA_PREV], ds[DS_OMEGA_PREV + 1], ds[DS_OMEGA_PREV + 2]
    i0 = i1 = i2 = i3 = 0.0
    for _ in range(n):
        a_p, a_q, a_r = _rates_dot(dc, p, q, r, f0, f1, f2, f3)
        a0, a1, a2, a3 = _lag(tau, u0, f0), _lag(tau, u1, f1), _lag(tau, u2, f2), _lag(tau, u3, f3)
        s0, s1, s2, s3 = f0 + 0.5 * h * a0, f1 + 0.5 * h * a1, f2 + 0.5 * h * a2, f3 + 0.5 * h * a3
        b_p, b_q, b_r = _rates_dot(dc, p + 0.5 * h * a_p, q + 0.5 * h * a_q, r + 0.5 * h * a_r, s0, s1, s2, s3)
        b0, b1, b2, b3 = _lag(tau, u0, s0), _lag(tau, u1, s1), _lag(tau, u2, s2), _lag(tau, u3, s3)
        s0, s1, s2, s3 = f0 + 0.5 * h * b0, f1 + 0.5 * h * b1, f2 + 0.5 * h * b2, f3 + 0.5 * h * b3
        c_p, c_q, c_r = _rates_dot(dc, p + 0.5 * h * b_p, q + 0.5 * h * b_q, r + 0.5 * h * b_r, s0, s1, s2, s3)
        c0, c1, c2, c3 = _lag(tau, u0, s0), _lag(tau, u1, s1), _lag(tau, u2, s2), _lag(tau, u3, s3)
        s0, s1, s2, s3 = f0 + h * c0, f1 + h * c1, f2 + h * c2, f3 + h * c3
        d_p, d_q, d_r = _rates_dot(dc, p + h * c_p, q + h * c_q, r + h * c_r, s0, s1, s2, s3)
        d0, d1, d2, d3 = _lag(tau, u0, s0), _lag(tau, u1, s1), _lag(tau, u2, s2), _lag(tau, u3, s3)
        n0 = f0 + (h / 6.0) * (a0 + 2 * b0 + 2 * c0 + d0)
        n1 = f1 + (h / 6.0) * (a1 + 2 * b1 + 2 * c1 + d1)
        n2 = f2 + (h / 6.0) * (a2 + 2 * b2 + 2 * c2 + d2)
        n3 = f3 + (h / 6.0) * (a3 + 2 * b3 + 2 * c3 + d3)
        i0 += 0.5 * h * (f0 + n0)
        i1 += 0.5 * h * (f1 + n1)
        i2 += 0.5 * h * (f2 + n2)
        i3 += 0.5 * h * (f3 + n3)
        p += (h / 6.0) * (a_p + 2 * b_p + 2 * c_p + d_p)
        q += (h / 6.0) * (a_q + 2 * b_q + 2 * c_q + d_q)
        r += (h / 6.0) * (a_r + 2 * b_r + 2 * c_r + d_r)
        f0, f1, f2, f3 = n0, n1, n2, n3
    ds[DS_THRUST], ds[DS_THRUST + 1], ds[DS_THRUST + 2], ds[DS_THRUST + 3] = f0, f1, f2, f3
    row[0], row[1], row[2] = p, q, r
    row[3], row[4], row[5], row[6] = i0, i1, i2, i3


@kernel
def _clear_evidence(ds):
    for j in range(DS_BEST, DS_SUMS):
        ds[j] = 0.0


@kernel
def diagnoser_update(dc, ds, omega, command, have_command):
    """One tick of ResidualDiagnoser.update for one vehicle; returns the rotor detected on this
    tick (0: none, also when the detection latched earlier).

    Args:
        dc: constants (diagnoser_constants).
        ds: this vehicle's state (state_size(W),), advanced in place; the tick's evidence is in
            its DS_BEST..DS_DETECTED_NOW slots.
        omega: measured body rates (p, q, r), rad/s (the first 3 entries are read).
        command: rotor thrust commands (4,) held since the previous tick, N.
        have_command: False when the command is unknown (first tick, a gap): the window restarts.
    """
    _clear_evidence(ds)
    w0, w1, w2 = omega[0], omega[1], omega[2]
    if not (math.isfinite(w0) and math.isfinite(w1) and math.isfinite(w2)):
        ds[DS_HAVE_PREV] = 0.0
        ds[DS_LEN] = 0.0
        ds[DS_HEAD] = 0.0
        return 0
    if not have_command or ds[DS_HAVE_PREV] == 0.0:
        if have_command:
            for j in range(4):
                ds[DS_THRUST + j] = command[j]
        ds[DS_OMEGA_PREV], ds[DS_OMEGA_PREV + 1], ds[DS_OMEGA_PREV + 2] = w0, w1, w2
        ds[DS_HAVE_PREV] = 1.0
        ds[DS_LEN] = 0.0
        ds[DS_HEAD] = 0.0
        ds[DS_COUNT] = 0.0
        return 0
    W = int(dc[DC_WINDOW])
    length, head = int(ds[DS_LEN]), int(ds[DS_HEAD])
    # The new period goes to the free slot after the newest, or over the oldest when full (deque).
    if length < W:
        slot = (head + length) % W
        length += 1
    else:
        slot = head
        head = (head + 1) % W
    base = DS_WINDOW + ROW_SIZE * slot
    row = ds[base:base + ROW_SIZE]
    _predict(dc, ds, command, row)
    ds[DS_OMEGA_PREV], ds[DS_OMEGA_PREV + 1], ds[DS_OMEGA_PREV + 2] = w0, w1, w2
    row[0], row[1], row[2] = w0 - row[0], w1 - row[1], w2 - row[2]
    i0, i1, i2, i3 = row[3], row[4], row[5], row[6]
    # Signature of each rotor: −I⁻¹ M_τ,i ∫ f_i dt (rotor-major).
    for a in range(3):
        inv = dc[DC_INV_I + a]
        c = DC_COLS + 4 * a
        row[3 + a] = -(dc[c] * i0) * inv
        row[6 + a] = -(dc[c + 1] * i1) * inv
        row[9 + a] = -(dc[c + 2] * i2) * inv
        row[12 + a] = -(dc[c + 3] * i3) * inv
    ds[DS_LEN], ds[DS_HEAD] = float(length), float(head)
    return _decide(dc, ds, length, head)


@kernel
def _window_sums(dc, ds, length, head):
    """Σ over the window of every column of its rows into DS_SUMS, oldest period first (the
    order of the reference's np.sum over its deque)."""
    W = int(dc[DC_WINDOW])
    first = DS_WINDOW + ROW_SIZE * head
    for c in range(ROW_SIZE):
        ds[DS_SUMS + c] = ds[first + c]
    for j in range(1, length):
        base = DS_WINDOW + ROW_SIZE * ((head + j) % W)
        for c in range(ROW_SIZE):
            ds[DS_SUMS + c] += ds[base + c]


@kernel
def _decide(dc, ds, length, head):
    """ResidualDiagnoser._decide on the window sums; returns the rotor detected now (0: none)."""
    _window_sums(dc, ds, length, head)
    S = DS_SUMS
    R0, R1, R2 = ds[S], ds[S + 1], ds[S + 2]
    sigma = math.sqrt(dc[DC_NOISE_TERM] + length * dc[DC_FLOOR_SQ])
    min_loss = dc[DC_MIN_LOSS]
    r2 = R0 * R0 + R1 * R1 + R2 * R2
    best, best_loss, best_match, best_z = 0, 0.0, 0.0, 0.0
    for i in range(4):
        G0, G1, G2 = ds[S + 3 + 3 * i], ds[S + 4 + 3 * i], ds[S + 5 + 3 * i]
        g2 = G0 * G0 + G1 * G1 + G2 * G2
        # A signature below the noise cannot be told apart from it (e.g. a rotor commanded to 0).
        if g2 <= 0.0 or math.sqrt(g2) * min_loss < sigma:
            continue
        a = (R0 * G0 + R1 * G1 + R2 * G2) / g2
        if a <= 0.0:
            continue
        e0, e1, e2 = R0 - a * G0, R1 - a * G1, R2 - a * G2
        match = 1.0 - (e0 * e0 + e1 * e1 + e2 * e2) / r2 if r2 > 0 else 0.0
        z = a * math.sqrt(g2) / sigma
        if match > best_match:
            best, best_loss, best_match, best_z = i + 1, a, match, z
    passed = (best != 0 and best_loss >= min_loss and best_match >= dc[DC_MIN_MATCH]
              and best_z >= dc[DC_MIN_SIGNIFICANCE])
    if passed and best == int(ds[DS_CANDIDATE]):
        ds[DS_COUNT] += 1.0
    elif passed:
        ds[DS_CANDIDATE], ds[DS_COUNT] = float(best), 1.0
    else:
        ds[DS_CANDIDATE], ds[DS_COUNT] = 0.0, 0.0
    detected_now = 0
    if ds[DS_DETECTED] == 0.0 and ds[DS_COUNT] >= dc[DC_PERSISTENCE]:
        ds[DS_DETECTED] = float(best)
        detected_now = best
    ds[DS_BEST], ds[DS_LOSS], ds[DS_MATCH], ds[DS_SIGNIFICANCE] = float(best), best_loss, best_match, best_z
    ds[DS_PERSISTENCE] = ds[DS_COUNT]
    ds[DS_RESIDUAL], ds[DS_RESIDUAL + 1], ds[DS_RESIDUAL + 2] = R0, R1, R2
    ds[DS_DETECTED_NOW] = 1.0 if detected_now else 0.0
    return detected_now


@jit
def diagnoser_update_batch(dc, states, omegas, commands, have_command, detected):
    """diagnoser_update for N vehicles: states (N, ·), omegas (N, 3), commands (N, 4); the rotor
    each detected on this tick into detected (N,) int64."""
    for n in range(states.shape[0]):
        detected[n] = diagnoser_update(dc, states[n], omegas[n], commands[n], have_command)


class CompiledResidualDiagnoser:
    """The kernel for one vehicle behind ResidualDiagnoser's interface (``update``, ``detected_rotor``).

    Args: as :class:`ftquad_sim.diagnosis.ResidualDiagnoser`.
    """

    def __init__(self, vehicle: VehicleParams, rotors: RotorParams, period: float,
                 params: DiagnoserParams | None = None, initial_thrust: float | None = None):
        self.vehicle, self.rotors, self.period = vehicle, rotors, float(period)
        self.params = params or DiagnoserParams()
        self.constants = diagnoser_constants(vehicle, rotors, period, self.params, initial_thrust)
        self.state = new_diagnoser_state(self.constants, 1)
        self._detected = np.zeros(1, dtype=np.int64)

    @property
    def detected_rotor(self) -> int:
        """The latched detection (0: none)."""
        return int(self.state[0, DS_DETECTED])

    def clear_detection(self) -> None:
        """Re-arm the detector (after a recovery was announced); the window is kept
        (ResidualDiagnoser.clear_detection)."""
        self.state[0, DS_CANDIDATE] = 0.0
        self.state[0, DS_COUNT] = 0.0
        self.state[0, DS_DETECTED] = 0.0

    def update(self, omega: np.ndarray, previous_command: np.ndarray | None) -> DiagnoserStep:
        """One tick: measured body rates (3,) rad/s, the command (4,) N held since the previous
        tick or None (unknown: the window restarts)."""
        omegas = np.ascontiguousarray(np.asarray(omega, dtype=float).reshape(1, 3))
        have = previous_command is not None
        commands = np.ascontiguousarray(np.asarray(previous_command if have else np.zeros(4),
                                                   dtype=float).reshape(1, 4))
        diagnoser_update_batch(self.constants, self.state, omegas, commands, have, self._detected)
        s = self.state[0]
        return DiagnoserStep(
            best_rotor=int(s[DS_BEST]),
            loss_estimate=float(s[DS_LOSS]),
            match=float(s[DS_MATCH]),
            significance=float(s[DS_SIGNIFICANCE]),
            persistence=int(s[DS_PERSISTENCE]),
            residual=(float(s[DS_RESIDUAL]), float(s[DS_RESIDUAL + 1]), float(s[DS_RESIDUAL + 2])),
            detected_now=bool(s[DS_DETECTED_NOW]),
        )
