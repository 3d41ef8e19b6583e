"""``ftquad_analyze`` on a bag of a fake run: metrics from the recorded topics, the scenario from the
params file stored in the bag, figures written, clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _bag_support import (
    FAKE_TOPICS,
    TICK_NS,
    fault_status,
    path_message,
    serialized,
    sim_status,
    tick_messages,
)
from ftquad_control.tools.analyze_cli import analyze_bag, main
from ftquad_msgs_py.bag.writer import BagWriter

CONFIG = Path(__file__).resolve().parents[1] / "config" / "paper.yaml"
TICKS = 300
FAULT_NS = 50 * TICK_NS


def write_run(path: Path, attach: bool = True) -> None:
    with BagWriter(path) as bag:
        for name, (type_name, _kind) in FAKE_TOPICS.items():
            bag.create_topic(name, type_name)
        bag.create_topic("/ftquad/fault_status", "diagnostic_msgs/msg/DiagnosticArray")
        bag.create_topic("/ftquad/sim_status", "diagnostic_msgs/msg/DiagnosticArray")
        if attach:
            bag.add_attachment("paper.yaml", CONFIG.read_bytes(), "application/yaml")
        bag.write("/ftquad/path", serialized({"p": path_message()})["p"], 0)
        bag.write("/ftquad/fault_status", serialized({"f": fault_status(0, 0, None)})["f"], 0)
        bag.write("/ftquad/sim_status", serialized({"s": sim_status(0, "running")})["s"], 0)
        for k in range(1, TICKS + 1):
            for topic, data in serialized(tick_messages(k)).items():
                bag.write(topic, data, k * TICK_NS)
            if k * TICK_NS == FAULT_NS:
                bag.write("/ftquad/fault_status", serialized({"f": fault_status(FAULT_NS, 2, 0.05)})["f"], FAULT_NS)
        end = TICKS * TICK_NS
        bag.write("/ftquad/sim_status", serialized({"s": sim_status(end, "ended", "completed")})["s"], end)


@pytest.fixture(scope="module")
def run_bag(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("analyze") / "run"
    write_run(path)
    return path


def test_metrics_come_from_the_recorded_topics_and_the_stored_scenario(run_bag):
    analysis = analyze_bag(run_bag)
    m = analysis.metrics
    t = np.arange(1, TICKS + 1) * TICK_NS * 1e-9
    speed = 0.3 + 1e-3 * np.sin(np.arange(1, TICKS + 1))
    last = t >= t[0] + (t[-1] - t[0]) * 2 / 3
    assert analysis.sources["scenario"] == "bag attachment paper.yaml"
    assert analysis.sources["position"] == "/ftquad/odom"
    assert m["exit_status"] == "completed"
    assert m["duration_s"] == pytest.approx(t[-1])
    assert m["transversal_error_final_m"] == pytest.approx(0.9 * np.exp(-t[-1]))
    assert m["speed_mean_last_third_mps"] == pytest.approx(np.mean(speed[last]))
    assert m["speed_error_rms_last_third_mps"] == pytest.approx(np.sqrt(np.mean((speed[last] - 0.3) ** 2)))
    assert m["yaw_rate_final_radps"] == pytest.approx(0.7)
    assert m["yaw_rate_expected_hover_radps"] == pytest.approx(0.016 * 4.493 * 9.8 / 0.074)
    assert m["rotor_thrust_max_N"] == pytest.approx([11.0 + t[-1], 0.0, 11.0 - t[0], 22.0 + 0.5 * t[-1]])
    assert m["fault_rotor"] == 2 and m["fault_time_s"] == pytest.approx(0.05)
    assert m["switch_time_s"] == pytest.approx(0.05) and m["detection_latency_s"] == pytest.approx(0.0)
    assert m["saturated_fraction"] == 0.0
    data = analysis.figure_data
    assert np.array_equal(data.mode, np.where(np.arange(1, TICKS + 1) >= 50, 2, 0))
    assert data.position.shape == (TICKS, 3) and data.path_points.shape[1] == 3


def test_cli_writes_figures_and_json(run_bag, tmp_path, capsys):
    out, js = tmp_path / "figs", tmp_path / "m.json"
    assert main([str(run_bag), "--out", str(out), "--json", str(js)]) == 0
    printed = capsys.readouterr().out
    assert "exit_status" in printed and "completed" in printed
    names = sorted(p.name for p in out.glob("*.png"))
    assert {"fig1_path_3d.png", "fig2_speed.png", "fig3_yaw_rate.png"} <= set(names)
    payload = json.loads(js.read_text())
    assert payload["fault_rotor"] == 2 and len(payload["figures"]) == len(names)


def test_without_a_stored_scenario_the_desired_speed_is_unknown(tmp_path, capsys):
    path = tmp_path / "bare"
    write_run(path, attach=False)
    analysis = analyze_bag(path)
    assert np.isnan(analysis.metrics["speed_error_rms_last_third_mps"])
    assert any("pass --params" in n for n in analysis.notes)
    assert analysis.sources["path"] == "/ftquad/path"
    # --params supplies it
    assert analyze_bag(path, params=str(CONFIG)).metrics["yaw_rate_expected_hover_radps"] > 0


def test_cli_errors_are_one_line(tmp_path, capsys):
    assert main([str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: no bag at") and "Traceback" not in err
    other = tmp_path / "other"
    with BagWriter(other) as bag:
        bag.create_topic("/chatter", "rosgraph_msgs/msg/Clock")
    assert main([str(other), "--no-figures"]) == 2
    assert "not a recording of an ftquad run" in capsys.readouterr().err
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "junk_0.mcap").write_bytes(b"\x00" * 64)
    assert main([str(tmp_path / "junk")]) == 2
    assert "not an MCAP file" in capsys.readouterr().err
