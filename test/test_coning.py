"""The coning (relaxed-hover) equilibrium and the proposition behind it, against independent references.

- The seed's three-rotor law, on Γ* along a straight line at constant speed, commands the rotor
  opposite the failed one to exactly 0 N whatever the spin rate (the proposition in coning.py).
- ``coning_equilibrium`` is checked against the plant: flown open loop with its constant rotor
  thrusts from its state, the body rates stay constant, the height stays put and the centre of mass
  runs the predicted circle.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from ftquad_control.geometry.paths import path_from_params
from ftquad_control.geometry.speed_profile import SpeedProfile
from ftquad_control.laws.coning import OPPOSITE_ROTOR, coning_attitude, coning_equilibrium
from ftquad_control.laws.gains import Gains
from ftquad_control.laws.three_rotor_law import ThreeRotorLaw
from ftquad_sim.plant import Plant
from ftquad_sim.rotors import RotorParams
from ftquad_sim.vehicle import ParameterError, VehicleParams

VEHICLE = VehicleParams()


@pytest.mark.parametrize("failed", [1, 2, 3, 4])
@pytest.mark.parametrize("spin", [0.5, 4.0, 9.5, -7.0])
def test_on_the_path_manifold_the_seed_law_puts_the_opposite_rotor_at_zero(failed, spin):
    """Straight line, constant speed, on the line, thrust exactly what the motion needs, ω = (0, 0, r):
    the state is on Γ* and the law's own rotor command for the opposite rotor is 0 N."""
    speed = 0.3
    direction = np.array([1.0, 0.0, 0.0])
    path = path_from_params({"path.type": "line", "path.point": [0.0, 0.0, -3.0],
                             "path.direction": direction.tolist()})
    law = ThreeRotorLaw(VEHICLE, path, SpeedProfile(speed), Gains(), failed_rotor=failed)
    velocity = speed * direction
    # m v̇ = m g e3 − k_t v − τf R e3 = 0  ⇒  τf R e3 = m g e3 − k_t v (R e3 = (C1S2C3 + S1S3, C1S2S3 − S1C3, C1C2)).
    need = VEHICLE.mass * VEHICLE.gravity * np.array([0.0, 0.0, 1.0]) - VEHICLE.translational_drag * velocity
    thrust = float(np.linalg.norm(need))
    b3 = need / thrust
    theta = math.asin(b3[0])  # ψ = 0: R e3 = (C1 S2, −S1, C1 C2)
    phi = math.asin(-b3[1] / math.cos(theta))
    x = np.zeros(14)
    x[0:2] = phi, theta
    x[5] = spin
    x[6:9] = [1.0, 0.0, -3.0]
    x[9:12] = velocity
    x[12] = thrust
    out = law.control(x[None])
    assert out.linearization.status[0] == 0
    assert out.linearization.distance[0] < 1e-12
    f = out.rotor_thrusts[0]
    assert abs(f[OPPOSITE_ROTOR[failed] - 1]) < 1e-9
    assert f[failed - 1] == 0.0
    # The adjacent rotors carry the thrust (sanity: the command is not trivially zero).
    assert f.sum() == pytest.approx(thrust, rel=1e-9)


def test_zero_bias_is_the_seeds_equilibrium():
    eq = coning_equilibrium(VEHICLE, 2, 0.0)
    expected = VEHICLE.drag_thrust_ratio * VEHICLE.hover_thrust / VEHICLE.rotational_drag
    assert eq.body_rates == pytest.approx([0.0, 0.0, expected], abs=1e-12)
    assert eq.tilt == pytest.approx(0.0, abs=1e-12)
    assert eq.orbit_radius == pytest.approx(0.0, abs=1e-15)
    assert eq.total_thrust == pytest.approx(VEHICLE.hover_thrust, rel=1e-12)


@pytest.mark.parametrize("failed", [1, 2, 3, 4])
def test_the_equilibrium_is_steady_in_the_plant(failed):
    """Open loop in the plant (RK4, 1 ms) from the equilibrium state: ω stays, z stays, the orbit is a circle."""
    bias = 0.5
    eq = coning_equilibrium(VEHICLE, failed, bias)
    assert eq.rotor_thrusts[OPPOSITE_ROTOR[failed] - 1] == bias
    assert eq.tilt > 0.0
    attitude = coning_attitude(eq, yaw=0.3)
    state = np.zeros(12)
    state[0:3] = attitude
    state[3:6] = eq.body_rates
    # Start on the circle with its velocity: y = −a_h/Ω², v = −(Ω e3 × a_h)/Ω² (spin about world +z),
    # a_h the horizontal thrust acceleration −(τf/m) (R e3)_h.
    from ftquad_sim.dynamics import thrust_direction

    b3 = np.asarray(thrust_direction(*attitude)).reshape(3)
    a_h = -(eq.total_thrust / VEHICLE.mass) * np.array([b3[0], b3[1], 0.0])
    omega_world_z = math.copysign(eq.spin_rate, eq.body_rates[2])
    centre = np.array([0.0, 0.0, -3.0])
    state[6:9] = centre - a_h / eq.spin_rate**2
    state[9:12] = -np.cross([0.0, 0.0, omega_world_z], a_h) / eq.spin_rate**2
    plant = Plant(VEHICLE, RotorParams(), state, initial_thrusts=eq.rotor_thrusts)
    radii, rates, heights = [], [], []
    for _ in range(4000):  # 4 s
        plant.step(eq.rotor_thrusts, 0.001)
        s = plant.state[0]
        rates.append(s[3:6].copy())
        radii.append(math.hypot(s[6] - centre[0], s[7] - centre[1]))
        heights.append(s[8] - centre[2])
    rates = np.array(rates)
    assert np.max(np.abs(rates - eq.body_rates)) < 1e-9 * eq.spin_rate
    assert np.max(np.abs(heights)) < 1e-6
    radii = np.array(radii)
    # Drag makes the start slightly off the exact orbit; the circle holds to a few per cent.
    assert radii.min() > 0.9 * eq.orbit_radius
    assert radii.max() < 1.1 * eq.orbit_radius


