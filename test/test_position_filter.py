"""The follower's complementary position filter (controller.position_filter_bandwidth): exact on smooth motion,
the noise reduction its formula promises, both engines alike, and in closed loop what it changes (the law's view
of the error) and what it does not (the true error)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ftquad_control.follower.command import position_filter_gain
from ftquad_control.headless import build_follower, simulate
from ftquad_control.scenario import CONFIG_DIR, Scenario, ScenarioError

T = 0.002
NOISE = {"noise.position": 0.005, "noise.velocity": 0.005, "noise.attitude": 0.001, "noise.body_rate": 0.002}


def _follower(bandwidth: float):
    sc = Scenario.from_file(CONFIG_DIR / "realistic.yaml", {"controller.position_filter_bandwidth": bandwidth})
    return build_follower(sc, size=1, engine="numpy")


def test_on_constant_acceleration_the_estimate_is_the_true_position():
    """The trapezoid carries p exactly when the velocity is linear in time, so without noise p̂ = p for any g."""
    follower = _follower(2.0)
    p0, v0, a = np.array([0.3, -1.0, 2.0]), np.array([0.5, 0.1, -0.2]), np.array([0.2, -0.4, 0.05])
    worst = 0.0
    for k in range(2000):
        t = k * T
        p, v = p0 + v0 * t + 0.5 * a * t * t, v0 + a * t
        estimate = follower.filter_position(p[None], v[None])
        worst = max(worst, float(np.max(np.abs(estimate[0] - p))))
    assert worst < 1e-12


@pytest.mark.parametrize("bandwidth", [1.0, 2.0, 5.0])
def test_white_position_noise_is_cut_as_the_formula_says(bandwidth):
    """σ(p̂ − p) = σ_p √(g/(2 − g)) for white position noise (the stationary variance of the filter's AR(1) error)."""
    follower = _follower(bandwidth)
    g = position_filter_gain(bandwidth, T)
    rng = np.random.default_rng(3)
    sigma, errors = 0.005, []
    v = np.array([0.3, 0.0, 0.0])
    for k in range(60000):
        p = v * k * T
        estimate = follower.filter_position((p + rng.normal(0.0, sigma, 3))[None], v[None])
        if k > 5.0 / (bandwidth * T):  # past the start-up transient
            errors.append(estimate[0] - p)
    measured = np.std(np.array(errors))
    assert measured == pytest.approx(sigma * math.sqrt(g / (2.0 - g)), rel=0.1)
    assert measured < 0.1 * sigma


def test_the_gain_is_zero_when_off_and_one_minus_exp_otherwise():
    assert position_filter_gain(0.0, T) == 0.0
    assert position_filter_gain(2.0, T) == pytest.approx(1.0 - math.exp(-2.0 * T), rel=1e-12)
    assert _follower(0.0).position_gain == 0.0


def test_a_non_finite_measurement_restarts_the_filter_from_the_next_one():
    follower = _follower(2.0)
    v = np.zeros((1, 3))
    follower.filter_position(np.array([[1.0, 2.0, 3.0]]), v)
    assert np.all(np.isnan(follower.filter_position(np.array([[np.nan, 2.0, 3.0]]), v)[0, 0]))
    assert np.array_equal(follower.filter_position(np.array([[4.0, 5.0, 6.0]]), v)[0], [4.0, 5.0, 6.0])


def test_the_engines_agree_with_the_filter_and_noise():
    sc = Scenario.from_file(CONFIG_DIR / "realistic.yaml", {**NOISE, "controller.position_filter_bandwidth": 2.0,
                                                           "fault.time": 0.3, "fault.detection_delay": 0.014,
                                                           "sim.duration": 0.8, "controller.recovery_duration": 0.0})
    a, b = simulate(sc, engine="numpy"), simulate(sc, engine="compiled")
    assert np.max(np.abs(a.state[:, :, 6:9] - b.state[:, :, 6:9])) < 1e-9
    assert np.max(np.abs(a.rotor_command - b.rotor_command)) < 1e-7


def test_off_is_the_measured_position_bit_for_bit():
    """paper_limited.yaml sets no filter: the default is off, and off is the run without the filter's code."""
    sc = Scenario.from_file(CONFIG_DIR / "paper_limited.yaml", {**NOISE, "sim.duration": 0.5})
    assert sc.position_filter_bandwidth == 0.0
    explicit = Scenario.from_file(CONFIG_DIR / "paper_limited.yaml", {**NOISE, "sim.duration": 0.5,
                                                                      "controller.position_filter_bandwidth": 0.0})
    on = Scenario.from_file(CONFIG_DIR / "paper_limited.yaml", {**NOISE, "sim.duration": 0.5,
                                                                "controller.position_filter_bandwidth": 2.0})
    assert np.array_equal(simulate(sc).rotor_command, simulate(explicit).rotor_command)
    assert not np.array_equal(simulate(sc).rotor_command, simulate(on).rotor_command)


def _true_distance(scenario: Scenario, position: np.ndarray, lam: float) -> float:
    """Distance of the true position to the path, by dense sampling near the law's λ* (independent of the law)."""
    grid = lam + np.linspace(-0.05, 0.05, 401)
    points = np.array(scenario.path.sample(grid)).reshape(len(grid), 3)
    return float(np.min(np.linalg.norm(points - position, axis=1)))


def test_in_closed_loop_the_filter_changes_the_laws_view_not_the_flight():
    """realistic + diagnoser + diagnosed_fault.yaml's sensor noise. The transversal error the law reports is
    measured through the 5 mm position noise (≈ 2 cm at worst in the last third); with the filter at 2 rad/s
    the law's own view drops below 5 mm. The true vehicle is within 2 mm of the path either way: the filter
    does not make it fly closer (docs/feasible_control.md §5)."""
    reported, true = {}, {}
    for bandwidth in (0.0, 2.0):
        sc = Scenario.from_file(CONFIG_DIR / "realistic.yaml",
                                {**NOISE, "diagnoser.announce": "diagnosed", "sim.duration": 30.0,
                                 "controller.position_filter_bandwidth": bandwidth})
        run = simulate(sc)
        third = run.time >= 20.0
        reported[bandwidth] = float(np.max(run.distance[third, 0]))
        true[bandwidth] = max(_true_distance(sc, run.state[k, 0, 6:9], run.lam[k, 0])
                              for k in np.flatnonzero(third)[::50])
    assert reported[0.0] > 0.01
    assert reported[2.0] < 0.005
    assert true[0.0] < 0.002 and true[2.0] < 0.002


def test_a_negative_bandwidth_is_refused_naming_the_range():
    with pytest.raises(ScenarioError, match=r"controller.position_filter_bandwidth.*\[0.0, 100.0\]"):
        Scenario.from_file(CONFIG_DIR / "realistic.yaml", {"controller.position_filter_bandwidth": -1.0})
