"""ftquad_sweep: the Monte Carlo user feature (draws, distribution, batching, CLI, errors)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from ftquad_control.headless import simulate
from ftquad_control.scenario import CONFIG_DIR, Scenario
from ftquad_control.tools.run_report import result_metrics
from ftquad_control.tools.sweep_cli import ProgressBar, SweepError, main, parse_variation, run_sweep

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
    (["--vary", "mass=1:2"], "--vary mass: unknown key (did you mean plant.vehicle.mass?)"),
    (["--vary", "vehicle.mass=1:2"], "not variable per vehicle"),
    (["--vary", "plant.vehicle.mass=±120%"], "--vary plant.vehicle.mass=±120%: its range [-0.8986, 9.8846] makes the "
                                              "plant invalid: plant.vehicle.mass: must be > 0"),
    (["--vary", "plant.vehicle.mass=-1:5"], "plant.vehicle.mass: must be > 0, got -1.0"),
    (["--vary", "plant.vehicle.inertia_z=±20%"], "inertia_z must be ≤ the sum of the other two, 0.354 kg·m²"),
    (["--vary", "plant.rotors.time_constant=-0.01:0.05"], "plant.rotors.time_constant: must be in [0, inf) s"),
    (["--vary", "plant.vehicle.inertia_x=±10%", "--vary", "plant.vehicle.inertia_z=0.3:0.35"],
     "draws an invalid plant: plant.vehicle.inertia_*"),
    (["--vary", "fault.time=1:2", "--vary", "fault.time=3:4"], "--vary fault.time: given more than once"),
    (["--chunk", "0"], "--chunk: need at least 1 vehicle per chunk, got 0"),
    (["--dask", "tcp://127.0.0.1"], "--dask tcp://127.0.0.1: expected tcp://HOST:PORT (PORT 1..65535)"),
    (["--dask", "local:0"], "--dask local:0: local:N needs N ≥ 1 workers"),
    (["--dask", "127.0.0.1:8786"], "expected tcp://HOST:PORT (an existing scheduler) or local:N"),
    (["--dask", "tcp://127.0.0.1:9", "--dask-timeout", "1"],
     "--dask tcp://127.0.0.1:9: cannot reach the Dask scheduler"),
    (["--dask-timeout", "0"], "--dask-timeout: must be > 0 s"),
    (["--vary", "fault.health=0:2"], "health must stay in"),
    (["--vehicles", "0"], "at least 1"),
    (["--set", "sim.engine=fortran"], "unknown engine"),
])
def test_cli_rejects_bad_input_with_a_message(argv, match, capsys, tmp_path):
    """One line naming the option and the reason, exit 2, no traceback, nothing flown or written."""
    out = tmp_path / "sweep.json"
    assert main([PARAMS, "--duration", "0.1", "--json", str(out), *argv]) == 2
    captured = capsys.readouterr()
    assert match in captured.err
    assert captured.err.count("\n") == 1 and "Traceback" not in captured.err
    assert captured.out == "" and not out.exists()


def test_cli_missing_params_file(capsys):
    assert main(["no/such/file.yaml"]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_cli_writes_csv_rows_equal_to_the_json_rows(tmp_path, capsys):
    import csv

    out, table = tmp_path / "sweep.json", tmp_path / "sweep.csv"
    code = main([PARAMS, "--vehicles", "3", "--vary", "initial.position=±0.05", "--vary", "fault.rotor=0,2",
                 "--vary", "plant.vehicle.mass=±5%", "--duration", "0.3", "--chunk", "2", "--json", str(out),
                 "--csv", str(table)])
    assert code == 0 and capsys.readouterr().err == ""  # not a terminal: no progress bar
    rows = json.loads(out.read_text())["per_vehicle"]
    with open(table, newline="") as f:
        lines = list(csv.DictReader(f))
    assert len(lines) == 3
    for row, line in zip(rows, lines, strict=True):
        assert int(line["vehicle"]) == row["vehicle"]
        assert float(line["initial.position[1]"]) == row["drawn"]["initial.position"][1]
        assert float(line["plant.vehicle.mass"]) == row["drawn"]["plant.vehicle.mass"]
        assert float(line["transversal_error_final_m"]) == row["transversal_error_final_m"]
        assert float(line["rotor_thrust_max_N[m3]"]) == row["rotor_thrust_max_N"][2]
        assert line["exit_status"] == row["exit_status"]
        assert line["transversal_error_max_after_fault_m"] == ("" if row["transversal_error_max_after_fault_m"] is None
                                                               else repr(row["transversal_error_max_after_fault_m"]))


def test_progress_bar_draws_on_a_terminal_only():
    import io

    from ftquad_control.tools.sweep import ChunkResult

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    term, pipe = Terminal(), io.StringIO()
    bars = [ProgressBar(8, term), ProgressBar(8, pipe)]
    for bar in bars:
        bar.update(ChunkResult(0, [], 0.0, 0.0), 2)
        bar.update(ChunkResult(2, [], 0.0, 0.0), 8)
    assert pipe.getvalue() == ""
    text = term.getvalue()
    assert text.startswith("\r[") and "2/8 vehicles" in text and "8/8 vehicles" in text and text.endswith("\n")
    assert bars[0].line(2, 10.0).endswith("ETA 0:30")  # 6 more vehicles at 5 s each
    assert bars[0].line(0, 0.0).endswith("ETA --:--")


def test_keep_history_writes_each_chunk_and_streams_the_same_metrics(tmp_path):
    variations = [parse_variation(v) for v in VARY]
    bare = run_sweep(PARAMS, 3, variations, seed=3, duration=0.4, chunk=2)
    kept = run_sweep(PARAMS, 3, variations, seed=3, duration=0.4, chunk=2, history_folder=str(tmp_path / "h"))
    assert kept["per_vehicle"] == bare["per_vehicle"]
    files = sorted(p.name for p in (tmp_path / "h").iterdir())
    assert files == ["chunk_000000000.npz", "chunk_000000002.npz"]
    with np.load(tmp_path / "h" / "chunk_000000002.npz") as data:
        assert int(data["first_vehicle"]) == 2 and data["distance"].shape[1] == 1
        row = kept["per_vehicle"][2]
        assert data["distance"][int(data["end_step"][0]), 0] == row["transversal_error_final_m"]


def test_inertias_varied_together_are_checked_per_draw():
    """I_x ±10 % alone would break the triangle inequality at I_z = 0.344; with I_z drawn in 0.28-0.31 every
    draw is a rigid body, so the sweep runs."""
    vary = [parse_variation(v) for v in ("plant.vehicle.inertia_x=±10%", "plant.vehicle.inertia_y=±10%",
                                          "plant.vehicle.inertia_z=0.28:0.31")]
    with pytest.raises(SweepError, match=r"plant.vehicle.inertia_x=±10%: its range \[0.1593, 0.1947\]"):
        run_sweep(PARAMS, 2, vary[:1], duration=0.01)
    report = run_sweep(PARAMS, 3, vary, duration=0.01)
    for row in report["per_vehicle"]:
        ix, iy, iz = (row["drawn"][f"plant.vehicle.inertia_{a}"] for a in "xyz")
        assert 0.28 <= iz <= 0.31 and iz <= ix + iy
