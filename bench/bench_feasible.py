"""Issue 9's figures: the seed's three-rotor law (clipped to the rotor limits) against the coning law.

Each row is one Monte Carlo sweep (``ftquad_sweep``'s engine, same seed so both laws fly the same
draws): failed rotor, fault time 5–15 s, initial offset ±0.5 m, initial attitude ±0.2 rad, health
0–0.3 on ``config/realistic.yaml`` (thrust in [0, 30] N, 30 ms motor lag), the fault announced 50 ms after it
happens or by the residual diagnoser in the loop. "seed" is the seed's law clipped to the limits; "coning + prio"
the coning law (δ = 0.5 N) with the motor-lag lead and the priority allocation (laws/allocation.py), flying the
four-rotor poles after the failure (session 4's controller); "feasible" the same with the faster fault poles
(controller.fault_*_poles, session 5); "+ recovery" that with the recovery controller flying the first 3.5 s after
the announcement (laws/recovery_mpc.py, controller.recovery_duration), as config/realistic.yaml ships.
"Recovered" = completed and ≤ 5 mm from the path at the end, as the law measures it, and "rec.(true)" the same on
the true state's distance (they differ only with sensor noise); "excursion" = the largest transversal
error after the failure (vehicles that diverged count with their error at the end of the run, ≥ 50 m).
Then the two single scenarios of the issue. Each row prints its wall time.

    .venv/bin/python bench/bench_feasible.py [--vehicles 256] [--laws feasible,+ recovery] [--cases 0,1]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import command, figure, header
from ftquad_control.headless import simulate
from ftquad_control.scenario import CONFIG_DIR, Scenario
from ftquad_control.tools.run_report import result_metrics
from ftquad_control.tools.sweep_cli import parse_variation, run_sweep

DRAWS = ("fault.time=5:15", "initial.position=±0.5", "initial.attitude=±0.2", "fault.health=0:0.3")
NOISE = {"noise.position": 0.005, "noise.velocity": 0.005, "noise.attitude": 0.001, "noise.body_rate": 0.002}
CASES = (
    ("realistic, announced 50 ms late", {}, "1,2,3,4"),
    ("realistic, diagnosed", {"diagnoser.announce": "diagnosed"}, "1,2,3,4"),
    ("realistic, diagnosed, M2/M4", {"diagnoser.announce": "diagnosed"}, "2,4"),
    ("realistic, diagnosed + noise", {"diagnoser.announce": "diagnosed", **NOISE}, "1,2,3,4"),
    ("realistic, diagnosed, f_max 25 N", {"diagnoser.announce": "diagnosed", "rotors.thrust_max": 25.0}, "1,2,3,4"),
    ("no lag, announced 50 ms late", {"rotors.time_constant": 0.0}, "1,2,3,4"),
)
SEED_POLES = {"controller.fault_transversal_poles": [-2.0, -2.5, -3.0, -3.5],  # = the four-rotor poles
              "controller.fault_tangential_poles": [-1.5, -2.0, -2.5]}
SEED = {"controller.coning_bias": 0.0, "controller.lag_compensation": False, "controller.allocation": "clip",
        "controller.position_filter_bandwidth": 0.0, "controller.recovery_duration": 0.0, **SEED_POLES}
CONING = {**SEED, "controller.coning_bias": 0.5, "controller.lag_compensation": True}
PRIORITY = {**CONING, "controller.allocation": "priority"}
FEASIBLE = {**PRIORITY, "controller.fault_transversal_poles": [-3.0, -3.5, -4.0, -4.5],
            "controller.fault_tangential_poles": [-5.0, -5.5, -6.0], "controller.recovery_duration": 0.0}
RECOVERY = {**FEASIBLE, "controller.recovery_duration": 3.5}  # as realistic.yaml ships
LAWS = (("seed (clipped)", SEED), ("coning + prio", PRIORITY), ("feasible", FEASIBLE), ("+ recovery", RECOVERY))


def recovered(row: dict, error: str = "transversal_error_final_m") -> bool:
    """Completed and ≤ 5 mm from the path at the end (the law's measured distance, or ``error``)."""
    return row["exit_status"] == "completed" and row[error] is not None and row[error] <= 5e-3


def recovered_true(row: dict) -> bool:
    """Completed and ≤ 5 mm from the path at the end, by the true state's distance (equal without noise)."""
    return recovered(row, "true_transversal_error_final_m")


def outcome(report: dict) -> tuple[float, float, float, float, float, bool]:
    """(recovered as measured, recovered on the true state and completed fractions, median and p95
    excursion (m), every command within the limits)."""
    rows = report["per_vehicle"]
    completed = np.mean([r["exit_status"] == "completed" for r in rows])
    recovered_fraction = np.mean([recovered(r) for r in rows])
    true_fraction = np.mean([recovered_true(r) for r in rows])
    excursion = np.array([r["transversal_error_max_after_fault_m"] for r in rows], dtype=float)
    limits = all(min(r["rotor_thrust_min_N"]) >= 0.0 and max(r["rotor_thrust_max_N"]) <= 30.0 for r in rows)
    median, p95 = float(np.median(excursion)), float(np.quantile(excursion, 0.95))
    return float(recovered_fraction), float(true_fraction), float(completed), median, p95, limits


def detection_summary(report: dict) -> str:
    """The residual diagnoser in the loop: its latency (median, p95, max; s) and its false alarms."""
    rows = report["per_vehicle"]
    latency = np.array([r["diagnoser_latency_s"] for r in rows if r["diagnoser_latency_s"] is not None])
    missed = sum(r["detected_rotor"] == 0 for r in rows)
    false_alarms = sum(bool(r["false_alarm"]) for r in rows)
    if latency.size == 0:
        return f"diagnoser: no detection, {false_alarms} false alarms"
    median, p95 = 1e3 * np.median(latency), 1e3 * np.quantile(latency, 0.95)
    return (f"diagnoser latency median {median:.0f} ms, p95 {p95:.0f} ms, max {1e3 * latency.max():.0f} ms; "
            f"{missed} missed, {false_alarms} false alarms of {len(rows)}")


def by_failed_rotor(report: dict, rotor: int) -> str:
    """Recovered fraction of the vehicles whose drawn failed rotor is ``rotor`` ("-" if none drew it)."""
    rows = [r for r in report["per_vehicle"] if int(r["drawn"]["fault.rotor"]) == rotor]
    if not rows:
        return "-"
    return f"{np.mean([recovered(r) for r in rows]):.0%}"


def _value(metrics: dict, key: str, spec: str = ".3g") -> str:
    """A metric formatted, "-" where the run has none (no mid-flight fault, or it ended early)."""
    value = metrics.get(key)
    return "-" if value is None else format(value, spec)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", type=int, default=256)
    parser.add_argument("--singles-only", action="store_true", help="only the single scenarios, not the sweeps")
    parser.add_argument("--laws", default=",".join(name for name, _ in LAWS),
                        help="comma-separated columns to fly (default all: " + ", ".join(n for n, _ in LAWS) + ")")
    parser.add_argument("--cases", default=",".join(str(i) for i in range(len(CASES))),
                        help="comma-separated row indices (default all: " + "; ".join(
                            f"{i} {c[0]}" for i, c in enumerate(CASES)) + ")")
    args = parser.parse_args()
    laws = [(name, settings) for name, settings in LAWS if name in args.laws.split(",")]
    cases = [CASES[int(i)] for i in args.cases.split(",")]
    header("Issue 9: the seed's law (clipped) vs the coning law, real rotors")
    params = str(CONFIG_DIR / "realistic.yaml")
    print(f"\n{args.vehicles} vehicles per row; draws {', '.join(DRAWS)}; seed 0\n")
    columns = f"{'recovered':>9s} {'rec.(true)':>10s} {'completed':>9s} {'median exc.':>11s} {'p95 exc.':>9s}  limits"
    print(f"  {'case':36s} {'law':15s} {columns}  recovered M1/M2/M3/M4")
    for name, overrides, rotors in ([] if args.singles_only else cases):
        variations = [parse_variation(f"fault.rotor={rotors}")] + [parse_variation(d) for d in DRAWS]
        for law, settings in laws:
            start = time.perf_counter()
            report = run_sweep(params, args.vehicles, variations, seed=0, overrides={**overrides, **settings},
                               batch=64)
            wall = time.perf_counter() - start
            rate, true_rate, completed, median, p95, limits = outcome(report)
            within = "within" if limits else "NO"
            by_rotor = "/".join(by_failed_rotor(report, rotor) for rotor in (1, 2, 3, 4))
            print(f"  {name:36s} {law:15s} {rate:9.1%} {true_rate:10.1%} {completed:9.1%} {median:10.3g}m "
                  f"{p95:8.3g}m  {within}  {by_rotor}  ({wall:.0f} s)", flush=True)
            if true_rate != rate:  # sensor noise: the excursion of the true vehicle too
                true_exc = np.array([r["true_transversal_error_max_after_fault_m"] for r in report["per_vehicle"]],
                                    dtype=float)
                print(f"  {'':36s} {'':15s} true state: median / p95 excursion {np.median(true_exc):.3g} / "
                      f"{np.quantile(true_exc, 0.95):.3g} m", flush=True)
            if settings in (FEASIBLE, RECOVERY) and overrides.get("diagnoser.announce") == "diagnosed":
                print(f"  {'':36s} {'':15s} {detection_summary(report)}", flush=True)
            if settings is RECOVERY:
                figure(f"p95 excursion, {name}", p95, "m", target="≤ 0.5 m", met=p95 <= 0.5,
                       reproduce=command("bench_feasible.py"))
            if settings in (FEASIBLE, RECOVERY):
                figure(f"recovered, {name}, {law}", 100 * rate, "%", reproduce=command("bench_feasible.py"))
                if true_rate != rate:
                    figure(f"recovered on the true state, {name}, {law}", 100 * true_rate, "%",
                           reproduce=command("bench_feasible.py"))
    print("\nSingle scenarios (headless, compiled):")
    for file, overrides in (("realistic.yaml", {}), ("realistic.yaml", {"diagnoser.announce": "diagnosed"}),
                            ("realistic.yaml", {**FEASIBLE}),
                            ("realistic.yaml", {"diagnoser.announce": "diagnosed", **FEASIBLE}),
                            ("realistic.yaml", {**PRIORITY}), ("realistic.yaml", {**SEED}),
                            ("realistic.yaml", {"diagnoser.announce": "diagnosed", **PRIORITY}),
                            ("realistic.yaml", {"diagnoser.announce": "diagnosed", **SEED}),
                            ("paper_limited.yaml", {}), ("paper_limited.yaml", SEED),
                            ("diagnosed_fault.yaml", {}),
                            ("diagnosed_fault.yaml", {"controller.position_filter_bandwidth": 2.0})):
        sc = Scenario.from_file(CONFIG_DIR / file, overrides)
        m = result_metrics(simulate(sc))
        final, excursion = _value(m, "transversal_error_final_m"), _value(m, "transversal_error_max_after_fault_m")
        print(f"  {file:20s} {str(overrides):100s} {m['exit_status']:9s} final {final} m, excursion {excursion} m, "
              f"speed {_value(m, 'speed_mean_last_third_mps', '.5f')} m/s", flush=True)


if __name__ == "__main__":
    main()
