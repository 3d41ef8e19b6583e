"""The true-state metrics (``true_transversal_error_*``): the plant's true position against the path.

With sensor noise the law's distance (``transversal_error_*``) is taken at the measured state. The true
distance is checked against dense sampling of the path (no Newton, no warm start), in both engines;
without noise it must be the law's distance bit for bit, and a sweep's rows must equal their single runs.
"""

from __future__ import annotations

import numpy as np
import pytest
from ftquad_control.compiled import numba_available
from ftquad_control.headless import simulate
from ftquad_control.scenario import CONFIG_DIR, Scenario
from ftquad_control.tools.metrics import accumulate_history, metrics_from_accumulator
from ftquad_control.tools.run_report import result_metrics

NOISE = {"noise.position": 0.005, "noise.velocity": 0.005, "noise.attitude": 0.001, "noise.body_rate": 0.002}
ENGINES = ["numpy"] + (["compiled"] if numba_available() else [])


def dense_distance(scenario: Scenario, positions: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """|y − σ| minimized over 20001 samples of λ within ±0.2 of the law's λ*, for positions (T, 3)."""
    out = np.empty(len(positions))
    offsets = np.linspace(-0.2, 0.2, 20001)
    for k, (y, l0) in enumerate(zip(positions, lam, strict=True)):
        out[k] = np.min(np.linalg.norm(scenario.path.sample(l0 + offsets) - y, axis=1))
    return out


@pytest.mark.parametrize("engine", ENGINES)
def test_with_noise_the_true_distance_is_the_true_positions_distance(engine):
    sc = Scenario.from_file(CONFIG_DIR / "realistic.yaml", {**NOISE, "fault.time": 0.5, "sim.duration": 1.5})
    run = simulate(sc, engine=engine)
    rows = np.arange(0, len(run.time), 25)
    expected = dense_distance(sc, run.state[rows, 0, 6:9], run.lam[rows, 0])
    # the grid step is 2e-5 in λ (|σ′| = √2 here): the dense minimum is above the true one by < 1e-9 m
    np.testing.assert_allclose(run.true_distance[rows, 0], expected, atol=1e-8)
    # the measured distance is not the true one: the noise (5 mm) shows in the law's distance
    assert np.max(np.abs(run.distance[:, 0] - run.true_distance[:, 0])) > 1e-3
    metrics = result_metrics(run)
    assert metrics["true_transversal_error_final_m"] == pytest.approx(run.true_distance[-1, 0], rel=1e-12)
    after = run.time >= sc.fault.time
    assert metrics["true_transversal_error_max_after_fault_m"] == pytest.approx(
        run.true_distance[after, 0].max(), rel=1e-12)


def test_the_engines_agree_on_the_true_distance():
    if not numba_available():
        pytest.skip("numba not installed")
    sc = Scenario.from_file(CONFIG_DIR / "realistic.yaml", {**NOISE, "fault.time": 0.5, "sim.duration": 1.0,
                                                           "controller.recovery_duration": 0.0})
    a, b = simulate(sc, engine="numpy"), simulate(sc, engine="compiled")
    np.testing.assert_allclose(a.true_distance, b.true_distance, rtol=0, atol=1e-9)


@pytest.mark.parametrize("engine", ENGINES)
def test_without_noise_the_true_distance_is_the_laws_bit_for_bit(engine):
    sc = Scenario.from_file(CONFIG_DIR / "realistic.yaml", {"fault.time": 0.5, "sim.duration": 1.0})
    run = simulate(sc, engine=engine)
    np.testing.assert_array_equal(run.true_distance, run.distance)
    m = result_metrics(run)
    for key in ("final_m", "max_last_third_m", "max_after_fault_m"):
        assert m[f"true_transversal_error_{key}"] == m[f"transversal_error_{key}"]


def test_histories_without_a_true_state_give_no_true_metrics():
    t = np.arange(10) * 0.1
    acc = accumulate_history(t, np.full(10, 0.01), np.full(10, 0.3), np.zeros(10), np.ones((10, 4)),
                             np.zeros((10, 4), dtype=bool), np.full(10, 0.3), 0.6, 0.2)
    m = metrics_from_accumulator(acc, "completed", 2, 0.2, 0.25, 9.5)
    assert m["transversal_error_final_m"] == 0.01
    assert m["true_transversal_error_final_m"] is None
    assert m["true_transversal_error_max_after_fault_m"] is None
