"""ftquad_sweep --report DIR: the campaign figures and the numbers behind them."""

from __future__ import annotations

import json

import pytest
from ftquad_control.scenario import CONFIG_DIR
from ftquad_control.tools.sweep import parse_variation, run_sweep
from ftquad_control.tools.sweep_cli import main
from ftquad_control.tools.sweep_report import campaign_data, outcome, write_campaign_report

PARAMS = str(CONFIG_DIR / "realistic.yaml")
VARY = ["fault.rotor=0,2,4", "fault.time=3:12", "initial.position=±0.3"]
SEED_LAW = {"controller.coning_bias": 0.0, "controller.lag_compensation": False, "controller.recovery_duration": 0.0}


@pytest.fixture(scope="module")
def report():
    return run_sweep(PARAMS, 12, [parse_variation(v) for v in VARY], seed=5, overrides=SEED_LAW, duration=20.0)


def test_outcomes_and_recovery_rates_count_the_rows(report):
    rows = report["per_vehicle"]
    data = campaign_data(report)
    assert sum(data["outcomes"].values()) == len(rows) == data["vehicles"]
    for rotor, entry in data["recovery_by_rotor"].items():
        members = [r for r in rows if str(r["fault_rotor"]) == rotor]
        recovered = [r for r in members if r["exit_status"] == "completed" and r["transversal_error_final_m"] <= 0.005]
        assert entry == {"vehicles": len(members), "recovered": len(recovered), "rate": len(recovered) / len(members)}
    assert sum(e["vehicles"] for e in data["recovery_by_fault_time_bin"].values()) == \
        sum(1 for r in rows if r["fault_rotor"])
    assert {outcome(r) for r in rows} >= {"diverged"}  # the seed's law with real rotors
    edges = data["fault_time_bin_edges_s"]
    assert edges == sorted(edges) and edges[0] >= 3.0 and edges[-1] <= 12.0


def test_report_writes_the_figures_and_their_data(report, tmp_path):
    paths = write_campaign_report(report, tmp_path / "campaign")
    names = sorted(p.name for p in paths)
    assert names == sorted(["recovery_by_rotor.png", "recovery_by_fault_time.png", "excursion.png",
                            "outcome_fault.rotor__fault.time.png", "outcome_fault.rotor__initial.position.png",
                            "outcome_fault.time__initial.position.png", "campaign.json"])
    for p in paths:
        head = p.read_bytes()[:8]
        assert head == b"\x89PNG\r\n\x1a\n" if p.suffix == ".png" else head.startswith(b"{")
    assert json.loads((tmp_path / "campaign" / "campaign.json").read_text()) == json.loads(
        json.dumps(campaign_data(report)))


def test_cli_report_folder_is_checked_before_the_sweep(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main([PARAMS, "--vehicles", "2", "--duration", "0.1", "--report", str(blocker / "sub")]) == 2
    err = capsys.readouterr().err
    assert "report folder" in err and str(blocker) in err
