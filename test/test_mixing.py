"""Rotor mixing (seed eq. 2) and the reduced three-rotor maps (eq. 3), from the geometry."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from ftquad_sim.mixing import ROTOR_NAMES, TorqueMap, mixer_matrix, thrusts_from_wrench, wrench_from_thrusts
from ftquad_sim.vehicle import ParameterError

# FRD body: M3 at +x, M1 at −x, M2 at +y, M4 at −y (MISSION conventions). M1, M3 spin one way
# (yaw reaction +d f), M2, M4 the other (−d f).
SPIN = np.array([1.0, -1.0, 1.0, -1.0])


def rotor_positions(arm: float) -> np.ndarray:
    return np.array([[-arm, 0, 0], [0, arm, 0], [arm, 0, 0], [0, -arm, 0]], dtype=float)


def wrench_from_geometry(f: np.ndarray, vehicle) -> np.ndarray:
    """τf = Σ f_i; body torque = Σ r_i × (−f_i e3) + yaw reaction d·spin_i·f_i about z."""
    r = rotor_positions(vehicle.arm_length)
    torque = np.zeros(3)
    for i in range(4):
        torque += np.cross(r[i], [0.0, 0.0, -f[i]])
    torque[2] += vehicle.drag_thrust_ratio * SPIN @ f
    return np.array([f.sum(), *torque])


def test_mixer_is_eq2_and_the_geometry(vehicle, rng):
    arm, d = vehicle.arm_length, vehicle.drag_thrust_ratio
    eq2 = np.array([[1, 1, 1, 1], [0, -arm, 0, arm], [-arm, 0, arm, 0], [d, -d, d, -d]])
    np.testing.assert_allclose(mixer_matrix(vehicle), eq2, rtol=0, atol=0)
    assert ROTOR_NAMES == ("m1", "m2", "m3", "m4")
    for _ in range(5):
        f = rng.uniform(0, 20, 4)
        np.testing.assert_allclose(wrench_from_thrusts(f, vehicle), wrench_from_geometry(f, vehicle), rtol=1e-14,
                                   atol=1e-15)


def test_round_trips(vehicle, rng):
    f = rng.uniform(0, 20, (5, 4))
    np.testing.assert_allclose(thrusts_from_wrench(wrench_from_thrusts(f, vehicle), vehicle), f, rtol=1e-12)
    w = rng.normal(size=(2, 3, 4)) + np.array([44.0, 0, 0, 0])
    back = wrench_from_thrusts(thrusts_from_wrench(w, vehicle), vehicle)
    assert back.shape == (2, 3, 4)
    np.testing.assert_allclose(back, w, rtol=1e-12, atol=1e-13)


def dependent_torque_closed_forms(vehicle):
    """From eq. (2) with f_k = 0 (sympy): which torque is tied to (τf, τ_indep, τr), and how."""
    arm, d = vehicle.arm_length, vehicle.drag_thrust_ratio
    f = sp.symbols("f1:5")
    Tf, Tp, Tq, Tr = sp.symbols("Tf Tp Tq Tr")
    out = {}
    for k in (1, 2, 3, 4):
        eqs = [sp.Eq(Tf, sum(f)), sp.Eq(Tp, arm * (f[3] - f[1])), sp.Eq(Tq, arm * (f[2] - f[0])),
               sp.Eq(Tr, d * (f[0] - f[1] + f[2] - f[3]))]
        eqs = [e.subs(f[k - 1], 0) for e in eqs]
        dep = Tp if k in (2, 4) else Tq
        alive = [f[i] for i in range(4) if i != k - 1]
        sol = sp.solve(eqs, alive + [dep], dict=True)[0]
        out[k] = (0 if dep is Tp else 1, sp.lambdify((Tf, Tp, Tq, Tr), sol[dep]))
    return out


def test_dependent_torque_closed_forms(vehicle):
    """M2: τp = (l/2)(τf − τr/d) (fact 2); M4: τp = −(l/2)(τf − τr/d); M1: τq = (l/2)(τf + τr/d);
    M3: τq = −(l/2)(τf + τr/d)."""
    arm, d = vehicle.arm_length, vehicle.drag_thrust_ratio
    forms = dependent_torque_closed_forms(vehicle)
    tf, tr = 40.0, 0.3
    assert forms[2][1](tf, 0, 0.7, tr) == pytest.approx(arm / 2 * (tf - tr / d), rel=1e-12)
    assert forms[4][1](tf, 0, 0.7, tr) == pytest.approx(-arm / 2 * (tf - tr / d), rel=1e-12)
    assert forms[1][1](tf, 0.7, 0, tr) == pytest.approx(arm / 2 * (tf + tr / d), rel=1e-12)
    assert forms[3][1](tf, 0.7, 0, tr) == pytest.approx(-arm / 2 * (tf + tr / d), rel=1e-12)


@pytest.mark.parametrize("failed", [1, 2, 3, 4])
def test_torque_map_for_a_failed_rotor(vehicle, rng, failed):
    tm = TorqueMap.build(vehicle, failed)
    assert tm.failed_rotor == failed
    dep_index, dep_fn = dependent_torque_closed_forms(vehicle)[failed]
    indep_index = 1 - dep_index  # τq for M2/M4, τp for M1/M3
    assert tm.input_indices == (indep_index, 2)
    assert tm.input_names == (("tau_p", "tau_q")[indep_index], "tau_r")
    assert tm.c.shape == (3,) and tm.B.shape == (3, 2)
    tf = rng.uniform(30, 60, 6)
    w = rng.normal(scale=0.5, size=(6, 2))
    f = tm.rotor_thrusts(tf, w)
    assert f.shape == (6, 4)
    np.testing.assert_array_equal(f[:, failed - 1], 0.0)
    wrench = wrench_from_thrusts(f, vehicle)
    np.testing.assert_allclose(wrench[:, 0], tf, rtol=1e-12)
    np.testing.assert_allclose(wrench[:, 1 + indep_index], w[:, 0], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(wrench[:, 3], w[:, 1], rtol=1e-10, atol=1e-12)
    torques = tm.torques(tf, w)
    np.testing.assert_allclose(wrench[:, 1:], torques, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(torques, tf[:, None] * tm.c + w @ tm.B.T, rtol=1e-14)
    args = [tf, 0 * tf, 0 * tf, w[:, 1]]
    args[1 + indep_index] = w[:, 0]
    np.testing.assert_allclose(wrench[:, 1 + dep_index], dep_fn(*args), rtol=1e-10, atol=1e-12)


def test_m2_is_the_seeds_eq3(paper_vehicle):
    """The seed's case (Section VII vehicle): inputs (τq, τr), τp = l f4 = (l/2)(τf − τr/d)."""
    vehicle = paper_vehicle
    arm, d = vehicle.arm_length, vehicle.drag_thrust_ratio
    tm = TorqueMap.build(vehicle, 2)
    np.testing.assert_allclose(tm.c, [arm / 2, 0, 0], rtol=1e-14)
    np.testing.assert_allclose(tm.B, [[0, -arm / (2 * d)], [1, 0], [0, 1]], rtol=1e-14, atol=1e-16)
    f = tm.rotor_thrusts(np.array([44.0]), np.array([[0.1, 0.2]]))[0]
    assert wrench_from_thrusts(f, vehicle)[1] == pytest.approx(arm * f[3], rel=1e-14)


def test_nominal_torque_map(vehicle, rng):
    tm = TorqueMap.build(vehicle, None)
    np.testing.assert_array_equal(tm.c, 0)
    np.testing.assert_array_equal(tm.B, np.eye(3))
    assert tm.input_names == ("tau_p", "tau_q", "tau_r")
    tf, w = np.array([44.0]), rng.normal(size=(1, 3))
    f = tm.rotor_thrusts(tf, w)
    np.testing.assert_allclose(wrench_from_thrusts(f, vehicle)[0], [44.0, *w[0]], rtol=1e-12, atol=1e-13)


@pytest.mark.parametrize("bad", [0, 5, -1, "2", 2.5])
def test_torque_map_rejects_bad_rotor(vehicle, bad):
    with pytest.raises(ParameterError, match="failed_rotor"):
        TorqueMap.build(vehicle, bad)
