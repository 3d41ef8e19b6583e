"""The feasible controller as shipped in realistic.yaml recovers every failed rotor with real rotors.

A small batch of the Monte Carlo's cases: each rotor failing at two different times, announced 50 ms late
(the file's detection delay), 30 ms motor lag, thrust in [0, 30] N. All must complete within 5 mm of the
path with every command in the limits, as shipped (with the recovery phase) and without the recovery
phase; with the recovery phase every excursion is smaller than without it, the largest ≤ 0.6 m (measured
0.535 m, M2 at 5 s; without it 0.66–4.2 m). With the four-rotor poles after the failure and no recovery
phase (session 4's controller) the M1/M3 failures are lost (docs/feasible_control.md §6a).
"""

from __future__ import annotations

import numpy as np
from ftquad_control.headless import simulate
from ftquad_control.scenario import CONFIG_DIR, Scenario
from ftquad_control.tools.run_report import result_metrics

ROTORS = np.array([1, 2, 3, 4, 1, 2, 3, 4])
TIMES = np.array([5.0, 5.0, 5.0, 5.0, 7.5, 7.5, 7.5, 7.5])
SEED_POLES = {"controller.fault_transversal_poles": [-2.0, -2.5, -3.0, -3.5],
              "controller.fault_tangential_poles": [-1.5, -2.0, -2.5], "controller.recovery_duration": 0.0}
ALONE = {"controller.recovery_duration": 0.0}


def fly(overrides: dict) -> list[dict]:
    sc = Scenario.from_file(CONFIG_DIR / "realistic.yaml", overrides)
    run = simulate(sc, size=len(ROTORS), fault_rotor=ROTORS, fault_time=TIMES, duration=25.0, keep_history=False)
    return [result_metrics(run, i) for i in range(len(ROTORS))]


def _recovered(metrics: list[dict]) -> None:
    for rotor, time, m in zip(ROTORS, TIMES, metrics, strict=True):
        label = f"M{rotor} at {time} s"
        assert m["exit_status"] == "completed", label
        assert m["true_transversal_error_final_m"] <= 5e-3, (label, m["true_transversal_error_final_m"])
        assert min(m["rotor_thrust_min_N"]) >= 0.0 and max(m["rotor_thrust_max_N"]) <= 30.0, label
        assert abs(m["speed_mean_last_third_mps"] - 0.3) <= 3e-3, (label, m["speed_mean_last_third_mps"])


def test_every_failed_rotor_recovers_announced_50_ms_late_and_the_recovery_phase_shrinks_the_excursion():
    shipped, alone = fly({}), fly(ALONE)
    _recovered(shipped)
    _recovered(alone)
    excursion = "true_transversal_error_max_after_fault_m"
    for rotor, time, a, b in zip(ROTORS, TIMES, shipped, alone, strict=True):
        assert a[excursion] < b[excursion], (f"M{rotor} at {time} s", a[excursion], b[excursion])
    assert max(m[excursion] for m in shipped) <= 0.6


def test_with_the_four_rotor_poles_after_the_failure_m1_and_m3_are_lost():
    lost = {int(r) for r, m in zip(ROTORS, fly(SEED_POLES), strict=True) if m["exit_status"] != "completed"}
    assert {1, 3} <= lost, lost
