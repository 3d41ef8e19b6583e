"""The whole system through ROS: closed loop, equality with the headless run, fault → switch.

Each run is a few tenths of a second to a second of sim time (the law costs a few ms per step).
"""

from __future__ import annotations

import importlib.util
import json

import _ros_support as rs
import numpy as np
import pytest
from ftquad_control.headless import simulate
from ftquad_control.scenario import CONFIG_DIR, load_params_file, validate
from ftquad_control.tools.metrics import METRIC_KEYS
from ftquad_control.tools.run_report import result_metrics
from ftquad_control.tools.scenario_runner import EQUALITY_TOLERANCE, main, run_scenario
from ftquad_msgs_py.topics import TOPICS

#: Faults of the inject → diagnose → announce → switch tests: (rotor, remaining health).
TEST_FAULTS = [(1, 0.0), (2, 0.0), (3, 0.3), (4, 0.0)]
FAULT_TIME = 0.3


def _metrics_equal(a: dict, b: dict) -> None:
    for key in METRIC_KEYS:
        va, vb = a[key], b[key]
        if isinstance(va, (float, list)) and isinstance(vb, (float, list)):
            assert va == pytest.approx(vb, rel=1e-9, abs=1e-12), key
        else:
            assert va == vb, key


def test_lockstep_ros_run_reproduces_the_headless_run_in_process():
    run = run_scenario(str(CONFIG_DIR / "paper.yaml"), {"sim.duration": 0.6}, in_process=True,
                       compare_headless=True)
    assert run.ok, run.problems
    assert run.exit_status == "completed" and len(run.result.time) == 301
    assert run.metrics["ros_max_position_difference_m"] <= EQUALITY_TOLERANCE
    scenario = run.result.scenario
    ref = simulate(scenario, duration=0.6)
    _metrics_equal(run.metrics, result_metrics(ref))
    assert np.array_equal(run.result.mode, ref.mode) and run.metrics["switch_time_s"] == 0.0
    assert np.allclose(run.result.rotor_command, ref.rotor_command, rtol=0, atol=1e-9)


def test_two_ros_runs_are_identical_multi_process_and_in_process(tmp_path):
    overrides = {"sim.duration": 0.2, "fault.time": 0.1, "fault.detection_delay": 0.01}
    base = str(CONFIG_DIR / "midflight_fault.yaml")
    a = run_scenario(base, overrides, in_process=False, log_dir=str(tmp_path / "logs"))
    assert a.ok, a.problems
    b = run_scenario(base, overrides, in_process=True)
    assert b.ok, b.problems
    assert a.metrics["ros_runner"] == "multi-process" and b.metrics["ros_runner"] == "in-process"
    for field in ("state", "rotor_command", "rotor_thrust", "wrench", "mode", "distance", "speed", "yaw_rate"):
        assert np.array_equal(getattr(a.result, field), getattr(b.result, field)), field
    assert a.metrics["switch_time_s"] == pytest.approx(0.11)


@pytest.fixture(scope="module")
def diagnosed_runs():
    """One diagnosed run per test fault (nominal flight, noise, fault at 0.3 s), in process."""
    runs = {}
    for rotor, health in TEST_FAULTS:
        overrides = {**rs.TEST_NOISE, "fault.rotor": rotor, "fault.health": health, "fault.time": FAULT_TIME,
                     "diagnoser.announce": "diagnosed", "sim.duration": FAULT_TIME + 0.04}
        runs[(rotor, health)] = run_scenario(str(CONFIG_DIR / "midflight_fault.yaml"), overrides, in_process=True)
    return runs


@pytest.mark.parametrize(("rotor", "health"), TEST_FAULTS)
def test_inject_diagnose_announce_switch_through_ros(diagnosed_runs, rotor, health):
    run = diagnosed_runs[(rotor, health)]
    assert run.ok, run.problems
    fs = run.fault_status
    assert (fs.injected_rotor, fs.injected_time, fs.injected_health) == (rotor, FAULT_TIME, health)
    assert fs.detected_rotor == rotor and fs.announced_rotor == rotor and fs.false_alarms == 0
    bound = run.metrics["ros_detection_latency_bound_s"]
    assert 0 < fs.detection_latency <= bound + 1e-12
    # The controller switched to the three-rotor law for that rotor at the announcement tick, the tick
    # after the detection (tick k's state sets tick k+1's diagnosis).
    mode = run.result.mode[:, 0]
    first = int(np.flatnonzero(mode)[0])
    assert mode[first] == rotor and np.all(mode[first:] == rotor)
    period = run.result.time[1] - run.result.time[0]
    assert run.result.time[first] == pytest.approx(fs.announced_time) == pytest.approx(fs.detected_time + period)
    assert run.metrics["detection_latency_s"] == pytest.approx(fs.detection_latency + period)
    # Bumpless: the commanded total thrust is continuous across the switch.
    thrust = run.result.wrench[:, 0, 0]
    assert abs(thrust[first] - thrust[first - 1]) < 0.05 * abs(thrust[first - 1])
    assert np.all(np.isfinite(run.result.rotor_command))


def test_detection_latency_summary(diagnosed_runs, capsys):
    latencies = [r.fault_status.detection_latency for r in diagnosed_runs.values()]
    bound = next(iter(diagnosed_runs.values())).metrics["ros_detection_latency_bound_s"]
    with capsys.disabled():
        print(f"\n  detection latency over {len(latencies)} test faults: mean {np.mean(latencies) * 1e3:.1f} ms, "
              f"worst {np.max(latencies) * 1e3:.1f} ms (bound {bound * 1e3:.1f} ms)")
    assert max(latencies) <= bound + 1e-12


