"""Bad input raises the project's error type (a ValueError subclass) and names the field."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ftquad_control.geometry.expressions import ExpressionError, parse_expression
from ftquad_control.geometry.paths import PathError, path_from_params
from ftquad_control.geometry.speed_profile import SpeedProfileError
from ftquad_control.laws.gains import Gains
from ftquad_control.scenario import CONFIG_DIR, Scenario, ScenarioError, load_params_file
from ftquad_sim.plant import NoiseParams, Plant
from ftquad_sim.rotors import RotorParams
from ftquad_sim.vehicle import ParameterError, VehicleParams

PROJECT_ERRORS = (ParameterError, PathError, ScenarioError, ExpressionError, SpeedProfileError)


def test_error_types_are_value_errors():
    for err in PROJECT_ERRORS:
        assert issubclass(err, ValueError)


def raises_naming(error, field, fn, *args, **kwargs):
    with pytest.raises(error) as info:
        fn(*args, **kwargs)
    assert type(info.value) is not ValueError  # the project's subclass, not a bare ValueError
    assert field in str(info.value), str(info.value)
    return info.value


# --- vehicle ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "field, value",
    [
        ("mass", -1.0),
        ("mass", 0.0),
        ("mass", math.nan),
        ("mass", math.inf),
        ("mass", "4.4"),
        ("mass", None),
        ("mass", True),
        ("inertia_x", -0.1),
        ("arm_length", 0.0),
        ("drag_thrust_ratio", math.nan),
        ("rotational_drag", -0.01),
        ("gravity", "g"),
    ],
)
def test_invalid_vehicle_field(field, value):
    raises_naming(ParameterError, f"vehicle.{field}", VehicleParams, **{field: value})


def test_zero_drag_is_allowed():
    VehicleParams(translational_drag=0.0, rotational_drag=0.0)


def test_inertia_triangle_inequality():
    exc = raises_naming(ParameterError, "vehicle.inertia", VehicleParams, inertia_x=0.1, inertia_y=0.1, inertia_z=0.5)
    assert "triangle" in str(exc)


def test_vehicle_from_params_string():
    raises_naming(ParameterError, "vehicle.inertia_y", VehicleParams.from_params, {"vehicle.inertia_y": "abc"})


# --- paths and expressions ---------------------------------------------------------------------------


def expression_path(sigma, s=None, **extra):
    params = {"path.type": "expression", "path.sigma": sigma}
    if s is not None:
        params["path.s"] = s
    params.update(extra)
    return path_from_params(params)


def test_unknown_path_type():
    exc = raises_naming(PathError, "path.type", path_from_params, {"path.type": "spiral"})
    assert "spiral" in str(exc)


@pytest.mark.parametrize(
    "text, what",
    [
        ("cos(lam", "parse"),
        ("lam +* 2", "parse"),
        ("__import__('os')", "function not allowed"),
        ("open", "unknown name"),
        ("open('/etc/passwd')", "function not allowed"),
        ("lam.real", "Attribute"),
        ("(lambda: 1)()", "not allowed"),
        ("[lam]", "not allowed"),
        ("'lam'", "not a number"),
        ("lam if lam else 1", "not allowed"),
        ("sin(lam, 2)", "one argument"),
        ("x", "unknown name"),
        ("", "non-empty"),
    ],
)
def test_bad_sigma_expression(text, what):
    exc = raises_naming(PathError, "path.sigma[1]", expression_path, ["lam", text, "0"])
    assert what in str(exc)


def test_bad_s_expression_names_its_index():
    raises_naming(PathError, "path.s[1]", expression_path, ["lam", "0", "0"], ["y2", "lam"])


def test_expression_never_evaluates_code():
    """A forbidden call is rejected before anything runs (the check is on the syntax tree)."""
    with pytest.raises(ExpressionError, match="field_x"):
        parse_expression("__import__('os').system('exit 1')", ["lam"], "field_x")


def test_sigma_with_vanishing_derivative():
    exc = raises_naming(PathError, "path.sigma", expression_path, ["lam**3", "0", "0"], ["y2", "y3"])
    assert "regular" in str(exc)
    raises_naming(PathError, "path.sigma", expression_path, ["1", "2", "3"])


def test_sigma_with_vanishing_derivative_between_grid_points():
    raises_naming(PathError, "path.sigma", expression_path, ["(lam - 0.0123)**3", "0", "0"], ["y2", "y3"])


def test_s_and_sigma_describe_different_curves():
    # the seed's printed s2 (sign typo, MISSION fact 4) does not vanish on its σ
    exc = raises_naming(PathError, "path.s", expression_path, ["lam", "cos(lam)", "sin(lam) + 3"],
                        ["y2 - cos(y1)", "y3 + sin(y1) - 3"])
    assert "different curves" in str(exc)


def test_s_with_rank_deficient_gradient():
    # s2 = s1² vanishes on the curve but ds has rank 1
    raises_naming(PathError, "path.s", expression_path, ["lam", "0", "0"], ["y2", "y2**2"])


def test_closed_path_with_wrong_period():
    raises_naming(PathError, "path.period", expression_path, ["cos(lam)", "sin(lam)", "0"], None,
                  **{"path.closed": True, "path.period": 5.0})
    raises_naming(PathError, "path.period", expression_path, ["cos(lam)", "sin(lam)", "0"], None,
                  **{"path.closed": True})


@pytest.mark.parametrize(
    "params, field",
    [
        ({"path.type": "circle", "path.radius": -1.0}, "path.radius"),
        ({"path.type": "circle", "path.center": [0, 1]}, "path.center"),
        ({"path.type": "line", "path.direction": [0, 0, 0]}, "path.direction"),
        ({"path.type": "line", "path.point": ["a", 0, 0]}, "path.point"),
        ({"path.type": "helix", "path.climb": 0.0}, "path.climb"),
        ({"path.type": "expression", "path.sigma": ["lam", "0"]}, "path.sigma"),
        ({"path.type": "expression", "path.sigma": ["lam", "0", "0"], "path.s": ["y2"]}, "path.s"),
        ({"path.type": "paper_curve", "path.lambda_min": 5.0, "path.lambda_max": -5.0}, "path.lambda_range"),
    ],
)
def test_invalid_path_parameters(params, field):
    raises_naming(PathError, field, path_from_params, params)


# --- gains -----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"transversal_poles": (-1.0, -2.0, 3.0, -4.0)}, "controller.transversal_poles"),
        ({"transversal_poles": (-1.0, -2.0, 0.0, -4.0)}, "controller.transversal_poles"),
        ({"transversal_poles": (-1.0, -2.0, -3.0)}, "controller.transversal_poles"),
        ({"tangential_poles": (-1.0, -2.0)}, "controller.tangential_poles"),
        ({"tangential_poles": (-1.0, math.nan, -2.0)}, "controller.tangential_poles"),
        ({"yaw_poles": (-1.0, -2.0, -3.0)}, "controller.yaw_poles"),
        ({"yaw_reference": math.inf}, "controller.yaw_reference"),
    ],
)
def test_bad_poles(kwargs, field):
    raises_naming(ParameterError, field, Gains, **kwargs)


# --- scenario params and files ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def paper_params():
    return load_params_file(CONFIG_DIR / "paper.yaml")


@pytest.mark.parametrize(
    "key, value",
    [
        ("controller.transversal_poles", [-1, -2, 3, -4]),
        ("controller.yaw_poles", [-1]),
        ("controller.tangential_poles", -1.0),
        ("controller.law", "magic"),
        ("controller.period", 0.0015),
        ("sim.step", -0.001),
        ("sim.duration", 0.0),
        ("fault.rotor", 7),
        ("fault.health", 2.0),
        ("fault.time", -1.0),
        ("speed.value", "fast"),
        ("speed.profile", "random"),
        ("noise.attitude", -0.1),
        ("noise.seed", -3),
        ("vehicle.mass", "heavy"),
        ("vehicle.inertia_z", -0.3),
        ("path.type", "spiral"),
        ("initial.position", [0, 1]),
        ("initial.thrust_ratio", 0.0),
        ("rotors.time_constant", -0.1),
    ],
)
def test_scenario_names_the_bad_key(paper_params, key, value):
    params = dict(paper_params)
    params[key] = value
    raises_naming(ScenarioError, key, Scenario.from_params, params)


def test_scenario_bad_speed_expression(paper_params):
    params = dict(paper_params, **{"speed.profile": "expression", "speed.expression": "arc**"})
    raises_naming(ScenarioError, "speed.expression", Scenario.from_params, params)


def test_scenario_rotor_limits(paper_params):
    params = dict(paper_params, **{"rotors.limited": True, "rotors.thrust_min": 40.0})
    raises_naming(ScenarioError, "rotors.thrust_min", Scenario.from_params, params)


def test_scenario_override_through_from_file():
    raises_naming(ScenarioError, "controller.law", Scenario.from_file, CONFIG_DIR / "paper.yaml",
                  overrides={"controller.law": "nominal_law"})


@pytest.mark.parametrize(
    "key, value, path_type",
    [
        ("path.lambda_min", "abc", "paper_curve"),
        ("path.climb", "x", "helix"),
        ("controller.transversal_poles", ["a", -1, -2, -3], "paper_curve"),
        ("controller.yaw_reference", "north", "paper_curve"),
    ],
)
def test_scenario_non_numeric_strings_name_the_key(paper_params, key, value, path_type):
    params = dict(paper_params, **{"path.type": path_type, key: value})
    raises_naming(ScenarioError, key, Scenario.from_params, params)


def test_params_file_missing(tmp_path):
    missing = tmp_path / "nope.yaml"
    raises_naming(ScenarioError, str(missing), Scenario.from_file, missing)
    raises_naming(ScenarioError, str(missing), load_params_file, missing)


def test_params_file_malformed_yaml(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    vehicle: {mass: [1, 2\n    path: 3\n")
    exc = raises_naming(ScenarioError, str(bad), Scenario.from_file, bad)
    assert "malformed YAML" in str(exc) and "line" in str(exc)


def test_params_file_without_ros_parameters(tmp_path):
    f = tmp_path / "plain.yaml"
    f.write_text("/**:\n  parameters:\n    vehicle:\n      mass: 4.0\n")
    raises_naming(ScenarioError, "ros__parameters", load_params_file, f)
    raises_naming(ScenarioError, "ros__parameters", Scenario.from_file, f)
    g = tmp_path / "list.yaml"
    g.write_text("- 1\n- 2\n")
    raises_naming(ScenarioError, str(g), load_params_file, g)
    h = tmp_path / "scalar_params.yaml"
    h.write_text("/**:\n  ros__parameters: 3\n")
    raises_naming(ScenarioError, "ros__parameters", load_params_file, h)


def test_params_file_is_a_directory(tmp_path):
    raises_naming(ScenarioError, str(tmp_path), load_params_file, tmp_path)


def test_params_file_node_sections(tmp_path):
    """/** first, then the named node's own section overrides it."""
    f = tmp_path / "nodes.yaml"
    f.write_text("/**:\n  ros__parameters:\n    vehicle: {mass: 4.0}\n    sim: {duration: 1}\n"
                 "plant_simulator:\n  ros__parameters:\n    vehicle: {mass: 5.0}\n")
    assert load_params_file(f, node_name="plant_simulator") == {"vehicle.mass": 5.0, "sim.duration": 1}
    assert load_params_file(f, node_name="path_follower") == {"vehicle.mass": 4.0, "sim.duration": 1}


# --- rotors, noise, plant ------------------------------------------------------------------------------


def test_rotor_and_noise_params():
    raises_naming(ParameterError, "rotors.thrust_min", RotorParams, thrust_min=10.0, thrust_max=5.0)
    raises_naming(ParameterError, "rotors.time_constant", RotorParams, time_constant=-1.0)
    raises_naming(ParameterError, "rotors.thrust_max", RotorParams, thrust_max=math.nan)
    raises_naming(ParameterError, "noise.velocity", NoiseParams, velocity=math.inf)
    raises_naming(ParameterError, "noise.seed", NoiseParams, seed=1.5)


def test_plant_rejects_bad_initial_state():
    v = VehicleParams()
    raises_naming(ParameterError, "initial_state", Plant, v, RotorParams(), np.zeros(11))
    raises_naming(ParameterError, "initial_state", Plant, v, RotorParams(), np.full(12, np.nan))
    plant = Plant(v, RotorParams(), np.zeros(12))
    with pytest.raises(ValueError, match="non-finite"):
        plant.step(np.array([1.0, np.inf, 1.0, 1.0]), 0.001)
    np.testing.assert_array_equal(plant.state, np.zeros((1, 12)))  # nothing was integrated
