"""Property-based checks of the core's input validation and of 'never a NaN command'."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ftquad_control.follower.path_follower import PathFollower
from ftquad_control.geometry.paths import path_from_params
from ftquad_control.geometry.speed_profile import SpeedProfile
from ftquad_control.laws.gains import Gains
from ftquad_control.laws.transverse_feedback import LawStatus
from ftquad_control.scenario import Scenario, ScenarioError
from ftquad_sim.rotors import RotorParams
from ftquad_sim.vehicle import ParameterError, VehicleParams
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

ANY_FLOAT = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-10**6, max_value=10**6),
    st.text(max_size=5),
    st.none(),
    st.booleans(),
)

VEHICLE_FIELDS = [
    "mass", "inertia_x", "inertia_y", "inertia_z", "arm_length", "drag_thrust_ratio",
    "translational_drag", "rotational_drag", "gravity",
]


@settings(max_examples=300, deadline=None)
@given(field=st.sampled_from(VEHICLE_FIELDS), value=ANY_FLOAT)
def test_vehicle_params_accept_or_name_the_field(field, value):
    try:
        vehicle = VehicleParams(**{field: value})
    except ParameterError as exc:
        assert f"vehicle.{field}" in str(exc) or "vehicle.inertia_*" in str(exc)
        return
    accepted = getattr(vehicle, field)
    assert isinstance(accepted, (int, float)) and not isinstance(accepted, bool)
    assert math.isfinite(accepted)
    assert accepted > 0 or (accepted == 0 and field in ("translational_drag", "rotational_drag"))


@settings(max_examples=200, deadline=None)
@given(lo=ANY_FLOAT, hi=ANY_FLOAT, tau=ANY_FLOAT)
def test_rotor_params_accept_or_name_the_field(lo, hi, tau):
    try:
        rotors = RotorParams(thrust_min=lo, thrust_max=hi, time_constant=tau)
    except ParameterError as exc:
        assert "rotors." in str(exc)
        return
    assert rotors.thrust_min < rotors.thrust_max
    assert 0 <= rotors.time_constant < math.inf


@settings(max_examples=200, deadline=None)
@given(
    key=st.sampled_from([
        "sim.step", "sim.duration", "controller.period", "fault.rotor", "fault.time", "fault.health",
        "initial.position", "initial.thrust_ratio", "speed.value", "controller.transversal_poles",
        "path.type", "controller.law",
    ]),
    value=st.one_of(ANY_FLOAT, st.lists(ANY_FLOAT, max_size=5)),
)
def test_scenario_params_accept_or_name_the_key(key, value):
    params = {"path.type": "line", "sim.duration": 1.0, key: value}
    try:
        Scenario.from_params(params)
    except ScenarioError as exc:
        assert key in str(exc), f"error for {key}={value!r} does not name it: {exc}"


@pytest.fixture(scope="module")
def follower():
    vehicle = VehicleParams()
    path = path_from_params({"path.type": "paper_curve", "path.lambda_min": -5.0, "path.lambda_max": 20.0})
    return PathFollower(
        vehicle, path, SpeedProfile(0.3), Gains(), RotorParams(0.0, 30.0), 0.002, vehicle.hover_thrust, size=1
    )


STATE_VALUE = st.one_of(
    st.floats(min_value=-1e6, max_value=1e6, allow_nan=False),
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, math.pi / 2, -math.pi / 2]),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(state=st.lists(STATE_VALUE, min_size=12, max_size=12), mode=st.integers(0, 4))
def test_follower_commands_are_finite_and_within_limits(follower, state, mode):
    follower.mode[:] = mode
    follower.thrust[:] = follower.vehicle.hover_thrust
    follower.thrust_rate[:] = 0.0
    follower.lam[:] = np.nan
    cmd = follower.step(np.array(state)[None])
    assert np.all(np.isfinite(cmd.rotor_thrusts))
    assert np.all(cmd.rotor_thrusts >= 0.0) and np.all(cmd.rotor_thrusts <= 30.0)
    assert np.all(np.isfinite(follower.thrust)) and np.all(np.isfinite(follower.thrust_rate))
    if not np.all(np.isfinite(state)):
        assert cmd.status[0] & LawStatus.NON_FINITE