def test_no_false_alarm_in_fault_free_noisy_flight_through_ros():
    overrides = {**rs.TEST_NOISE, "fault.rotor": 0, "diagnoser.announce": "diagnosed", "sim.duration": 0.6}
    run = run_scenario(str(CONFIG_DIR / "midflight_fault.yaml"), overrides, in_process=True)
    assert run.ok, run.problems
    assert run.fault_status.detected_rotor == 0 and run.fault_status.false_alarms == 0
    assert np.all(run.result.mode == 0)


def test_runner_command_line_writes_the_headless_json_keys(tmp_path, capsys):
    out = tmp_path / "m.json"
    code = main([str(CONFIG_DIR / "paper.yaml"), "--set", "sim.duration=0.1", "--in-process", "--json", str(out),
                 "--quiet", "--executor", "events"])
    printed = capsys.readouterr().out
    assert code == 0, printed
    metrics = json.loads(out.read_text())
    assert set(METRIC_KEYS) <= set(metrics) and {"wall_time_s", "real_time_factor"} <= set(metrics)
    assert metrics["exit_status"] == "completed" and "transversal_error_final_m" in printed


def test_runner_fails_on_a_failed_run_and_on_bad_parameters(tmp_path, capsys):
    assert main([str(CONFIG_DIR / "paper.yaml"), "--set", "vehicle.mass=-2.0"]) == 2
    assert "vehicle.mass" in capsys.readouterr().err
    # A divergence distance the paper's start point already exceeds: the run ends as diverged.
    code = main([str(CONFIG_DIR / "paper.yaml"), "--set", "sim.divergence_distance=0.01", "--set", "sim.duration=1.0",
                 "--in-process", "--quiet"])
    captured = capsys.readouterr()
    assert code == 1 and "diverged" in captured.out and "the run ended with diverged" in captured.err


def test_paced_mode_runs_the_system():
    overrides = {"sim.lockstep": False, "sim.real_time_factor": 0.1, "sim.duration": 0.1}
    run = run_scenario(str(CONFIG_DIR / "paper.yaml"), overrides, in_process=True)
    assert run.ok, run.problems
    assert run.exit_status == "completed" and not run.metrics["ros_lockstep"]
    # Paced at 0.1×: never faster than asked; slower only on a loaded machine, so no lower bound.
    assert 0.0 < run.metrics["real_time_factor"] <= 0.15


def test_params_files_validate_for_the_runner():
    for name in ("paper.yaml", "midflight_fault.yaml"):
        validate(load_params_file(CONFIG_DIR / name))


@pytest.mark.skipif(importlib.util.find_spec("ftquad_msgs_py.bag.recorder_node") is None, reason="no MCAP recorder")
@pytest.mark.parametrize("in_process", [True, False], ids=["in_process", "processes"])
def test_the_runner_records_every_tick_of_the_run(tmp_path, in_process):
    """In either mode the recorder is a node of the runner's process; the runner's collector takes
    its streams from it. The bag holds every tick, the plant's latched "waiting" status from
    before the start, and the ground truth the runner's result was built from."""
    bag = tmp_path / "bag"
    run = run_scenario(str(CONFIG_DIR / "paper.yaml"), {"sim.duration": 0.1}, in_process=in_process, record=str(bag))
    assert run.ok, run.problems
    from ftquad_msgs_py.bag.publisher_tap import clock_ns
    from ftquad_msgs_py.bag.reader import BagReader
    from ftquad_msgs_py.records import SimStatusRecord
    from rclpy.serialization import deserialize_message

    from ftquad_msgs_py import converters as cv

    raw = BagReader(bag).raw_by_topic()
    first = deserialize_message(raw[TOPICS["sim_status"].name]["data"][0], TOPICS["sim_status"].msg_type)
    assert cv.record_from_message(first, SimStatusRecord).state == "waiting"
    ticks = len(run.result.time)
    period = round(run.result.time[1] * 1e9)

    def stamps(key):
        stamp = clock_ns if key == "clock" else cv.stamp_from_cdr
        return [stamp(data) for data in raw[TOPICS[key].name]["data"]]

    # Every tick (across processes the plant may send a tick again that its peers had not
    # answered yet, as they were still matching: then it is in the bag twice).
    for key in ("clock", "odom", "ground_truth", "rotor_cmd", "rotor_thrust", "wrench_cmd"):
        assert sorted(set(stamps(key))) == [k * period for k in range(ticks)], key
        if in_process:
            assert len(stamps(key)) == ticks, key
    # and the fault manager's for every tick and the one after the last (the last state sets it)
    for key in ("rotor_health", "diagnosis"):
        assert sorted(set(stamps(key))) == [k * period for k in range(ticks + 1)], key
    truth = {}
    for data in raw[TOPICS["ground_truth"].name]["data"]:
        msg = deserialize_message(data, TOPICS["ground_truth"].msg_type)
        truth[cv.stamp_from_cdr(data)] = cv.state_from_odometry(msg)
    assert np.array_equal(np.array([truth[k * period] for k in range(ticks)])[:, 6:], run.result.state[:, 0, 6:])
    counts = {t: len(raw[t]["data"]) for t in raw}
    assert counts[TOPICS["path"].name] == 1 and counts[TOPICS["fault_status"].name] >= 1