def test_a_bias_shifts_spin_and_tilt_as_the_torque_balance_says():
    """M2 dead, f4 = δ: r̄ = d(τf − 2δ)/k_r (yaw balance, exact for I_x = I_y), and the tilt grows with δ."""
    small, large = coning_equilibrium(VEHICLE, 2, 0.25), coning_equilibrium(VEHICLE, 2, 1.0)
    for eq in (small, large):
        r = eq.body_rates[2]
        assert r == pytest.approx(VEHICLE.drag_thrust_ratio * (eq.total_thrust - 2 * eq.bias)
                                  / VEHICLE.rotational_drag, rel=1e-10)
        assert eq.total_thrust * math.cos(eq.tilt) == pytest.approx(VEHICLE.hover_thrust, rel=1e-12)
    assert large.tilt > 3.5 * small.tilt
    assert large.orbit_radius > small.orbit_radius > 0.0


@pytest.mark.parametrize("bad", [-0.1, math.nan, 1e6])
def test_a_bias_outside_the_range_is_refused_naming_it(bad):
    with pytest.raises(ParameterError, match="bias"):
        coning_equilibrium(VEHICLE, 2, bad)


def test_an_unknown_rotor_is_refused():
    with pytest.raises(ParameterError, match="failed_rotor"):
        coning_equilibrium(VEHICLE, 5, 0.5)


# --- the coning reference of the feasible three-rotor law -------------------------------------------

from ftquad_control.compiled.api import CompiledLaw  # noqa: E402
from ftquad_control.headless import simulate  # noqa: E402
from ftquad_control.laws.coning import ConingSettings, coning_reference  # noqa: E402
from ftquad_control.scenario import CONFIG_DIR, Scenario  # noqa: E402

PAPER_PATH = path_from_params({"path.type": "paper_curve"})


def random_states(n: int, seed: int, spin: float | None = None) -> np.ndarray:
    """Extended states near the paper curve: small attitude, body rates with a spin, hover-ish thrust."""
    rng = np.random.default_rng(seed)
    lam = rng.uniform(-1.0, 3.0, n)
    x = np.zeros((n, 14))
    x[:, 0:2] = rng.normal(0.0, 0.05, (n, 2))
    x[:, 2] = rng.uniform(-np.pi, np.pi, n)
    x[:, 3:5] = rng.normal(0.0, 0.1, (n, 2))
    x[:, 5] = rng.uniform(-9.5, 9.5, n) if spin is None else spin
    x[:, 6:9] = np.stack([lam, np.cos(lam), np.sin(lam) + 3.0], axis=1) + rng.normal(0.0, 0.05, (n, 3))
    x[:, 9:12] = rng.normal(0.0, 0.2, (n, 3))
    x[:, 12] = VEHICLE.hover_thrust * rng.uniform(0.9, 1.1, n)
    x[:, 13] = rng.normal(0.0, 1.0, n)
    return x


@pytest.mark.parametrize("failed", [1, 2, 3, 4])
def test_a_zero_bias_and_a_still_body_leave_the_seed_law_bit_for_bit(failed):
    """Bias 0 is the seed's law; with a bias, a body that does not spin (r = 0) gets no reference either."""
    seed_law = ThreeRotorLaw(VEHICLE, PAPER_PATH, SpeedProfile(0.3), Gains(), failed)
    zero = ThreeRotorLaw(VEHICLE, PAPER_PATH, SpeedProfile(0.3), Gains(), failed, coning=ConingSettings(0.0))
    biased = ThreeRotorLaw(VEHICLE, PAPER_PATH, SpeedProfile(0.3), Gains(), failed, coning=ConingSettings(0.5))
    x = random_states(16, failed)
    reference = seed_law.control(x)
    assert np.array_equal(zero.control(x).rotor_thrusts, reference.rotor_thrusts)
    still = x.copy()
    still[:, 5] = 0.0
    assert np.array_equal(biased.control(still).inputs, seed_law.control(still).inputs)
    # ... and with a spin it does change the command (the test could fail).
    assert not np.allclose(biased.control(x).inputs, reference.inputs)


