"""Model mismatch: how the seed's law and the feasible controller hold up when the plant is not their model.

realistic.yaml ([0, 30] N rotors, 30 ms motor lag in the model) with the residual diagnoser in the loop
(``diagnoser.announce: diagnosed``), M2 or M4 failing at 5–15 s. Each row draws the same vehicles for
both controllers (same seed), and varies the plant apart from the controller's model
(``--vary plant.*``); a vehicle is *recovered* when it completes within 5 mm of the path
(ftquad_control.tools.sweep_report.outcome). The seed's law: ``controller.coning_bias: 0``, no lag
lead, per-rotor clipping, no position filter; the feasible controller: the file's settings.

    .venv/bin/python bench/bench_mismatch.py [--vehicles 64] [--duration 40]
"""

from __future__ import annotations

import argparse
import statistics

from _common import command, header
from ftquad_control.scenario import CONFIG_DIR
from ftquad_control.tools.sweep import parse_variation, run_sweep
from ftquad_control.tools.sweep_report import outcome

PARAMS = CONFIG_DIR / "realistic.yaml"
BASE = ["fault.rotor=2,4", "fault.time=5:15"]
CONDITIONS = {
    "none (plant = model)": [],
    "mass ±10 %": ["plant.vehicle.mass=±10%"],
    "inertia: I_x, I_y ±10 %, I_z 0.28–0.31 kg·m²": ["plant.vehicle.inertia_x=±10%", "plant.vehicle.inertia_y=±10%",
                                                     "plant.vehicle.inertia_z=0.28:0.31"],
    "rotational drag ±30 %": ["plant.vehicle.rotational_drag=±30%"],
    "motor lag 0–50 ms (model: 30 ms)": ["plant.rotors.time_constant=0:0.05"],
    "all of the above": ["plant.vehicle.mass=±10%", "plant.vehicle.inertia_x=±10%", "plant.vehicle.inertia_y=±10%",
                         "plant.vehicle.inertia_z=0.28:0.31", "plant.vehicle.rotational_drag=±30%",
                         "plant.rotors.time_constant=0:0.05"],
}
CONTROLLERS = {
    "seed's law": {"controller.coning_bias": 0.0, "controller.lag_compensation": False,
                   "controller.allocation": "clip", "controller.position_filter_bandwidth": 0.0,
                   # the four-rotor poles after the failure too, as the seed
                   "controller.fault_transversal_poles": [-2.0, -2.5, -3.0, -3.5],
                   "controller.fault_tangential_poles": [-1.5, -2.0, -2.5], "controller.recovery_duration": 0.0},
    # session 5's controller (the README's table); as shipped it adds the recovery phase (docs §6c)
    "feasible controller": {"controller.recovery_duration": 0.0},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--vehicles", type=int, default=64, help="vehicles per row (default 64)")
    parser.add_argument("--duration", type=float, default=40.0, help="simulated time per vehicle, s (default 40)")
    args = parser.parse_args()
    header(f"Model mismatch, realistic.yaml + diagnoser, M2/M4 at 5–15 s, {args.vehicles} vehicles per row")
    print(f"  {'plant mismatch':46s} {'controller':20s} {'recovered':>9s} {'completed':>9s} "
          f"{'median excursion (m)':>21s} {'completed: median final error (m)':>34s}")
    for condition, vary in CONDITIONS.items():
        for name, overrides in CONTROLLERS.items():
            report = run_sweep(str(PARAMS), args.vehicles, [parse_variation(v) for v in BASE + vary], seed=0,
                               overrides={"diagnoser.announce": "diagnosed", **overrides}, duration=args.duration)
            rows = report["per_vehicle"]
            recovered = sum(outcome(r) == "recovered" for r in rows) / len(rows)
            completed = sum(r["exit_status"] == "completed" for r in rows) / len(rows)
            excursions = [r["transversal_error_max_after_fault_m"] for r in rows
                          if r["transversal_error_max_after_fault_m"] is not None]
            median = statistics.median(excursions) if excursions else float("nan")
            finals = [r["transversal_error_final_m"] for r in rows if r["exit_status"] == "completed"]
            final = statistics.median(finals) if finals else float("nan")
            print(f"  {condition:46s} {name:20s} {100 * recovered:8.1f}% {100 * completed:8.1f}% {median:21.4g} "
                  f"{final:34.3g}")
    print(f"    reproduce: {command('bench_mismatch.py', '--vehicles', str(args.vehicles))}")


if __name__ == "__main__":
    main()
