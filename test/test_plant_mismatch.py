"""Model mismatch (issue 12, item 2): the plant flies its own vehicle and rotors (``plant.*``), the
controller keeps its model (``vehicle.*``, ``rotors.*``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from ftquad_control.compiled.closed_loop import loop_data
from ftquad_control.headless import simulate
from ftquad_control.scenario import CONFIG_DIR, Scenario, ScenarioError
from ftquad_control.tools.run_report import result_metrics
from ftquad_sim.compiled_plant import plant_constants
from ftquad_sim.plant import Plant

REALISTIC = CONFIG_DIR / "realistic.yaml"
MISMATCH = {"plant.vehicle.mass": 5.0, "plant.vehicle.inertia_z": 0.33, "plant.vehicle.rotational_drag": 0.09,
            "plant.rotors.time_constant": 0.02}
HISTORIES = ("state", "rotor_command", "rotor_thrust", "wrench", "mode", "status", "distance", "speed", "det")


def _arrays_equal(a, b) -> bool:
    """Equal bit for bit, NaN included, recursively through the compiled engine's tuples of constants."""
    if isinstance(a, tuple):
        return len(a) == len(b) and all(_arrays_equal(x, y) for x, y in zip(a, b, strict=True))
    return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)


def test_without_a_plant_section_the_plant_is_the_controller_model():
    sc = Scenario.from_file(REALISTIC)
    assert sc.plant_vehicle is sc.vehicle and sc.plant_rotors is sc.rotors


@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_a_plant_section_equal_to_the_model_gives_the_same_run_bit_for_bit(engine):
    base = Scenario.from_file(REALISTIC)
    same = {f"plant.vehicle.{f.name}": getattr(base.vehicle, f.name) for f in dataclasses.fields(base.vehicle)}
    same["plant.rotors.time_constant"] = base.rotors.time_constant
    duration = 1.0 if engine == "compiled" else 0.1
    runs = [simulate(Scenario.from_file(REALISTIC, overrides), duration=duration, fault_time=0.04, engine=engine)
            for overrides in (None, same)]
    for name in HISTORIES:
        assert _arrays_equal(getattr(runs[0], name), getattr(runs[1], name)), name


def test_a_mismatch_changes_the_plant_and_not_the_controller_model():
    base = Scenario.from_file(REALISTIC)
    sc = Scenario.from_file(REALISTIC, MISMATCH)
    assert sc.vehicle == base.vehicle and sc.rotors == base.rotors
    assert (sc.plant_vehicle.mass, sc.plant_vehicle.inertia_z, sc.plant_vehicle.rotational_drag) == (5.0, 0.33, 0.09)
    assert sc.plant_rotors.time_constant == 0.02 and sc.plant_rotors.thrust_max == base.rotors.thrust_max
    assert sc.plant_vehicle.inertia_x == base.vehicle.inertia_x
    # The compiled controller's constants (law, limits, lag lead) are the model's; the plant's are not.
    ld, ld_base = loop_data(sc, 10), loop_data(base, 10)
    assert _arrays_equal(tuple(ld.follower), tuple(ld_base.follower))
    assert _arrays_equal(ld.diagnoser, ld_base.diagnoser)
    assert not np.array_equal(ld.plant, ld_base.plant)
    assert np.array_equal(ld.plant, plant_constants(sc.plant_vehicle, sc.plant_rotors))


@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_the_closed_loop_flies_the_plant_model_with_the_controller_model(engine):
    """Same first command (the controller sees the same state with the same model), then the plant's
    own dynamics: state 1 is the plant model stepped from state 0 under that command."""
    base = Scenario.from_file(REALISTIC)
    sc = Scenario.from_file(REALISTIC, MISMATCH)
    run = simulate(sc, duration=0.1, engine=engine)
    ref = simulate(base, duration=0.1, engine=engine)
    assert np.array_equal(run.rotor_command[0], ref.rotor_command[0])
    assert not np.array_equal(run.state[1], ref.state[1])
    plant = Plant(sc.plant_vehicle, sc.plant_rotors, sc.initial_state)
    for _ in range(round(sc.control_period / sc.plant_step)):
        plant.step(run.rotor_command[0], sc.plant_step)
    np.testing.assert_allclose(run.state[1], plant.state, rtol=1e-12, atol=1e-15)
    # The yaw rate the report expects is the plant's d m g / k_r.
    expected = sc.plant_vehicle.drag_thrust_ratio * sc.plant_vehicle.hover_thrust / sc.plant_vehicle.rotational_drag
    assert result_metrics(run)["yaw_rate_expected_hover_radps"] == pytest.approx(expected, rel=1e-15)


