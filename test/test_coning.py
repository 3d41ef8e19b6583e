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
from ftquad_control.coning import OPPOSITE_ROTOR, coning_attitude, coning_equilibrium
from ftquad_control.gains import Gains
from ftquad_control.paths import path_from_params
from ftquad_control.speed_profile import SpeedProfile
from ftquad_control.three_rotor_law import ThreeRotorLaw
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
