"""ftquad_sweep: the Monte Carlo user feature (draws, distribution, batching, CLI, errors)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from ftquad_control.headless import simulate
from ftquad_control.scenario import CONFIG_DIR, Scenario
from ftquad_control.tools.run_report import result_metrics
from ftquad_control.tools.sweep_cli import SweepError, main, parse_variation, run_sweep

PARAMS = str(CONFIG_DIR / "midflight_fault.yaml")
VARY = ["initial.position=±0.1", "fault.time=0.1:0.3", "fault.rotor=1,2", "initial.attitude=+-0.02"]


def test_parse_variation_forms_and_errors():
    assert parse_variation("initial.position=±0.5").kind == "offset"
    assert parse_variation("initial.position=+-0.5").values == (0.5,)
    assert parse_variation("fault.time=5:15").values == (5.0, 15.0)
    assert parse_variation("fault.rotor=1,2,4").values == (1.0, 2.0, 4.0)
    for bad, match in [("vehicle.mass=1:2", "not variable per vehicle"), ("fault.time=15:5", "SPEC must be"),
                       ("fault.time", "expected KEY=SPEC"), ("fault.time=a:b", "SPEC must be"),
                       ("fault.rotor=±1", "rotors"), ("initial.position=±nan", "SPEC must be")]:
        with pytest.raises(SweepError, match=match):
            parse_variation(bad)


@pytest.fixture(scope="module")
def report():
    return run_sweep(PARAMS, 5, [parse_variation(v) for v in VARY], seed=3, duration=0.6)


def test_report_draws_and_distribution(report):
    assert report["vehicles"] == 5 and len(report["per_vehicle"]) == 5
    assert sum(report["exit_status"].values()) == 5
    base = Scenario.from_file(PARAMS).initial_state
    for m in report["per_vehicle"]:
        drawn = m["drawn"]
        assert np.all(np.abs(np.array(drawn["initial.position"]) - base[6:9]) <= 0.1)
        assert 0.1 <= drawn["fault.time"] <= 0.3 and drawn["fault.rotor"] in (1, 2)
        assert m["fault_rotor"] == drawn["fault.rotor"]
        assert m["fault_time_s"] == pytest.approx(round(drawn["fault.time"], 12))
    for key, s in report["distribution"].items():
        if s["count"]:
            assert s["min"] <= s["median"] <= s["p95"] <= s["max"], key
    assert report["distribution"]["switch_time_s"]["count"] == 5
    assert report["vehicle_seconds_per_second"] > 0


def test_each_vehicle_is_its_own_headless_run(report):
    """Vehicle 2 of the batch equals a one-vehicle simulate() with its draws."""
    m = report["per_vehicle"][2]
    scenario = Scenario.from_file(PARAMS)
    x0 = scenario.initial_state.copy()
    x0[6:9] = m["drawn"]["initial.position"]
    x0[0:3] = m["drawn"]["initial.attitude"]
    alone = result_metrics(simulate(scenario, initial_states=x0[None], fault_rotor=m["drawn"]["fault.rotor"],
                                    fault_time=m["drawn"]["fault.time"], duration=0.6))
    for key, value in alone.items():
        if isinstance(value, float):
            assert m[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
        else:
            assert m[key] == value, key


def test_seed_batching_and_engine(report):
    variations = [parse_variation(v) for v in VARY]
    again = run_sweep(PARAMS, 5, variations, seed=3, duration=0.6, batch=2)
    other = run_sweep(PARAMS, 5, variations, seed=4, duration=0.6)
    assert [m["drawn"] for m in again["per_vehicle"]] == [m["drawn"] for m in report["per_vehicle"]]
    assert [m["drawn"] for m in other["per_vehicle"]] != [m["drawn"] for m in report["per_vehicle"]]
    for a, b in zip(again["per_vehicle"], report["per_vehicle"], strict=True):
        assert a["transversal_error_final_m"] == pytest.approx(b["transversal_error_final_m"], rel=1e-9)
    slow = run_sweep(PARAMS, 2, variations, seed=3, duration=0.2, engine="numpy")
    fast = run_sweep(PARAMS, 2, variations, seed=3, duration=0.2, engine="compiled")
    assert slow["engine"] == "numpy" and fast["engine"] == "compiled"
    for a, b in zip(slow["per_vehicle"], fast["per_vehicle"], strict=True):
        assert a["transversal_error_final_m"] == pytest.approx(b["transversal_error_final_m"], rel=1e-8, abs=1e-12)


def test_cli_prints_the_distribution_and_writes_json(tmp_path, capsys):
    out = tmp_path / "sweep.json"
    code = main([PARAMS, "--vehicles", "3", "--vary", "initial.position=±0.05", "--vary", "fault.time=0.1:0.2",
                 "--duration", "0.3", "--seed", "1", "--json", str(out)])
    text = capsys.readouterr().out
    assert code == 0
    assert "transversal_error_final_m" in text and "median" in text and "vehicle-s per s" in text
    data = json.loads(out.read_text())
    assert data["vehicles"] == 3 and data["vary"] == {"initial.position": "±0.05", "fault.time": "0.1:0.2"}
    assert len(data["per_vehicle"]) == 3


@pytest.mark.parametrize("argv,match", [
    (["--vary", "mass=1:2"], "not variable per vehicle"),
    (["--vary", "fault.health=0:2"], "health must stay in"),
    (["--vehicles", "0"], "at least 1"),
    (["--set", "sim.engine=fortran"], "unknown engine"),
])
def test_cli_rejects_bad_input_with_a_message(argv, match, capsys):
    assert main([PARAMS, "--duration", "0.1", *argv]) == 2
    assert match in capsys.readouterr().err


def test_cli_missing_params_file(capsys):
    assert main(["no/such/file.yaml"]) == 2
    assert "does not exist" in capsys.readouterr().err