@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_per_vehicle_plant_models_equal_their_single_runs(engine):
    """simulate(plant_values=...) flies each vehicle's plant; each equals the run with that plant.* set."""
    sc = Scenario.from_file(REALISTIC)
    values = {"plant.vehicle.mass": np.array([4.2, 4.493, 4.9]),
              "plant.rotors.time_constant": np.array([0.0, 0.03, 0.05])}
    duration = 2.0 if engine == "compiled" else 0.1
    batch = simulate(sc, size=3, duration=duration, fault_time=0.04, engine=engine, plant_values=values)
    for i in range(3):
        overrides = {key: float(v[i]) for key, v in values.items()}
        single = simulate(Scenario.from_file(REALISTIC, overrides), duration=duration, fault_time=0.04, engine=engine)
        assert batch.plant_vehicle(i).mass == values["plant.vehicle.mass"][i]
        for name in HISTORIES:
            got, want = getattr(batch, name)[:, i], getattr(single, name)[:, 0]
            if engine == "compiled":
                assert _arrays_equal(got, want), (i, name)
            else:  # numpy: the per-vehicle mixer is an einsum, the single plant's a matmul
                np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12, err_msg=f"{i} {name}")
    assert not np.array_equal(batch.state[-1, 0], batch.state[-1, 2])


def _params_file(tmp_path, plant_block: str):
    text = (REALISTIC.read_text() + "\n/**:\n  ros__parameters:\n    plant:\n" + plant_block)
    path = tmp_path / "mismatch.yaml"
    path.write_text(text)
    return path


def test_a_plant_section_in_a_params_file(tmp_path):
    path = _params_file(tmp_path, "      vehicle:\n        mass: 5\n      rotors:\n        time_constant: 0.04\n")
    sc = Scenario.from_file(path)
    assert sc.plant_vehicle.mass == 5.0 and sc.vehicle.mass == 4.493
    assert sc.plant_rotors.time_constant == 0.04 and sc.rotors.time_constant == 0.03


@pytest.mark.parametrize(("block", "message"), [
    ("      vehicle:\n        mas: 5.0\n",
     r"unknown parameter plant\.vehicle\.mas \(did you mean plant\.vehicle\.mass\?\)"),
    ("      vehicle:\n        mass: -1.0\n", r"plant\.vehicle\.mass: must be > 0, got -1\.0"),
    ("      vehicle:\n        mass: heavy\n", r"plant\.vehicle\.mass: expected a double"),
    ("      vehicle:\n        inertia_z: 0.5\n",
     r"plant\.vehicle\.inertia_\*: .* triangle inequality .*\(inertia_z must be ≤ the sum of the other two, 0.354"),
    ("      rotors:\n        time_constant: -0.01\n", r"plant\.rotors\.time_constant: must be in \[0, inf\) s"),
    ("      rotors:\n        thrust_max: -1.0\n",
     r"plant\.rotors\.thrust_min/thrust_max: need thrust_min < thrust_max"),
], ids=["typo", "mass<=0", "type", "triangle", "lag<0", "limits"])
def test_bad_plant_values_are_refused_naming_the_key(tmp_path, block, message):
    with pytest.raises(ScenarioError, match=message):
        Scenario.from_file(_params_file(tmp_path, block))


def test_per_vehicle_plant_values_are_validated_naming_key_and_vehicle():
    sc = Scenario.from_file(REALISTIC)
    with pytest.raises(ScenarioError, match=r"plant\.vehicle\.mass: must be > 0, got -1\.0 \(vehicle 1: "):
        simulate(sc, size=2, duration=0.01, plant_values={"plant.vehicle.mass": np.array([4.0, -1.0])})
    with pytest.raises(ScenarioError, match=r"vehicle\.mass: not a plant model key; accepted: plant\.vehicle\.mass"):
        simulate(sc, size=2, duration=0.01, plant_values={"vehicle.mass": np.array([4.0, 4.0])})
