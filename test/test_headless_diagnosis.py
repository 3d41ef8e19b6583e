"""The residual diagnoser in the headless loop (``diagnoser.announce: diagnosed``), both engines.

The headless runner runs the fault manager's diagnoser on what the fault manager sees (measured
body rates with noise, the commands sent the tick before) and announces what it isolates at the
tick the ROS system would: the two engines agree, the latency is the documented formula, a
fault-free noisy flight raises no false alarm, false alarms are recognised as such, and a lockstep
ROS run equals the headless run to 1e-9 m.
"""

from __future__ import annotations

import math

import _ros_support as rs
import numpy as np
import pytest
import rclpy
from ftquad_control.headless import diagnoser_params, simulate
from ftquad_control.scenario import CONFIG_DIR, Scenario
from ftquad_control.tools.run_report import result_metrics
from ftquad_control.tools.scenario_runner import EQUALITY_TOLERANCE, run_scenario
from ftquad_control.tools.sweep_cli import parse_variation, run_sweep
from ftquad_sim.compiled_diagnosis import CompiledResidualDiagnoser
from ftquad_sim.diagnosis import DiagnoserParams, ResidualDiagnoser
from ftquad_sim.plant import NoiseParams, Plant
from ftquad_sim.rotors import RotorParams
from ftquad_sim.vehicle import ParameterError, VehicleParams

MIDFLIGHT = CONFIG_DIR / "midflight_fault.yaml"
DIAGNOSED = {"diagnoser.announce": "diagnosed"}
T = 0.002


def diagnosed_scenario(noise: bool = True, **overrides) -> Scenario:
    return Scenario.from_file(MIDFLIGHT, {**(rs.TEST_NOISE if noise else {}), **DIAGNOSED, **overrides})


