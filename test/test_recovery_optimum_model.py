"""bench_recovery_optimum's CasADi model is ftquad's plant: the same derivative and the same RK4 step.

The optimal-control figures of docs/feasible_control.md §6b are only as good as this model, so it is
checked against the plant's own code (ftquad_sim.dynamics, the mixer, the lag of plant.py), not
against a copy of itself. Needs CasADi (an optional dependency of the bench): skipped without it.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ca = pytest.importorskip("casadi")

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import bench_recovery_optimum as bro  # noqa: E402
from ftquad_control.scenario import CONFIG_DIR, Scenario  # noqa: E402
from ftquad_sim.dynamics import state_derivative  # noqa: E402
from ftquad_sim.mixing import wrench_from_thrusts  # noqa: E402
from ftquad_sim.plant import Plant  # noqa: E402


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return Scenario.from_file(CONFIG_DIR / "realistic.yaml")


@pytest.mark.parametrize("health", [(1.0, 0.0, 1.0, 1.0), (0.3, 1.0, 1.0, 1.0), (1.0, 1.0, 1.0, 1.0)])
def test_derivative_equals_the_plant(scenario, health):
    rng = np.random.default_rng(7)
    deriv = bro.plant_derivative(scenario, np.array(health))
    tau = scenario.rotors.time_constant
    for _ in range(20):
        x = rng.normal(0.0, 0.4, 12)
        f = rng.uniform(0.0, 30.0, 4)
        u = rng.uniform(0.0, 30.0, 4)
        dx, df = (np.asarray(v).ravel() for v in deriv(x, f, u))
        wrench = wrench_from_thrusts(f * np.array(health), scenario.vehicle)
        np.testing.assert_allclose(dx, state_derivative(x, wrench, scenario.vehicle), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(df, (u - f) / tau, rtol=1e-12, atol=1e-12)


def test_step_equals_the_plant_step(scenario):
    """One 10 ms command interval (2 RK4 steps of 5 ms) against the plant at 5 ms steps."""
    health = np.array([1.0, 0.0, 1.0, 1.0])
    step = bro.step_function(bro.plant_derivative(scenario, health), 0.01, 2)
    x0 = np.array([0.05, -0.1, 0.3, 0.4, -0.2, 2.0, 1.0, 0.5, 3.0, 0.2, -0.1, 0.3])
    f0 = np.array([20.0, 11.0, 25.0, 3.0])
    u = np.array([30.0, 0.0, 12.0, 0.0])
    xs, fs = (np.asarray(v).ravel() for v in step(x0, f0, u))
    plant = Plant(scenario.vehicle, scenario.rotors, x0[None], initial_thrusts=f0[None])
    plant.set_health(health)
    plant.step(u[None], 0.005)
    plant.step(u[None], 0.005)
    np.testing.assert_allclose(xs, plant.state[0], rtol=0, atol=1e-12)
    alive = health > 0
    np.testing.assert_allclose(fs[alive], plant.rotor_thrust[0][alive], rtol=0, atol=1e-12)


def test_path_function_is_the_paths_sigma(scenario):
    sigma, dsigma = bro.path_function(scenario)
    lam = np.linspace(-3.0, 5.0, 17)
    got = np.array([np.asarray(sigma(v)).ravel() for v in lam])
    np.testing.assert_allclose(got, np.stack([lam, np.cos(lam), np.sin(lam) + 3.0], axis=1), atol=1e-14)
    h = 1e-6
    fd = (np.array([np.asarray(sigma(v + h)).ravel() for v in lam]) -
          np.array([np.asarray(sigma(v - h)).ravel() for v in lam])) / (2 * h)
    np.testing.assert_allclose(np.array([np.asarray(dsigma(v)).ravel() for v in lam]), fd, atol=1e-8)
