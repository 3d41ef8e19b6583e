"""A vehicle's metrics in a batch equal its single-vehicle run, whatever else flies in the batch (issue 12, item 1)."""

from __future__ import annotations

import numpy as np
import pytest
from ftquad_control.headless import simulate
from ftquad_control.scenario import CONFIG_DIR, Scenario
from ftquad_control.tools.run_report import result_metrics

SEED_LAW = {"controller.coning_bias": 0.0, "controller.lag_compensation": False, "sim.duration": 30.0}


def same(a, b, exact: bool) -> bool:
    """Equal (bit for bit when ``exact``; else to 1e-9 relative: numpy's batched linear algebra rounds
    differently for different batch sizes, the compiled engine computes each vehicle alone)."""
    if isinstance(a, float) and isinstance(b, float):
        if np.isnan(a) and np.isnan(b):
            return True
        return a == b if exact else bool(np.isclose(a, b, rtol=1e-9, atol=1e-12))
    if isinstance(a, list) and isinstance(b, list) and not exact:
        return bool(np.allclose(a, b, rtol=1e-9, atol=1e-12))
    return a == b


@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_each_vehicle_of_a_batch_has_the_metrics_of_its_single_run(engine):
    """Three vehicles that end differently (diverges at ~15 s, diverges at ~24 s, no fault: completes)."""
    sc = Scenario.from_file(CONFIG_DIR / "realistic.yaml", SEED_LAW)
    rotors, times = np.array([2, 2, 0]), np.array([5.0, 12.0, 0.0])
    x0 = np.repeat(sc.initial_state[None], 3, axis=0)
    if engine == "numpy":  # the reference loop is slow: 2 s, and the first vehicle tumbles at once
        sc = Scenario.from_file(CONFIG_DIR / "realistic.yaml", {**SEED_LAW, "sim.duration": 2.0})
        times = np.array([0.5, 0.5, 0.0])
        x0[0, 3] = 1.5 * sc.max_body_rate
    batch = simulate(sc, size=3, initial_states=x0, fault_rotor=rotors, fault_time=times, engine=engine)
    ends = [e.label for e in batch.end]
    assert ends[2] == "completed" and ends[0] != "completed"
    for i in range(3):
        single = simulate(sc, initial_states=x0[i:i + 1], fault_rotor=rotors[i], fault_time=times[i], engine=engine)
        expected, got = result_metrics(single), result_metrics(batch, i)
        assert set(expected) == set(got)
        for key in expected:
            assert same(got[key], expected[key], engine == "compiled"), (i, key, got[key], expected[key])