@pytest.mark.parametrize("failed", [1, 2, 3, 4])
def test_the_engines_agree_on_the_coning_law(failed):
    law = ThreeRotorLaw(VEHICLE, PAPER_PATH, SpeedProfile(0.3), Gains(), failed, coning=ConingSettings(0.5, 4.0))
    x = random_states(32, 10 + failed)
    ref, fast = law.control(x), CompiledLaw(law).control(x)
    np.testing.assert_allclose(fast.linearization.reference, ref.linearization.reference, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(fast.inputs, ref.inputs, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(fast.rotor_thrusts, ref.rotor_thrusts, rtol=1e-10, atol=1e-9)


@pytest.mark.parametrize("failed", [2, 1])
def test_the_reference_is_the_orbit_the_plant_flies(failed):
    """Independent check of the reference chain: fly the exact coning equilibrium open loop in the plant and
    compare the reference offsets δy, δy′, δy″ computed at each state with the plant's own orbit (position,
    velocity and acceleration about the centre). The reference is first order in the tilt: a few per cent."""
    bias = 0.5
    eq = coning_equilibrium(VEHICLE, failed, bias)
    from ftquad_sim.dynamics import thrust_direction

    attitude = coning_attitude(eq, yaw=0.7)
    b3 = np.asarray(thrust_direction(*attitude)).reshape(3)
    a_h = -(eq.total_thrust / VEHICLE.mass) * np.array([b3[0], b3[1], 0.0])
    omega_z = math.copysign(eq.spin_rate, eq.body_rates[2])
    state = np.zeros(12)
    state[0:3], state[3:6] = attitude, eq.body_rates
    state[6:9] = -a_h / eq.spin_rate**2
    state[9:12] = -np.cross([0.0, 0.0, omega_z], a_h) / eq.spin_rate**2
    plant = Plant(VEHICLE, RotorParams(), state, initial_thrusts=eq.rotor_thrusts)
    settings = ConingSettings(bias, 4.0)
    errors = {0: [], 1: [], 2: []}
    previous_velocity = None
    for k in range(1500):
        plant.step(eq.rotor_thrusts, 0.001)
        s = plant.state[0]
        x = np.concatenate([s, [eq.total_thrust, 0.0]])[None]
        offsets = coning_reference(x, np.eye(3)[None], VEHICLE, failed, settings)[0]  # rows: x, y, z components
        horizontal = np.array([1.0, 1.0, 0.0])
        scale = eq.orbit_radius
        errors[0].append(np.linalg.norm((offsets[:, 0] - s[6:9]) * horizontal) / scale)
        errors[1].append(np.linalg.norm((offsets[:, 1] - s[9:12]) * horizontal) / (scale * eq.spin_rate))
        if previous_velocity is not None and k > 10:
            acceleration = (s[9:12] - previous_velocity) / 0.001
            errors[2].append(np.linalg.norm((offsets[:, 2] - acceleration) * horizontal) / (scale * eq.spin_rate**2))
        previous_velocity = s[9:12].copy()
    for order, values in errors.items():
        assert max(values) < 0.05, (order, max(values))


def test_paper_scenario_with_real_rotors_converges_with_the_coning_law_and_not_with_the_seed():
    """config/paper_limited.yaml (thrust in [0, 30] N, M2 dead from t = 0, 2.4 m off the path)."""
    sc = Scenario.from_file(CONFIG_DIR / "paper_limited.yaml")
    run = simulate(sc)
    assert run.end[0].label == "completed"
    assert run.distance[-1, 0] <= 1e-3
    last = run.time >= run.time[-1] * 2 / 3
    assert abs(run.speed[last, 0].mean() - 0.3) <= 1e-3
    assert np.all(run.rotor_command >= 0.0) and np.all(run.rotor_command <= 30.0)
    assert run.rotor_command[last, 0, 3].mean() == pytest.approx(0.5, abs=0.1)  # M4 holds the bias, not 0 N
    seed = simulate(Scenario.from_file(CONFIG_DIR / "paper_limited.yaml", {"controller.coning_bias": 0.0}))
    assert seed.end[0].label == "diverged"


def test_the_engines_agree_in_closed_loop_with_the_coning_law():
    sc = Scenario.from_file(CONFIG_DIR / "paper_limited.yaml",
                            {"sim.duration": 0.6, "initial.body_rates": [0.0, 0.0, 9.3],
                             "initial.position": [0.0, 1.0, 3.0]})
    a, b = simulate(sc, engine="numpy"), simulate(sc, engine="compiled")
    assert np.max(np.abs(a.state[:, :, 6:9] - b.state[:, :, 6:9])) < 1e-9
    assert np.max(np.abs(a.rotor_command - b.rotor_command)) < 1e-7