def assert_same_run(a, b) -> None:
    """Two headless results are the same run: positions to 1e-9 m, every decision exactly."""
    np.testing.assert_array_equal(a.time, b.time)
    np.testing.assert_allclose(a.state[..., 6:9], b.state[..., 6:9], rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.rotor_command, b.rotor_command, rtol=0, atol=1e-9)
    for name in ("mode", "switch_time", "detected_rotor", "detection_time", "false_alarm"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.end == b.end


# --- the kernel against the reference ------------------------------------------------------------

@pytest.mark.parametrize("time_constant", [0.0, 0.03])
def test_compiled_diagnoser_equals_the_reference_tick_by_tick(time_constant):
    """Open loop with noisy rates, varying commands, a gap (no command), a NaN sample and a fault:
    every tick's evidence is bit-identical, and the fault is found by both."""
    v, rotors = VehicleParams(), RotorParams(time_constant=time_constant)
    params = DiagnoserParams(body_rate_noise=0.002, window=7)
    plant = Plant(v, rotors, np.zeros(12), NoiseParams(body_rate=0.002, seed=5))
    ref, fast = ResidualDiagnoser(v, rotors, T, params), CompiledResidualDiagnoser(v, rotors, T, params)
    rng = np.random.default_rng(11)
    previous = None
    for k in range(260):
        if k == 150:
            plant.set_health([1.0, 1.0, 0.2, 1.0])
        omega = plant.measure()[0, 3:6]
        if k == 40:
            omega = np.array([np.nan, 0.0, 0.0])
        command = None if k in (0, 60) else previous
        a, b = ref.update(omega, command), fast.update(omega, command)
        assert a == b, (k, a, b)
        previous = v.hover_thrust / 4 + rng.normal(scale=0.5, size=4)
        plant.step(previous, T / 2)
        plant.step(previous, T / 2)
    assert ref.detected_rotor == fast.detected_rotor == 3


def test_compiled_clear_detection_re_arms_as_the_reference():
    """After a detection both re-arm with clear_detection (the fault manager does on a recovery
    announcement), keep their windows, and detect again on the same tick with the same evidence."""
    v, rotors = VehicleParams(), RotorParams(time_constant=0.03)
    params = DiagnoserParams(body_rate_noise=0.002, window=5)
    plant = Plant(v, rotors, np.zeros(12), NoiseParams(body_rate=0.002, seed=3))
    ref, fast = ResidualDiagnoser(v, rotors, T, params), CompiledResidualDiagnoser(v, rotors, T, params)
    command = np.full(4, v.hover_thrust / 4)
    detections = []
    for k in range(200):
        if k == 20:
            plant.set_health([1.0, 0.0, 1.0, 1.0])
        omega = plant.measure()[0, 3:6]
        a, b = ref.update(omega, command if k else None), fast.update(omega, command if k else None)
        assert a == b, (k, a, b)
        assert ref.detected_rotor == fast.detected_rotor, k
        if a.detected_now:
            detections.append(k)
            ref.clear_detection()
            fast.clear_detection()
            assert ref.detected_rotor == fast.detected_rotor == 0
        plant.step(command, T / 2)
        plant.step(command, T / 2)
    assert len(detections) >= 2  # re-armed, the failed rotor is found again


@pytest.mark.parametrize("engine, expected", [("compiled", CompiledResidualDiagnoser), ("numpy", ResidualDiagnoser)])
def test_fault_manager_runs_the_diagnoser_of_the_engine(tmp_path, engine, expected):
    """The fault manager node diagnoses with the kernel the headless runner's engine runs."""
    from ftquad_sim.nodes.fault_manager_node import FaultManagerNode

    rs.fresh_context()
    try:
        node = FaultManagerNode(cli_args=rs.node_args(rs.write_params(tmp_path, {"sim.engine": engine})),
                                start_parameter_services=False)
        try:
            assert type(node.diagnoser) is expected
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown()


# --- both engines in the loop --------------------------------------------------------------------

#: (rotor, fault time s, remaining health): every rotor, on and off the tick grid, total and partial
#: losses, one below the detection threshold (30 % < min_loss = 45 %), one vehicle without fault.
BATCH = [(1, 0.2, 0.0), (2, 0.251, 0.3), (3, 0.3, 0.0), (4, 0.21, 0.4), (2, 0.2, 0.7), (0, 0.0, 1.0)]


@pytest.fixture(scope="module")
def batch_runs():
    scenario = diagnosed_scenario()
    rotor, time_, health = (np.array(c) for c in zip(*BATCH, strict=True))
    kwargs = dict(size=len(BATCH), fault_rotor=rotor, fault_time=time_, fault_health=health, duration=0.5)
    return simulate(scenario, engine="compiled", **kwargs), simulate(scenario, engine="numpy", **kwargs)


def test_engines_agree_in_diagnosed_mode_with_noise(batch_runs):
    compiled, numpy_run = batch_runs
    assert_same_run(compiled, numpy_run)
    # Not trivially equal: the faults above the threshold were found and switched on, the others not.
    assert compiled.detected_rotor.tolist() == [1, 2, 3, 4, 0, 0]
    assert np.all(np.isnan(compiled.detection_time[4:])) and not np.any(compiled.false_alarm)
    found = compiled.detected_rotor > 0
    # A detection reaches the law one period later (the fault manager sets tick k+1's diagnosis from tick k).
    np.testing.assert_allclose(compiled.switch_time[found], compiled.detection_time[found] + T, rtol=0, atol=1e-12)
    assert np.all(np.isnan(compiled.switch_time[~found])) and np.all(compiled.mode[:, ~found] == 0)
    # The follower flies the announced rotor's law from the tick after the detection on.
    for i in np.flatnonzero(found):
        k = int(round(compiled.detection_time[i] / T))
        assert compiled.mode[k, i] == 0 and np.all(compiled.mode[k + 1:, i] == compiled.detected_rotor[i])


def test_diagnosed_mode_ignores_the_detection_delay():
    """announce: diagnosed switches when the diagnoser finds the fault, injected after the delay."""
    kwargs = dict(fault_rotor=2, fault_time=0.2, detection_delay=0.1, duration=0.35)
    diagnosed = simulate(diagnosed_scenario(noise=False), **kwargs)
    injected = simulate(diagnosed_scenario(noise=False, **{"diagnoser.announce": "injected"}), **kwargs)
    assert diagnosed.switch_time[0] == pytest.approx(0.2 + 0.014 + T, abs=1e-12)  # detection + one period
    assert injected.switch_time[0] == pytest.approx(0.3, abs=1e-12)
    # The diagnoser runs in either mode, on the same flight until the first switch.
    assert injected.detection_time[0] == diagnosed.detection_time[0] and injected.detected_rotor[0] == 2
    with pytest.raises(ParameterError, match="diagnoser.announce"):
        simulate(diagnosed_scenario(**{"diagnoser.announce": "guessed"}), duration=0.01)


# --- latency and false alarms --------------------------------------------------------------------

@pytest.mark.parametrize("engine", ["compiled", "numpy"])
def test_detection_latency_is_the_documented_formula(engine):
    """Noise-free flight, faults on the tick grid: latency = (⌈W·min_loss/a⌉ + P − 1)·T exactly
    (ftquad_sim.diagnosis), reported by RunResult and the metrics."""
    scenario = diagnosed_scenario(noise=False)
    rotor = np.array([1, 2, 3, 4])
    health = np.array([0.0, 0.3, 0.4, 0.0])
    result = simulate(scenario, size=4, fault_rotor=rotor, fault_time=0.2, fault_health=health, duration=0.3,
                      engine=engine)
    params = diagnoser_params(scenario)
    nominal = np.array([params.nominal_latency(1.0 - h, T) for h in health])
    assert nominal.tolist() == pytest.approx([0.014, 0.018, 0.020, 0.014], abs=1e-12)  # the docstring's numbers
    np.testing.assert_array_equal(result.detected_rotor, rotor)
    np.testing.assert_allclose(result.detection_time - 0.2, nominal, rtol=0, atol=1e-12)
    for i in range(4):
        m = result_metrics(result, i)
        assert m["detected_rotor"] == rotor[i] and m["false_alarm"] is False
        assert m["diagnoser_latency_s"] == pytest.approx(nominal[i], abs=1e-12)
        assert m["detection_latency_s"] == pytest.approx(nominal[i] + T, abs=1e-12)  # the switch, a period later
        assert m["diagnoser_latency_s"] <= params.latency_bound(T)


def test_noisy_latency_stays_within_a_tick_of_the_formula_and_the_bound(batch_runs):
    compiled, _ = batch_runs
    params = diagnoser_params(compiled.scenario)
    for i, (rotor, time_, health) in enumerate(BATCH[:4]):
        injected_at = math.ceil(time_ / T - 1e-9) * T  # the first tick at or after the fault time
        latency = compiled.detection_time[i] - injected_at
        assert abs(latency - params.nominal_latency(1.0 - health, T)) <= T + 1e-12, (rotor, latency)
        assert 0 < compiled.detection_time[i] - time_ <= params.latency_bound(T) + 1e-12


def test_no_false_alarm_in_fault_free_noisy_flight():
    """Eight fault-free vehicles with noise, starting off the path (a transient), 2 s: nothing detected."""
    scenario = diagnosed_scenario()
    x0 = np.tile(scenario.initial_state, (8, 1))
    x0[:, 6:9] += np.random.default_rng(2).uniform(-0.2, 0.2, (8, 3))
    result = simulate(scenario, size=8, initial_states=x0, fault_rotor=0, duration=2.0)
    assert all(e.label == "completed" for e in result.end)
    assert np.all(result.detected_rotor == 0) and np.all(np.isnan(result.detection_time))
    assert not np.any(result.false_alarm) and np.all(result.mode == 0)
    assert result_metrics(result, 0)["false_alarm"] is False


def test_an_oversensitive_diagnoser_raises_false_alarms_both_engines_flag_them():
    """With no margin against noise the diagnoser fires before the injection: a false alarm, announced
    (diagnosed mode announces what it finds), and the latency is not reported."""
    scenario = diagnosed_scenario(**{"diagnoser.min_loss": 0.01, "diagnoser.min_match": 0.0,
                                     "diagnoser.min_significance": 0.0, "diagnoser.persistence": 1,
                                     "diagnoser.body_rate_noise": 0.0})
    kwargs = dict(size=2, fault_rotor=[2, 0], fault_time=0.2, duration=0.1)
    compiled, numpy_run = simulate(scenario, engine="compiled", **kwargs), simulate(scenario, engine="numpy", **kwargs)
    assert_same_run(compiled, numpy_run)
    assert np.all(compiled.detected_rotor > 0) and np.all(compiled.detection_time < 0.2)
    assert np.all(compiled.false_alarm)
    np.testing.assert_allclose(compiled.switch_time, compiled.detection_time + T, rtol=0, atol=1e-12)
    m = result_metrics(compiled, 0)
    assert m["false_alarm"] is True and m["diagnoser_latency_s"] is None


def test_sweep_reports_detections_and_false_alarms(capsys):
    variations = [parse_variation(v) for v in ("fault.rotor=1,2,3,4", "fault.time=0.1:0.2", "fault.health=0,0.7")]
    report = run_sweep(str(MIDFLIGHT), 6, variations, seed=1, overrides={**rs.TEST_NOISE, **DIAGNOSED},
                       duration=0.3)
    per = report["per_vehicle"]
    losses = [1.0 - m["drawn"]["fault.health"] for m in per]
    expected = sum(1 for a in losses if a >= 0.45)
    assert 0 < expected < 6  # the draws give both detectable and undetectable faults
    d = report["diagnosis"]
    assert report["announce"] == "diagnosed"
    assert (d["faults"], d["detected"], d["undetected"], d["false_alarms"]) == (6, expected, 6 - expected, 0)
    # From the fault time (off the tick grid: up to one period before the injection tick) to the detection.
    bound = diagnoser_params(Scenario.from_file(MIDFLIGHT)).latency_bound(T)
    assert d["latency_s"]["count"] == expected and 0 < d["latency_s"]["min"] <= d["latency_s"]["max"] < bound + T
    assert report["distribution"]["diagnoser_latency_s"]["count"] == expected
    assert "switch_time_s" in report["distribution"] and "detected_rotor" not in report["distribution"]
    from ftquad_control.tools.sweep_cli import format_report

    assert f"{expected} of 6 faults detected" in format_report(report)


# --- ROS lockstep equals headless ----------------------------------------------------------------

def test_lockstep_ros_run_equals_headless_in_diagnosed_mode():
    """Noise on, M3 loses 70 % at 0.3 s, the fault manager's diagnoser announces: the ROS run (three
    nodes in one executor) and the headless run are the same to 1e-9 m, switch at the same tick."""
    overrides = {**rs.TEST_NOISE, **DIAGNOSED, "fault.rotor": 3, "fault.health": 0.3, "fault.time": 0.3,
                 "sim.duration": 0.4}
    run = run_scenario(str(MIDFLIGHT), overrides, in_process=True, compare_headless=True)
    assert run.ok, run.problems
    m = run.metrics
    assert m["ros_max_position_difference_m"] <= EQUALITY_TOLERANCE and m["ros_compared_ticks"] == 201
    ref = simulate(run.result.scenario, duration=0.4)
    np.testing.assert_array_equal(run.result.mode, ref.mode)
    assert np.any(ref.mode == 3)  # the switch is inside the compared run
    np.testing.assert_allclose(run.result.rotor_command, ref.rotor_command, rtol=0, atol=1e-9)
    fs = run.fault_status
    assert (fs.detected_rotor, fs.announced_rotor, fs.false_alarms) == (3, 3, 0)
    assert fs.detected_time == ref.detection_time[0] == m["ros_headless_detection_time_s"]
    assert ref.switch_time[0] == pytest.approx(fs.announced_time, abs=1e-12)
    headless = result_metrics(ref)
    for key in ("detected_rotor", "detection_time_s", "diagnoser_latency_s", "false_alarm", "switch_time_s"):
        assert m[key] == pytest.approx(headless[key], abs=1e-12), key
