"""A vehicle's row in a sweep equals its single headless run, whatever the chunking, the workers and the
other vehicles (issue 12, item 1): every metric key, bit for bit on the compiled engine."""

from __future__ import annotations

import numpy as np
import pytest
from ftquad_control.headless import simulate
from ftquad_control.scenario import CONFIG_DIR, Scenario
from ftquad_control.tools.metrics import METRIC_KEYS, accumulate_history, fault_threshold, window_threshold
from ftquad_control.tools.run_report import result_metrics
from ftquad_control.tools.sweep import parse_variation, run_sweep

SEED_LAW = {"controller.coning_bias": 0.0, "controller.lag_compensation": False, "controller.recovery_duration": 0.0}
DURATION = 30.0
#: name: (params file, --set, --vary, vehicles, the exit statuses the draws give)
CASES = {
    # the seed's law with [0, 30] N rotors: diverges between 10 and 22 s (one inside the last third), or completes
    "realistic": ("realistic.yaml", SEED_LAW, ["fault.time=3:22", "fault.rotor=0,2,4", "initial.position=±0.3",
                                               "plant.vehicle.mass=±5%", "fault.detection_delay=0.05,2"], 10,
                  {"completed", "diverged"}),
    # unbounded rotors, the nominal law flying on for 2 s after some failures: tumbles at 6.7-15.3 s, or completes
    "midflight": ("midflight_fault.yaml", {"sim.divergence_distance": 3.5},
                  ["fault.time=2:20", "fault.rotor=0,1,2,3,4", "initial.position=±0.3", "plant.vehicle.mass=±5%",
                   "fault.detection_delay=0.05,0.3,2"], 12, {"completed", "tumbling"}),
}
SEED = 5


def _sweep(case: str, **options) -> dict:
    params, overrides, vary, vehicles, _ = CASES[case]
    options.setdefault("vehicles", vehicles)
    return run_sweep(str(CONFIG_DIR / params), options.pop("vehicles"), [parse_variation(v) for v in vary], seed=SEED,
                     overrides=overrides, duration=DURATION, **options)


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    """(case name, its sweep in one chunk)."""
    return request.param, _sweep(request.param, chunk=1000)


def _single_run_metrics(case: str, drawn: dict) -> dict:
    """``ftquad_headless PARAMS --set KEY=VALUE ...`` with the row's drawn values: one vehicle alone."""
    params, overrides, *_ = CASES[case]
    scenario = Scenario.from_file(CONFIG_DIR / params, {**overrides, **drawn})
    return result_metrics(simulate(scenario, duration=DURATION))


def test_the_draws_give_the_mix_of_ends(case):
    name, report = case
    rows = report["per_vehicle"]
    assert {r["exit_status"] for r in rows} == CASES[name][4]
    ended = sorted(r["duration_s"] for r in rows if r["exit_status"] != "completed")
    assert len(ended) >= 3 and ended[0] < ended[-1] - 2.0  # ended at different times
    assert any(r["transversal_error_max_last_third_m"] is None for r in rows)  # ended before the last third
    assert any(r["transversal_error_max_last_third_m"] is not None for r in rows)


def test_every_row_equals_its_single_headless_run_for_every_metric(case):
    name, report = case
    for row in report["per_vehicle"]:
        alone = _single_run_metrics(name, row["drawn"])
        assert set(alone) == set(METRIC_KEYS)
        for key in METRIC_KEYS:
            assert row[key] == alone[key], (row["vehicle"], key, row[key], alone[key])


