"""The seed's Section VII scenario (config/paper.yaml) headless, shortened to 25 s of sim time.

Observed (25 s run, 2-core machine): transversal error ≈ 1e-5 m after 10 s; speed along the path
within 5e-5 m/s of 0.3 m/s after 20 s; yaw rate 9.42 rad/s at 20 s and 9.48 rad/s at 25 s,
approaching d m g / k_r = 0.016·4.493·9.8/0.074 = 9.52 rad/s with the yaw time constant
I_z/k_r = 4.6 s; M2 commanded and applied thrust exactly 0; M4 thrust stays within ±0.02 N of 0
(τp = l f4 must be ≈ 0). Wall time ≈ 60 s for the 25 s run on an idle 2-core machine (≈ 0.4× real
time; 90–100 s when other jobs share the cores).

With ``controller.law: nominal_only`` the four-rotor law stays in charge after M2 dies: it keeps
commanding M2, the roll torque is lost, the vehicle rolls/pitches past 1 rad within ≈ 1 s and the
run ends (diverged: transversal error > 50 m) at t ≈ 1.4 s.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from conftest import ref_path
from ftquad_control.headless import RunEnd, simulate
from ftquad_control.scenario import CONFIG_DIR, Scenario

DURATION = 25.0
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def paper_run():
    scenario = Scenario.from_file(CONFIG_DIR / "paper.yaml")
    start = time.perf_counter()
    result = simulate(scenario, duration=DURATION)
    wall = time.perf_counter() - start
    return scenario, result, wall


@pytest.fixture(scope="module")
def nominal_run():
    scenario = Scenario.from_file(CONFIG_DIR / "paper.yaml", overrides={"controller.law": "nominal_only"})
    return scenario, simulate(scenario, duration=4.0)


def yaw_rate_from_state(state: np.ndarray) -> np.ndarray:
    phi, theta, q, r = state[..., 0], state[..., 1], state[..., 4], state[..., 5]
    return (q * np.sin(phi) + r * np.cos(phi)) / np.cos(theta)


def test_scenario_is_the_seeds(paper_run):
    scenario, result, wall = paper_run
    v = scenario.vehicle
    assert (v.mass, v.inertia_x, v.inertia_y, v.inertia_z, v.arm_length, v.gravity) == (
        4.493, 0.177, 0.177, 0.344, 0.1, 9.8)
    np.testing.assert_allclose(scenario.initial_state[6:9], [0.0, 0.9, 0.0])
    assert scenario.fault.rotor == 2 and scenario.fault.time == 0.0 and scenario.fault.health == 0.0
    assert scenario.speed.constant == 0.3
    assert result.end[0] is RunEnd.COMPLETED
    assert result.time[-1] == pytest.approx(DURATION)
    assert result.switch_time[0] == 0.0
    assert np.all(result.mode[:, 0] == 2)
    print(f"\npaper.yaml, {DURATION:.0f} s of sim time: {wall:.1f} s wall")


def test_transversal_error_below_1mm_after_20s(paper_run):
    scenario, result, _ = paper_run
    late = result.time >= 20.0
    assert np.max(result.distance[late, 0]) < 1e-3
    assert np.all(result.status[late, 0] == 0)
    # independently: scipy closest point on σ(λ) = (λ, cos λ, sin λ + 3) from the recorded positions
    ref = ref_path("paper_curve")
    for k in np.flatnonzero(late)[::250]:
        y = result.state[k, 0, 6:9]
        lam = ref.closest_lambda(y, y[0])
        assert np.linalg.norm(y - ref.sigma_np(lam)) < 1e-3


def test_speed_along_path_last_5s(paper_run):
    scenario, result, _ = paper_run
    last = result.time >= DURATION - 5.0
    assert np.max(np.abs(result.speed[last, 0] - 0.3)) < 1e-3
    # independently: dπ/dt = |σ′| σ′·v / (|σ′|² − σ″·(y − σ)) at the scipy closest point, arc length √2 λ
    ref = ref_path("paper_curve")
    for k in np.flatnonzero(last)[::250]:
        y, v = result.state[k, 0, 6:9], result.state[k, 0, 9:12]
        lam = ref.closest_lambda(y, y[0])
        d1, d2 = ref.dsigma_np(lam), ref.ddsigma_np(lam)
        speed = math.sqrt(2) * (d1 @ v) / (d1 @ d1 - d2 @ (y - ref.sigma_np(lam)))
        assert abs(speed - 0.3) < 1e-3


def test_yaw_rate_bounded_and_approaching_dmg_over_kr(paper_run):
    scenario, result, _ = paper_run
    v = scenario.vehicle
    target = v.drag_thrust_ratio * v.mass * v.gravity / v.rotational_drag  # 9.52 rad/s
    psi_dot = yaw_rate_from_state(result.state[:, 0])
    np.testing.assert_allclose(result.yaw_rate[:, 0], psi_dot, rtol=1e-9, atol=1e-12)
    assert np.max(np.abs(psi_dot)) < 1.05 * target  # bounded (G5)
    t = result.time

    def gap(a, b):
        window = (t >= a) & (t <= b)
        return abs(np.mean(psi_dot[window]) - target)

    assert gap(22, 25) < gap(15, 18) < gap(8, 11)
    assert gap(22, 25) < 0.01 * target  # observed ≈ 0.5 %
    assert abs(psi_dot[-1] - target) < 0.01 * target


def test_failed_rotor_thrust_is_zero(paper_run):
    scenario, result, _ = paper_run
    np.testing.assert_array_equal(result.rotor_thrust[:, 0, 1], 0.0)
    np.testing.assert_array_equal(result.rotor_command[:, 0, 1], 0.0)
    # the three live rotors carry the weight: mean total ≈ m g
    late = result.time >= 20
    total = result.rotor_thrust[late, 0].sum(axis=1)
    assert np.mean(total) == pytest.approx(scenario.vehicle.hover_thrust, rel=0.02)


def test_nominal_law_alone_loses_the_vehicle(nominal_run, paper_run):
    """The baseline the seed improves on: the four-rotor law with M2 dead."""
    scenario, result = nominal_run
    assert scenario.law == "nominal_only"
    assert np.all(result.mode[:, 0] == 0)  # the fault was announced but ignored
    assert result.end[0] in (RunEnd.DIVERGED, RunEnd.TUMBLING, RunEnd.NON_FINITE)
    assert result.time[-1] < 4.0
    attitude = np.max(np.abs(result.state[:, 0, :2]))
    assert attitude > 1.0  # rolls or pitches past ≈ 57°
    np.testing.assert_array_equal(result.rotor_thrust[:, 0, 1], 0.0)  # the plant's M2 is dead...
    assert np.max(np.abs(result.rotor_command[:, 0, 1])) > 1.0  # ...but the law keeps commanding it
    # same horizon under the fault-tolerant law: attitude stays small
    _, ft, _ = paper_run
    early = ft.time <= 4.0
    assert np.max(np.abs(ft.state[early, 0, :2])) < 0.5
