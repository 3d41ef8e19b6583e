"""The three-rotor laws' own chain poles (controller.fault_transversal_poles, fault_tangential_poles).

Checked from the closed-loop chains, not from the gain formula: at many states the follower's inputs u
give v = D u + drift, and a least-squares fit of v on the chain errors gives the gains the law really
used; the roots of their characteristic polynomial must be the poles asked for. The four-rotor law
must keep its own poles, and the default must be the seed's single pole set.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from ftquad_control.compiled import numba_available
from ftquad_control.follower.path_follower import PathFollower
from ftquad_control.geometry.paths import path_from_params
from ftquad_control.geometry.speed_profile import SpeedProfile
from ftquad_control.laws.gains import Gains
from ftquad_control.scenario import CONFIG_DIR, Scenario, ScenarioError
from ftquad_sim.rotors import RotorParams
from ftquad_sim.vehicle import ParameterError, VehicleParams

VEHICLE = VehicleParams()
PATH = path_from_params({"path.type": "paper_curve", "path.lambda_min": -20.0, "path.lambda_max": 100.0})
SPEED = SpeedProfile(0.3)
FAULT_TRANSVERSAL = (-3.0, -3.5, -4.0, -4.5)
FAULT_TANGENTIAL = (-5.0, -5.5, -6.0)
GAINS = Gains(fault_transversal_poles=FAULT_TRANSVERSAL, fault_tangential_poles=FAULT_TANGENTIAL)
ENGINES = ["numpy"] + (["compiled"] if numba_available() else [])


def states(n: int, seed: int = 3) -> np.ndarray:
    """Measured 12-states near the paper's curve (≤ 0.2 m off, moving roughly along it, spinning)."""
    rng = np.random.default_rng(seed)
    lam = rng.uniform(0.0, 6.0, n)
    x = np.zeros((n, 12))
    x[:, 6:9] = PATH.sample(lam) + rng.uniform(-0.2, 0.2, (n, 3))
    x[:, 9:12] = 0.3 * (PATH.sample(lam + 1e-6) - PATH.sample(lam - 1e-6)) / 2e-6 / math.sqrt(2.0)
    x[:, 9:12] += rng.normal(scale=0.1, size=(n, 3))
    x[:, 0:2] = rng.uniform(-0.2, 0.2, (n, 2))
    x[:, 2] = rng.uniform(-math.pi, math.pi, n)
    x[:, 3:5] = rng.uniform(-0.4, 0.4, (n, 2))
    x[:, 5] = rng.uniform(-9.0, 9.0, n)
    return x


def fitted_poles(errors: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Poles of the chain e⁽ⁿ⁾ = v = −Σ k_i e⁽ⁱ⁾ fitted from samples: errors (N, n), v (N,), sorted."""
    k, residual, rank, _ = np.linalg.lstsq(errors, -v, rcond=None)
    assert rank == errors.shape[1]
    assert np.allclose(errors @ k, -v, atol=1e-8 * max(1.0, np.abs(v).max())), "v is not linear in the errors"
    return np.sort(np.roots(np.concatenate([[1.0], k[::-1]])).real)


def chains(engine: str, mode: int, gains: Gains) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ξ (N, 2, 4), speed-chain errors (N, 3), v (N, 3)) of the follower's law in ``mode`` at states()."""
    x = states(24)
    follower = PathFollower(VEHICLE, PATH, SPEED, gains, RotorParams(), 0.002, VEHICLE.hover_thrust, size=len(x),
                            engine=engine)
    follower.thrust_rate[:] = np.linspace(-3.0, 3.0, len(x))
    if mode:
        follower.announce_fault(mode)
    command = follower.step(x)
    ((_, (_, lin)),) = command.linearizations.items()
    assert np.all(lin.status == 0)
    m = lin.decoupling.shape[1]
    v = np.einsum("nij,nj->ni", lin.decoupling, command.inputs[:, :m]) + lin.drift
    # constant speed: v_d′ = 0, so the speed chain's errors are (π̇ − v_d, π̈, π⁽³⁾) and no feedforward
    speed_errors = np.stack([lin.eta[:, 1] - 0.3, lin.eta[:, 2], lin.eta[:, 3]], axis=1)
    return lin.xi, speed_errors, v[:, :3]


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("mode", [1, 2, 3, 4])
def test_three_rotor_laws_fly_the_fault_poles(engine, mode):
    xi, speed_errors, v = chains(engine, mode, GAINS)
    for j in range(2):
        np.testing.assert_allclose(fitted_poles(xi[:, j], v[:, j]), sorted(FAULT_TRANSVERSAL), rtol=1e-6)
    np.testing.assert_allclose(fitted_poles(speed_errors, v[:, 2]), sorted(FAULT_TANGENTIAL), rtol=1e-6)


@pytest.mark.parametrize("engine", ENGINES)
def test_the_four_rotor_law_keeps_its_poles(engine):
    xi, speed_errors, v = chains(engine, 0, GAINS)
    for j in range(2):
        np.testing.assert_allclose(fitted_poles(xi[:, j], v[:, j]), sorted(GAINS.transversal_poles), rtol=1e-6)
    np.testing.assert_allclose(fitted_poles(speed_errors, v[:, 2]), sorted(GAINS.tangential_poles), rtol=1e-6)


@pytest.mark.parametrize("engine", ENGINES)
def test_by_default_the_three_rotor_law_flies_the_seed_poles(engine):
    xi, speed_errors, v = chains(engine, 2, Gains())
    np.testing.assert_allclose(fitted_poles(xi[:, 0], v[:, 0]), sorted(Gains().transversal_poles), rtol=1e-6)
    np.testing.assert_allclose(fitted_poles(speed_errors, v[:, 2]), sorted(Gains().tangential_poles), rtol=1e-6)
    assert Gains().after_failure() == Gains()


def test_the_engines_agree_with_fault_poles():
    if not numba_available():
        pytest.skip("numba not installed")
    for mode in (0, 1, 3):
        a, b = chains("numpy", mode, GAINS), chains("compiled", mode, GAINS)
        for x, y in zip(a, b, strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("key,value", [
    ("controller.fault_transversal_poles", [-1.0, -2.0, -3.0]),
    ("controller.fault_transversal_poles", [-1.0, -2.0, 3.0, -4.0]),
    ("controller.fault_tangential_poles", [-1.0, math.nan, -2.0]),
    ("controller.fault_tangential_poles", "fast"),
])
def test_bad_fault_poles_are_refused_by_name(key, value):
    with pytest.raises((ScenarioError, ParameterError), match=key.replace(".", r"\.")):
        Scenario.from_file(CONFIG_DIR / "realistic.yaml", {key: value})
