"""The residual diagnoser (ftquad_sim.diagnosis) without ROS: isolation, latency, no false alarms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ftquad_control.headless import build_follower
from ftquad_control.scenario import CONFIG_DIR, Scenario
from ftquad_sim.diagnosis import DiagnoserParams, ResidualDiagnoser
from ftquad_sim.mixing import mixer_matrix
from ftquad_sim.plant import NoiseParams, Plant
from ftquad_sim.rotors import RotorParams
from ftquad_sim.vehicle import ParameterError, VehicleParams

NOISE = {"noise.attitude": 0.001, "noise.body_rate": 0.002, "noise.position": 0.005, "noise.velocity": 0.005}
T = 0.002


def open_loop(rotor: int, health: float, fault_tick: int, ticks: int, noise: NoiseParams | None = None,
              rotors: RotorParams | None = None, params: DiagnoserParams | None = None, command=None):
    """Hover-ish flight with constant rotor commands; rotor fails at ``fault_tick``."""
    v = VehicleParams()
    rotors = rotors or RotorParams()
    plant = Plant(v, rotors, np.zeros(12), noise)
    diag = ResidualDiagnoser(v, rotors, T, params or DiagnoserParams(body_rate_noise=noise.body_rate if noise else 0))
    cmd = np.full(4, v.hover_thrust / 4) if command is None else np.asarray(command, float)
    previous = None
    detected = None
    for k in range(ticks):
        if rotor and k == fault_tick:
            h = np.ones(4)
            h[rotor - 1] = health
            plant.set_health(h)
        step = diag.update(plant.measure()[0, 3:6], previous)
        if step.detected_now:
            detected = (k, diag.detected_rotor, step)
        previous = cmd
        for _ in range(2):
            plant.step(cmd, T / 2)
    return detected, diag


def closed_loop(scenario: Scenario, rotor: int, health: float, fault_time: float, duration: float):
    """The headless loop with the diagnoser announcing to the follower (announce: diagnosed)."""
    plant = Plant(scenario.vehicle, scenario.rotors, scenario.initial_state, scenario.noise)
    follower = build_follower(scenario)
    diag = ResidualDiagnoser(scenario.vehicle, scenario.rotors, scenario.control_period,
                             DiagnoserParams.from_params(scenario.params))
    period = scenario.control_period
    substeps = int(round(period / scenario.plant_step))
    previous, detections, injected = None, [], False
    for k in range(int(round(duration / period)) + 1):
        t = k * period
        if rotor and not injected and t + 1e-12 >= fault_time:
            h = np.ones(4)
            h[rotor - 1] = health
            plant.set_health(h)
            injected = True
        measured = plant.measure()
        step = diag.update(measured[0, 3:6], previous)
        if step.detected_now:
            detections.append((t, diag.detected_rotor, step))
            follower.announce_fault(diag.detected_rotor)
        cmd = follower.step(measured)
        previous = cmd.rotor_thrusts[0].copy()
        for _ in range(substeps):
            plant.step(cmd.rotor_thrusts, scenario.plant_step)
    return detections, diag


# --- model and signatures -------------------------------------------------------------------

def test_fault_free_prediction_is_exact_to_rounding():
    v = VehicleParams()
    plant = Plant(v, RotorParams(), np.r_[0.1, -0.2, 0.3, 0.5, -0.4, 3.0, np.zeros(6)])
    diag = ResidualDiagnoser(v, RotorParams(), T, DiagnoserParams(substeps=2))
    cmd = np.array([10.0, 12.0, 11.0, 13.0])
    previous = None
    for _ in range(20):
        step = diag.update(plant.state[0, 3:6], previous)
        previous = cmd
        plant.step(cmd, T / 2)
        plant.step(cmd, T / 2)
    assert np.max(np.abs(step.residual)) < 1e-12
    assert diag.detected_rotor == 0


def test_rotor_signatures_are_the_mixer_columns_and_distinct():
    v = VehicleParams()
    cols = mixer_matrix(v)[1:, :]
    # Loss of rotor i: Δτ = −f_i · column i. M2: (l, 0, d) f2, as the module docstring says.
    assert np.allclose(-cols[:, 1], [v.arm_length, 0.0, v.drag_thrust_ratio])
    normed = -(cols / v.inertia[:, None]).T
    normed /= np.linalg.norm(normed, axis=1, keepdims=True)
    gram = normed @ normed.T
    off = gram[~np.eye(4, dtype=bool)]
    # M1/M2 (and every pair of neighbours) are nearly orthogonal; opposite rotors (M1/M3, M2/M4)
    # are nearly opposite, told apart by the sign of the loss estimate (a loss is a_i > 0).
    assert np.all((np.abs(off) < 0.1) | (off < -0.95))
    assert gram[0, 2] < -0.95 and gram[1, 3] < -0.95


@pytest.mark.parametrize("rotor", [1, 2, 3, 4])
@pytest.mark.parametrize("health", [0.0, 0.3])
def test_each_rotor_is_isolated_at_the_nominal_latency(rotor, health):
    detected, diag = open_loop(rotor, health, fault_tick=20, ticks=60)
    assert detected is not None and detected[1] == rotor
    latency = (detected[0] - 20) * T
    nominal = diag.params.nominal_latency(1 - health, T)
    assert latency == pytest.approx(nominal, abs=1e-12)
    assert latency <= diag.params.latency_bound(T)


def test_motor_lag_is_in_the_model():
    lag = RotorParams(time_constant=0.03)
    cmd = np.array([12.0, 10.0, 12.0, 10.0])
    detected, diag = open_loop(0, 1.0, 0, 200, rotors=lag, command=cmd)
    assert detected is None
    detected, _ = open_loop(3, 0.0, 100, 200, rotors=lag, command=cmd)
    assert detected is not None and detected[1] == 3


def test_small_losses_are_not_announced_and_a_switched_off_rotor_has_no_signature():
    detected, _ = open_loop(2, 0.7, 20, 200)  # 30 % loss < min_loss = 45 %
    assert detected is None
    cmd = np.array([11.0, 0.0, 11.0, 11.0])  # the three-rotor law commands M2 to zero
    detected, _ = open_loop(2, 0.0, 20, 200, command=cmd)
    assert detected is None


def test_gaps_restart_the_window():
    v = VehicleParams()
    diag = ResidualDiagnoser(v, RotorParams(), T)
    hover = np.full(4, v.hover_thrust / 4)
    diag.update(np.zeros(3), None)
    diag.update(np.zeros(3), hover)
    assert len(diag._window) == 1
    diag.update(np.zeros(3), None)
    assert len(diag._window) == 0
    assert diag.update(np.array([np.nan, 0.0, 0.0]), hover).best_rotor == 0


# --- closed loop with noise -----------------------------------------------------------------

@pytest.fixture(scope="module")
def noisy_midflight():
    return Scenario.from_file(CONFIG_DIR / "midflight_fault.yaml", {**NOISE, "fault.rotor": 0})


@pytest.mark.parametrize(("rotor", "health"), [(2, 0.0), (3, 0.2)])
def test_closed_loop_detection_with_noise_within_the_bound(noisy_midflight, rotor, health):
    detections, diag = closed_loop(noisy_midflight, rotor, health, fault_time=0.3, duration=0.36)
    assert len(detections) == 1
    t, found, step = detections[0]
    assert found == rotor
    assert 0 < t - 0.3 <= diag.params.latency_bound(T) + 1e-12
    assert step.loss_estimate >= diag.params.min_loss and step.match >= diag.params.min_match


def test_no_false_alarm_in_fault_free_noisy_flight(noisy_midflight):
    detections, diag = closed_loop(noisy_midflight, 0, 1.0, fault_time=math.inf, duration=2.0)
    assert detections == []


# --- parameters -----------------------------------------------------------------------------

@pytest.mark.parametrize(("field", "value", "text"), [
    ("window", 0, "diagnoser.window: must be an integer ≥ 1"),
    ("persistence", 1.5, "diagnoser.persistence"),
    ("min_loss", 0.0, r"diagnoser.min_loss: must be in \(0.0, 1.0\]"),
    ("min_match", 1.2, r"diagnoser.min_match: must be in \[0.0, 1.0\]"),
    ("body_rate_noise", -1.0, "diagnoser.body_rate_noise"),
    ("residual_floor", 0.0, "diagnoser.residual_floor"),
])
def test_bad_tuning_names_the_field(field, value, text):
    with pytest.raises(ParameterError, match=text):
        DiagnoserParams(**{field: value})


def test_params_from_flat_keys_default_to_the_plant_noise():
    p = DiagnoserParams.from_params({"noise.body_rate": 0.003, "diagnoser.window": 8, "diagnoser.min_loss": 1})
    assert p.body_rate_noise == 0.003 and p.window == 8 and p.min_loss == 1.0
    explicit = DiagnoserParams.from_params({"noise.body_rate": 0.003, "diagnoser.body_rate_noise": 0.0})
    assert explicit.body_rate_noise == 0
    assert p.latency_bound(T) == pytest.approx((8 + 3 - 1) * T)
    assert p.nominal_latency(0.4, T) == math.inf
