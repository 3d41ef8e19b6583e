"""Rigid-body dynamics, RK4 and the plant, against independent physics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ftquad_sim.dynamics import (
    body_rate_derivative,
    euler_rates,
    hover_state,
    rk4_step,
    rotation_matrix,
    state_derivative,
    thrust_direction,
)
from ftquad_sim.mixing import mixer_matrix
from ftquad_sim.plant import Plant
from ftquad_sim.rotors import RotorParams


def elementary_rotation(axis: int, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    if axis == 0:
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == 1:
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def zyx(phi, theta, psi) -> np.ndarray:
    """Body-to-world R = Rz(ψ) Ry(θ) Rx(φ) from elementary rotations."""
    return elementary_rotation(2, psi) @ elementary_rotation(1, theta) @ elementary_rotation(0, phi)


def hat(w) -> np.ndarray:
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def test_rotation_matrix_is_zyx_product(rng):
    for _ in range(10):
        phi, theta, psi = rng.uniform(-1.4, 1.4), rng.uniform(-1.4, 1.4), rng.uniform(-math.pi, math.pi)
        R = rotation_matrix(phi, theta, psi)
        np.testing.assert_allclose(R, zyx(phi, theta, psi), atol=1e-15)
        np.testing.assert_allclose(thrust_direction(phi, theta, psi), zyx(phi, theta, psi)[:, 2], atol=1e-15)
    # batch
    angles = rng.uniform(-1, 1, (3, 2, 3))
    Rb = rotation_matrix(angles[..., 0], angles[..., 1], angles[..., 2])
    assert Rb.shape == (3, 2, 3, 3)
    np.testing.assert_allclose(Rb[2, 1], zyx(*angles[2, 1]), atol=1e-15)


def test_euler_rates_are_the_kinematics_of_R(rng):
    """Ṙ = R [ω]× (body rates in the body frame): central differences of R along the Euler rates."""
    for _ in range(6):
        ang = np.array([rng.uniform(-1, 1), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)])
        omega = rng.normal(size=3)
        rates = euler_rates(ang[0], ang[1], *omega)
        h = 1e-6
        dR = (zyx(*(ang + h * rates)) - zyx(*(ang - h * rates))) / (2 * h)
        np.testing.assert_allclose(dR, zyx(*ang) @ hat(omega), atol=1e-8)


def test_euler_equations_and_energy_balance(vehicle, rng):
    """I ω̇ = −ω × Iω − k_r ω + τ (independent cross product), and the gyroscopic part does no work:
    d/dt ½ωᵀIω = ωᵀ(τ − k_r ω)."""
    inertia = np.diag(vehicle.inertia)
    for _ in range(10):
        w, tau = rng.normal(scale=3, size=3), rng.normal(size=3)
        wdot = body_rate_derivative(w, tau, vehicle)
        expected = np.linalg.solve(inertia, -np.cross(w, inertia @ w) - vehicle.rotational_drag * w + tau)
        np.testing.assert_allclose(wdot, expected, rtol=1e-13, atol=1e-13)
        assert w @ inertia @ wdot == pytest.approx(w @ tau - vehicle.rotational_drag * w @ w, rel=1e-12, abs=1e-12)


def test_translational_dynamics_formula(vehicle, rng):
    """v̇ = g e3 − (k_t/m) v − (τf/m) R e3 (MISSION fact 1), R from elementary rotations."""
    for _ in range(10):
        x = rng.normal(size=12)
        x[:3] = rng.uniform(-1, 1, 3)
        wrench = np.array([rng.uniform(20, 60), *rng.normal(size=3)])
        dx = state_derivative(x, wrench, vehicle)
        R = zyx(*x[:3])
        expected = (np.array([0, 0, vehicle.gravity]) - vehicle.translational_drag / vehicle.mass * x[9:12]
                    - wrench[0] / vehicle.mass * R[:, 2])
        np.testing.assert_allclose(dx[9:12], expected, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(dx[6:9], x[9:12], rtol=0, atol=0)
        np.testing.assert_allclose(dx[:3], euler_rates(x[0], x[1], *x[3:6]), rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(dx[3:6], body_rate_derivative(x[3:6], wrench[1:], vehicle), rtol=1e-14)


def test_pitch_up_accelerates_backwards(vehicle):
    """FRD body, NED world: θ > 0 is nose up, which tilts the thrust (along −z_body) toward −x.
    With τf = m g: ẍ = −g sin θ < 0, z̈ = g (1 − cos θ) > 0 (loses lift, falls: +z is down)."""
    theta = 0.1
    x = hover_state()
    x[1] = theta
    dx = state_derivative(x, [vehicle.hover_thrust, 0, 0, 0], vehicle)
    assert dx[9] == pytest.approx(-vehicle.gravity * math.sin(theta), rel=1e-12)
    assert dx[9] < 0
    assert dx[10] == pytest.approx(0, abs=1e-15)
    assert dx[11] == pytest.approx(vehicle.gravity * (1 - math.cos(theta)), rel=1e-10)
    # roll right (φ > 0) tilts the thrust toward +y (east): ÿ = +g sin φ
    x = hover_state()
    x[0] = theta
    dx = state_derivative(x, [vehicle.hover_thrust, 0, 0, 0], vehicle)
    assert dx[10] == pytest.approx(vehicle.gravity * math.sin(theta), rel=1e-12)


@pytest.mark.parametrize("yaw", [0.0, 1.3, -2.8])
def test_hover_is_an_equilibrium(vehicle, yaw):
    x = hover_state(position=(1.0, -2.0, -3.0), yaw=yaw)
    assert x.shape == (12,) and x[2] == yaw and tuple(x[6:9]) == (1.0, -2.0, -3.0)
    dx = state_derivative(x, [vehicle.hover_thrust, 0.0, 0.0, 0.0], vehicle)
    np.testing.assert_allclose(dx, 0, atol=1e-14)
    # and more thrust climbs (−z)
    assert state_derivative(x, [1.1 * vehicle.hover_thrust, 0, 0, 0], vehicle)[11] < 0


def test_zero_input_body_rates_decay_lemma_vi1(vehicle):
    """Lemma VI.1 with p_i = I_i: V = I_x p² + I_y q² + I_z r² has V̇ = −2 k_r |ω|² (the gyroscopic
    terms cancel), so V̇ ≤ −2 (k_r/max I) V and V̇ ≥ −2 (k_r/min I) V: along an RK4 run with zero
    wrench, V(0) e^{−2 k_r t/min I} ≤ V(t) ≤ V(0) e^{−2 k_r t/max I} (= e^{−2 min(k_r/I_i) t})."""
    inertia = vehicle.inertia
    kr = vehicle.rotational_drag
    x = hover_state()
    x[3:6] = [2.0, -1.5, 3.0]
    x[0:2] = [0.2, -0.1]
    dt, steps = 0.01, 2000
    V0 = float(inertia @ x[3:6] ** 2)
    Vs = [V0]
    for _ in range(steps):
        x = rk4_step(x, np.zeros(4), dt, vehicle)
        Vs.append(float(inertia @ x[3:6] ** 2))
    t = dt * np.arange(steps + 1)
    Vs = np.array(Vs)
    upper = V0 * np.exp(-2 * kr * t / inertia.max())
    lower = V0 * np.exp(-2 * kr * t / inertia.min())
    assert np.all(Vs <= upper * (1 + 1e-9))
    assert np.all(Vs >= lower * (1 - 1e-9))
    assert np.all(np.diff(Vs) < 0)
    assert Vs[-1] < 1e-3 * V0  # exponential decay, 20 s ≈ 4.3 slowest time constants


def test_rk4_is_fourth_order(vehicle):
    """Error at T = 1 s vs a fine reference (dt = 1/6400): halving dt divides it by ≈ 2⁴ = 16, i.e.
    the observed order log2(e(dt)/e(dt/2)) is 4 (within 3.7..4.3; it approaches 4 from above)."""
    x0 = hover_state()
    x0[:6] = [0.3, -0.2, 0.5, 1.0, -2.0, 1.5]
    x0[9:12] = [1.0, 0.5, -0.3]
    wrench = np.array([1.05 * vehicle.hover_thrust, 0.02, -0.03, 0.01])

    def run(dt):
        x = x0.copy()
        for _ in range(int(round(1.0 / dt))):
            x = rk4_step(x, wrench, dt, vehicle)
        return x

    ref = run(1 / 6400)
    errors = [np.max(np.abs(run(dt) - ref)) for dt in (1 / 100, 1 / 200, 1 / 400)]
    orders = [math.log2(errors[0] / errors[1]), math.log2(errors[1] / errors[2])]
    for p in orders:
        assert 3.7 < p < 4.3, (errors, orders)


def test_batch_dimensions(vehicle, rng):
    xs = rng.normal(size=(2, 3, 12))
    xs[..., :3] = rng.uniform(-1, 1, (2, 3, 3))
    wrench = np.array([40.0, 0.1, -0.2, 0.05])
    out = state_derivative(xs, wrench, vehicle)
    assert out.shape == (2, 3, 12)
    for i in range(2):
        for j in range(3):
            np.testing.assert_allclose(out[i, j], state_derivative(xs[i, j], wrench, vehicle), rtol=1e-15)
    wrenches = rng.normal(size=(2, 3, 4)) + np.array([40.0, 0, 0, 0])
    out = rk4_step(xs, wrenches, 0.01, vehicle)
    np.testing.assert_allclose(out[1, 2], rk4_step(xs[1, 2], wrenches[1, 2], 0.01, vehicle), rtol=1e-15)


def test_plant_step_is_rk4_of_the_mixed_wrench(vehicle):
    x0 = hover_state(position=(0.0, 1.0, -2.0))
    x0[3:6] = [0.1, -0.2, 0.3]
    plant = Plant(vehicle, RotorParams(), np.stack([x0, x0]))
    cmd = np.array([[11.0, 10.0, 12.0, 11.5], [10.0, 10.0, 10.0, 10.0]])
    plant.step(cmd, 0.002)
    for i in range(2):
        expected = rk4_step(x0, mixer_matrix(vehicle) @ cmd[i], 0.002, vehicle)
        np.testing.assert_allclose(plant.state[i], expected, rtol=1e-14, atol=1e-15)
    assert plant.steps == 1 and plant.size == 2


def test_plant_health_scales_thrust(vehicle):
    x0 = hover_state()
    plant = Plant(vehicle, RotorParams(), x0)
    plant.set_health([1.0, 0.0, 1.0, 0.5])
    cmd = np.array([12.0, 11.0, 10.0, 9.0])
    plant.step(cmd, 0.001)
    np.testing.assert_allclose(plant.applied_thrusts()[0], [12.0, 0.0, 10.0, 4.5])
    expected = rk4_step(x0, mixer_matrix(vehicle) @ np.array([12.0, 0.0, 10.0, 4.5]), 0.001, vehicle)
    np.testing.assert_allclose(plant.state[0], expected, rtol=1e-14, atol=1e-15)
    with pytest.raises(ValueError, match="health"):
        plant.set_health([1.0, 1.2, 1.0, 1.0])


def test_plant_counts_saturation(vehicle):
    plant = Plant(vehicle, RotorParams(thrust_min=0.0, thrust_max=15.0), hover_state())
    for _ in range(3):
        plant.step(np.array([20.0, -1.0, 10.0, 15.0]), 0.001)
    np.testing.assert_array_equal(plant.saturated_steps[0], [3, 3, 0, 0])
    np.testing.assert_allclose(plant.applied_thrusts()[0], [15.0, 0.0, 10.0, 15.0])
    with pytest.raises(ValueError):
        plant.step(np.array([np.nan, 1.0, 1.0, 1.0]), 0.001)


def test_motor_lag_first_order_response(vehicle):
    """Step command f0 → f1 through the lag τ: f(t) = f1 + (f0 − f1) e^{−t/τ}.

    The plant integrates the lag with RK4, so after k steps it is exactly f1 + (f0 − f1) R(−z)^k,
    R the RK4 stability polynomial, z = dt/τ; that differs from the exponential by
    ≈ k z⁵/120 · |f0 − f1| e^{−kz} ≤ 6e-9 N here (z = 0.02, |f0 − f1| ≤ 11 N), hence atol 2e-8."""
    tau = 0.05
    f0 = vehicle.hover_thrust / 4
    plant = Plant(vehicle, RotorParams(time_constant=tau), hover_state())
    np.testing.assert_allclose(plant.rotor_thrust[0], f0)
    f1 = np.array([14.0, 9.0, 11.0, 0.0])
    dt = 0.001
    z = dt / tau
    stability = 1 - z + z**2 / 2 - z**3 / 6 + z**4 / 24
    for k in range(1, 201):
        plant.step(f1, dt)
        if k in (1, 10, 50, 200):
            exact = f1 + (f0 - f1) * math.exp(-k * z)
            np.testing.assert_allclose(plant.rotor_thrust[0], exact, rtol=0, atol=2e-8)
            np.testing.assert_allclose(plant.rotor_thrust[0], f1 + (f0 - f1) * stability**k, rtol=1e-13)
    assert np.all(np.abs(plant.rotor_thrust[0] - f1) < 0.02 * np.abs(f0 - f1))  # 4 τ: e^-4 ≈ 1.8 %
