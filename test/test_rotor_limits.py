"""Rotor limits that cannot hold the vehicle up are refused at start-up, naming the parameters and the thrust."""

from __future__ import annotations

import subprocess
import sys

import pytest
from ftquad_control.scenario import CONFIG_DIR, Scenario, ScenarioError
from ftquad_sim.vehicle import VehicleParams

WEIGHT = VehicleParams().hover_thrust  # m g = 44.03 N


def scenario(**overrides):
    return Scenario.from_file(CONFIG_DIR / "realistic.yaml", overrides)


def test_the_shipped_limits_are_accepted():
    sc = scenario()
    assert (sc.rotors.thrust_min, sc.rotors.thrust_max) == (0.0, 30.0)


@pytest.mark.parametrize("thrust_max", [20.0, WEIGHT / 2 - 0.01])
def test_a_thrust_max_below_half_the_weight_cannot_fly_three_rotors(thrust_max):
    with pytest.raises(ScenarioError, match=r"rotors\.thrust_max: .* M2 fails.*m g / 2 = 22\.02 N"):
        scenario(**{"rotors.thrust_max": thrust_max})


def test_the_same_limit_is_fine_without_a_fault_or_with_the_nominal_law():
    assert scenario(**{"rotors.thrust_max": 20.0, "fault.rotor": 0}).rotors.thrust_max == 20.0
    assert scenario(**{"rotors.thrust_max": 20.0, "controller.law": "nominal_only"}).rotors.thrust_max == 20.0


def test_a_thrust_max_below_a_quarter_of_the_weight_cannot_hover():
    with pytest.raises(ScenarioError, match=r"rotors\.thrust_min/thrust_max: \[0, 10\] N .* m g / 4 = 11\.01 N"):
        scenario(**{"rotors.thrust_max": 10.0, "fault.rotor": 0})


def test_a_positive_thrust_min_is_refused_with_a_fault():
    with pytest.raises(ScenarioError, match=r"rotors\.thrust_min: 1 N > 0 .* opposite M2 at 0 N"):
        scenario(**{"rotors.thrust_min": 1.0})


def test_a_thrust_min_above_the_hover_share_is_refused():
    with pytest.raises(ScenarioError, match=r"rotors\.thrust_min/thrust_max: \[12, 30\] N"):
        scenario(**{"rotors.thrust_min": 12.0, "fault.rotor": 0})


def test_unbounded_rotors_are_not_checked():
    assert not scenario(**{"rotors.limited": False, "rotors.thrust_max": 5.0}).rotors.bounded


def test_the_headless_cli_exits_2_with_one_line():
    proc = subprocess.run(
        [sys.executable, "-m", "ftquad_control.tools.headless_cli", str(CONFIG_DIR / "realistic.yaml"),
         "--set", "rotors.thrust_max=20", "--no-figures"],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2
    assert "rotors.thrust_max: 20 N cannot hold the vehicle after M2 fails" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_recovery_phase_on_tight_rotors_is_warned_about_by_name():
    """realistic.yaml's recovery phase with f_max = 23 N (under 1 N above the three-rotor equilibrium) recovers
    fewer vehicles than the law alone (docs/feasible_control.md §6c): loading it warns, naming the parameter;
    the shipped 30 N and a recovery switched off do not."""
    import warnings

    from ftquad_control.scenario import CONFIG_DIR, Scenario

    with pytest.warns(UserWarning, match=r"controller\.recovery_duration: .*0\.984 N above .*22\.02 N"):
        Scenario.from_file(CONFIG_DIR / "realistic.yaml", {"rotors.thrust_max": 23.0})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Scenario.from_file(CONFIG_DIR / "realistic.yaml")
        Scenario.from_file(CONFIG_DIR / "realistic.yaml", {"rotors.thrust_max": 23.0,
                                                           "controller.recovery_duration": 0.0})
