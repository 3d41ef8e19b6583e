"""The motor-lag lead of the path follower (controller.lag_compensation), against the plant's lag model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ftquad_control.headless import build_follower, simulate
from ftquad_control.scenario import CONFIG_DIR, Scenario
from ftquad_sim.plant import Plant
from ftquad_sim.rotors import RotorParams
from ftquad_sim.vehicle import VehicleParams


def test_the_lead_cancels_the_plants_first_order_lag_for_a_smooth_command():
    """Command f + (τ/T)(f − f_prev) into the plant's lag (RK4 of ḟ = (c − f)/τ): the applied thrust follows
    a 9.5 rad/s sinusoid (the spin's modulation) to a few per cent of its amplitude; without the lead it lags 16°."""
    tau, T, omega = 0.03, 0.002, 9.5
    vehicle = VehicleParams()
    errors = {}
    for lead in (0.0, tau / T):
        plant = Plant(vehicle, RotorParams(time_constant=tau), np.zeros(12), initial_thrusts=np.full(4, 11.0))
        previous = None
        worst = 0.0
        for k in range(3000):
            t = k * T
            desired = 11.0 + 2.0 * math.sin(omega * t)
            command = desired if previous is None else desired + lead * (desired - previous)
            previous = desired
            plant.step(np.full(4, command), 0.001)
            plant.step(np.full(4, command), 0.001)
            if t > 1.0:  # after the lag's transient; compare with the desired value mid-period
                worst = max(worst, abs(plant.rotor_thrust[0, 0] - (11.0 + 2.0 * math.sin(omega * (t + T)))))
        errors[lead] = worst
    assert errors[0.0] > 0.5  # 2 N · 2 sin(8°) ≈ 0.55 N without the lead
    assert errors[tau / T] < 0.1 * errors[0.0]


def test_without_lag_compensation_the_follower_is_unchanged():
    sc = Scenario.from_file(CONFIG_DIR / "realistic.yaml", {"controller.lag_compensation": False})
    assert build_follower(sc).lead == 0.0
    on = Scenario.from_file(CONFIG_DIR / "realistic.yaml", {"controller.lag_compensation": True})
    assert build_follower(on).lead == pytest.approx(on.rotors.time_constant / on.control_period)


def test_the_engines_agree_with_lag_compensation_in_closed_loop():
    sc = Scenario.from_file(CONFIG_DIR / "realistic.yaml",
                            {"controller.coning_bias": 0.5, "controller.lag_compensation": True, "fault.time": 0.2,
                             "controller.recovery_duration": 0.0,
                             "fault.detection_delay": 0.014, "sim.duration": 0.8})
    a, b = simulate(sc, engine="numpy"), simulate(sc, engine="compiled")
    assert np.max(np.abs(a.state[:, :, 6:9] - b.state[:, :, 6:9])) < 1e-9
    assert np.max(np.abs(a.rotor_command - b.rotor_command)) < 1e-7
    assert np.all(a.rotor_command >= 0.0) and np.all(a.rotor_command <= 30.0)


def test_realistic_recovers_announced_by_the_diagnoser_and_50_ms_late_but_not_with_the_seed_poles():
    """realistic.yaml (30 ms lag, [0, 30] N) as shipped: the fault announced by the residual diagnoser (14 ms) or
    50 ms late, the run completes and settles within 5 mm well inside 20 s of the failure. Flown with the
    four-rotor poles after the failure (session 4's controller) the 50 ms run diverges (docs/feasible_control.md
    §6a)."""
    for overrides, excursion in (({"diagnoser.announce": "diagnosed"}, 0.5), ({}, 1.0)):
        sc = Scenario.from_file(CONFIG_DIR / "realistic.yaml", overrides)
        run = simulate(sc)
        assert run.end[0].label == "completed", overrides
        after = run.time >= sc.fault.time
        assert run.distance[after, 0].max() <= excursion, overrides
        assert run.distance[run.time >= sc.fault.time + 10.0, 0].max() <= 5e-3, overrides
        assert run.distance[-1, 0] <= 1e-3
        assert np.all(run.rotor_command >= 0.0) and np.all(run.rotor_command <= 30.0)
    seed_poles = {"controller.fault_transversal_poles": [-2.0, -2.5, -3.0, -3.5],
                  "controller.fault_tangential_poles": [-1.5, -2.0, -2.5], "controller.recovery_duration": 0.0}
    late = simulate(Scenario.from_file(CONFIG_DIR / "realistic.yaml", seed_poles))
    assert late.end[0].label == "diverged"


def test_with_sensor_noise_the_low_passed_lead_still_recovers_realistic():
    """diagnosed_fault.yaml's sensor noise on realistic.yaml with the diagnoser in the loop: the low-passed lead
    completes at the noise floor (the law differentiates noisy measurements: ~1 cm) without a false alarm."""
    noise = {"noise.position": 0.005, "noise.velocity": 0.005, "noise.attitude": 0.001, "noise.body_rate": 0.002}
    sc = Scenario.from_file(CONFIG_DIR / "realistic.yaml", {"diagnoser.announce": "diagnosed", **noise})
    run = simulate(sc)
    assert run.end[0].label == "completed"
    assert run.distance[-1, 0] <= 0.02
    assert not run.false_alarm[0] and run.detected_rotor[0] == 2
    assert np.all(run.rotor_command >= 0.0) and np.all(run.rotor_command <= 30.0)


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

FINITE = st.floats(-1e3, 1e3, allow_nan=False)
ODD = st.one_of(FINITE, st.sampled_from([0.0, math.pi / 2, -math.pi / 2, 1e6, -1e6, math.inf, -math.inf, math.nan]))


@settings(max_examples=40, deadline=None)
@given(states=st.lists(st.lists(ODD, min_size=12, max_size=12), min_size=3, max_size=3),
       mode=st.integers(0, 4), engine=st.sampled_from(["numpy", "compiled"]))
def test_the_feasible_follower_never_commands_outside_the_limits(states, mode, engine):
    """Coning law + lag lead, rotors [0, 30] N: three consecutive steps from arbitrary (even non-finite) states,
    every rotor command finite and within the limits, the failed rotor at 0 N."""
    sc = Scenario.from_file(CONFIG_DIR / "realistic.yaml")
    follower = build_follower(sc, engine=engine)
    follower.announce_fault(mode)
    for values in states:
        cmd = follower.step(np.array(values, dtype=float)[None])
        thrusts = cmd.rotor_thrusts[0]
        assert np.all(np.isfinite(thrusts))
        assert np.all(thrusts >= 0.0) and np.all(thrusts <= 30.0)
        if mode:
            assert thrusts[mode - 1] == 0.0


@pytest.mark.parametrize("engine", ["numpy", "compiled"])
def test_the_failed_rotor_gets_0_n_with_the_lead_even_with_unbounded_rotors(engine):
    """The switch drops the failed rotor's thrust to 0: the lead must not turn that step into a negative command."""
    sc = Scenario.from_file(CONFIG_DIR / "realistic.yaml", {"rotors.limited": False})
    follower = build_follower(sc, engine=engine)
    x = sc.initial_state.copy()
    follower.step(x[None])
    follower.announce_fault(2)
    for _ in range(3):
        cmd = follower.step(x[None])
        assert cmd.rotor_thrusts[0, 1] == 0.0
