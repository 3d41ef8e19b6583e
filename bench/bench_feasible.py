"""Issue 9's figures: the seed's three-rotor law (clipped to the rotor limits) against the coning law.

Each row is one Monte Carlo sweep (``ftquad_sweep``'s engine, same seed so both laws fly the same
draws): failed rotor, fault time 5–15 s, initial offset ±0.5 m, initial attitude ±0.2 rad, health
0–0.3 on ``config/realistic.yaml`` (thrust in [0, 30] N), with and without its 30 ms motor lag.
"Recovered" = completed and ≤ 5 mm from the path at the end; "excursion" = the largest transversal
error after the failure (vehicles that diverged count with their error at the end of the run, ≥ 50 m).
Then the two single scenarios of the issue.

    .venv/bin/python bench/bench_feasible.py [--vehicles 256]
"""

from __future__ import annotations

import argparse

import numpy as np
from _common import command, figure, header
from ftquad_control.headless import simulate
from ftquad_control.run_report import result_metrics
from ftquad_control.scenario import CONFIG_DIR, Scenario
from ftquad_control.sweep_cli import parse_variation, run_sweep

DRAWS = ("fault.time=5:15", "initial.position=±0.5", "initial.attitude=±0.2", "fault.health=0:0.3")
CASES = (
    ("realistic (30 ms lag), M1–M4", {}, "1,2,3,4"),
    ("no lag, M1–M4", {"rotors.time_constant": 0.0}, "1,2,3,4"),
    ("no lag, M2/M4", {"rotors.time_constant": 0.0}, "2,4"),
    ("no lag, M2/M4, f_max 25 N", {"rotors.time_constant": 0.0, "rotors.thrust_max": 25.0}, "2,4"),
    ("no lag, M2/M4, diagnosed + noise", {"rotors.time_constant": 0.0, "diagnoser.announce": "diagnosed",
                                          "noise.position": 0.005, "noise.velocity": 0.005,
                                          "noise.attitude": 0.001, "noise.body_rate": 0.002}, "2,4"),
)
LAWS = (("seed (clipped)", 0.0), ("coning 0.5 N", 0.5))


def outcome(report: dict) -> tuple[float, float, float, bool]:
    """(recovered fraction, median and p95 excursion (m), every command within the limits)."""
    rows = report["per_vehicle"]
    recovered = np.mean([r["exit_status"] == "completed" and r["transversal_error_final_m"] <= 5e-3 for r in rows])
    excursion = np.array([r["transversal_error_max_after_fault_m"] for r in rows], dtype=float)
    limits = all(min(r["rotor_thrust_min_N"]) >= 0.0 and max(r["rotor_thrust_max_N"]) <= 30.0 for r in rows)
    return float(recovered), float(np.median(excursion)), float(np.quantile(excursion, 0.95)), limits


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", type=int, default=256)
    args = parser.parse_args()
    header("Issue 9: the seed's law (clipped) vs the coning law, real rotors")
    params = str(CONFIG_DIR / "realistic.yaml")
    print(f"\n{args.vehicles} vehicles per row; draws {', '.join(DRAWS)}; seed 0\n")
    print(f"  {'case':36s} {'law':15s} {'recovered':>9s} {'median exc.':>11s} {'p95 exc.':>9s}  limits")
    for name, overrides, rotors in CASES:
        variations = [parse_variation(f"fault.rotor={rotors}")] + [parse_variation(d) for d in DRAWS]
        for law, bias in LAWS:
            report = run_sweep(params, args.vehicles, variations, seed=0,
                               overrides={**overrides, "controller.coning_bias": bias}, batch=64)
            recovered, median, p95, limits = outcome(report)
            within = "within" if limits else "NO"
            print(f"  {name:36s} {law:15s} {recovered:9.1%} {median:10.3g}m {p95:8.3g}m  {within}", flush=True)
            if bias:
                figure(f"recovered, {name}", 100 * recovered, "%", reproduce=command("bench_feasible.py"))
    print("\nSingle scenarios (headless, compiled):")
    for file, overrides in (("realistic.yaml", {"controller.coning_bias": 0.5}),
                            ("realistic.yaml", {"controller.coning_bias": 0.5, "rotors.time_constant": 0.0}),
                            ("paper_limited.yaml", {}), ("paper_limited.yaml", {"controller.coning_bias": 0.0})):
        sc = Scenario.from_file(CONFIG_DIR / file, overrides)
        m = result_metrics(simulate(sc))
        print(f"  {file:20s} {str(overrides):62s} {m['exit_status']:9s} final {m['transversal_error_final_m']:.3g} m, "
              f"excursion {m['transversal_error_max_after_fault_m']:.3g} m, "
              f"speed {m['speed_mean_last_third_mps']:.5f} m/s")


if __name__ == "__main__":
    main()