@pytest.mark.parametrize("chunk", [1, 3])
def test_rows_do_not_depend_on_the_chunking(case, chunk):
    name, report = case
    again = _sweep(name, chunk=chunk)
    assert again["chunks"] == -(-report["vehicles"] // chunk)
    assert again["per_vehicle"] == report["per_vehicle"]


def test_rows_do_not_depend_on_how_many_vehicles_are_drawn(case):
    """The first 4 vehicles of a 4-vehicle sweep are the first 4 of the full one: draws and metrics."""
    name, report = case
    fewer = _sweep(name, vehicles=4, chunk=4)
    assert fewer["per_vehicle"] == report["per_vehicle"][:4]


def test_rows_do_not_depend_on_the_threads(case):
    name, report = case
    assert _sweep(name, chunk=1000, threads=1)["per_vehicle"] == report["per_vehicle"]


def test_rows_do_not_depend_on_the_dask_workers(case):
    name, report = case
    on_dask = _sweep(name, dask="local:2", chunk=4)
    assert on_dask["executor"] == "local:2" and on_dask["workers"] == 2
    assert on_dask["per_vehicle"] == report["per_vehicle"]


@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_streamed_metrics_equal_the_metrics_of_the_histories(engine):
    """The accumulators filled as the vehicles fly equal metrics.accumulate_history on the recorded rows,
    column by column, bit for bit (both engines), and a run without histories has the same ones."""
    params, overrides, *_ = CASES["realistic"]
    duration = DURATION if engine == "compiled" else 1.0
    sc = Scenario.from_file(CONFIG_DIR / params, {**overrides, "fault.detection_delay": 0.05})
    rotors, times = np.array([2, 4, 0]), np.array([5.0, 12.0, 0.0]) if engine == "compiled" else np.array([0.5, 0.3, 0])
    kept = simulate(sc, size=3, fault_rotor=rotors, fault_time=times, duration=duration, engine=engine)
    bare = simulate(sc, size=3, fault_rotor=rotors, fault_time=times, duration=duration, engine=engine,
                    keep_history=False)
    assert bare.state is None and bare.distance is None
    assert np.array_equal(kept.metrics_accumulator, bare.metrics_accumulator)
    # Without histories the compiled engine skips vehicles whose run ended: the same events and ends.
    for name in ("switch_time", "detection_time", "detected_rotor", "false_alarm", "end_step", "time"):
        assert np.array_equal(getattr(kept, name), getattr(bare, name), equal_nan=name != "detected_rotor"
                              and name != "false_alarm" and name != "end_step"), name
    assert kept.end == bare.end
    window_from = window_threshold(round(duration / sc.control_period) * sc.control_period)
    for i in range(3):
        rows = kept.vehicle_rows(i)
        expected = accumulate_history(
            kept.time[rows], kept.distance[rows, i], kept.speed[rows, i], kept.yaw_rate[rows, i],
            kept.rotor_thrust[rows, i], kept.saturated[rows, i], sc.speed.derivatives(kept.arc_length[rows, i])[0],
            window_from, fault_threshold(int(rotors[i]), float(times[i]) if rotors[i] else None),
            kept.true_distance[rows, i])
        assert np.array_equal(kept.metrics_accumulator[i], expected, equal_nan=True), i
    if engine == "compiled":
        assert [e.label for e in kept.end][:2] == ["diverged", "diverged"] and kept.end[2].label == "completed"


def test_numpy_engine_rows_equal_their_single_runs_to_rounding():
    """The numpy engine (the reference loop, slow: 1 s) on the same mix: equal to ~1e-12 (batched linear algebra)."""
    params, overrides, vary, *_ = CASES["midflight"]
    report = run_sweep(str(CONFIG_DIR / params), 3, [parse_variation(v) for v in vary], seed=SEED,
                       overrides={**overrides, "fault.time": 0.2}, duration=1.0, engine="numpy",
                       chunk=3)
    for row in report["per_vehicle"]:
        scenario = Scenario.from_file(CONFIG_DIR / params, {**overrides, **row["drawn"]})
        alone = result_metrics(simulate(scenario, duration=1.0, engine="numpy"))
        for key in METRIC_KEYS:
            got, want = row[key], alone[key]
            if isinstance(want, float) or isinstance(want, list):
                assert np.allclose(got, want, rtol=1e-9, atol=1e-12), (key, got, want)
            else:
                assert got == want, key


@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_with_sensor_noise_each_vehicle_has_its_own_stream(engine):
    """diagnosed_fault.yaml (sensor noise, the diagnoser in the loop): each row equals its single run with the
    drawn noise.seed, in any chunking; the vehicles' noise differs."""
    params = str(CONFIG_DIR / "diagnosed_fault.yaml")
    duration = 12.0 if engine == "compiled" else 0.3
    overrides = {"fault.time": 10.0 if engine == "compiled" else 0.1}
    vary = [parse_variation(v) for v in ("fault.rotor=1,2,3,4", "initial.position=±0.1")]
    runs = [run_sweep(params, 4, vary, seed=3, overrides=overrides, duration=duration, chunk=chunk, engine=engine)
            for chunk in (4, 1)]
    rows = runs[0]["per_vehicle"]
    seeds = [r["drawn"]["noise.seed"] for r in rows]
    assert len(set(seeds)) == 4 and all(isinstance(s, int) and 0 <= s < 2**31 for s in seeds)
    for row in rows:
        scenario = Scenario.from_file(params, {**overrides, **row["drawn"]})
        alone = result_metrics(simulate(scenario, duration=duration, engine=engine))
        for key in METRIC_KEYS:
            if engine == "compiled":
                assert row[key] == alone[key], (row["vehicle"], key)
            elif isinstance(alone[key], (float, list)):
                assert np.allclose(row[key], alone[key], rtol=1e-9, atol=1e-12), key
            else:
                assert row[key] == alone[key], key
    if engine == "compiled":
        assert runs[1]["per_vehicle"] == rows
        assert rows[0]["detected_rotor"] == rows[0]["fault_rotor"]  # the diagnoser works through the noise
