"""The recovery controller (controller.recovery_*): excursion after a mid-flight failure, with and without it,
and the cost of a re-plan.

For each failed rotor, config/realistic.yaml (thrust in [0, 30] N, 30 ms lag, the failure at 10 s) flies
headless twice on the same scenario: the feasible controller alone (``controller.recovery_duration: 0``)
and with the recovery phase as the file ships it. Printed per run: how it ended, the largest true distance
to the path after the failure, when it was last above 5 mm (s after the failure), the distance at the
end, the last third's speed and the rotor commands' range. Then the time of one re-plan from the
controller's switch state, numpy engine vs compiled engine (one numba call per re-plan), best of ``--repeats``.

    .venv/bin/python bench/bench_recovery_mpc.py [--rotors 1,2,3,4] [--announce injected,diagnosed]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _common import command, figure, header
from ftquad_control.headless import simulate
from ftquad_control.laws.recovery_mpc import RecoveryMPC
from ftquad_control.scenario import CONFIG_DIR, Scenario
from ftquad_control.tools.run_report import result_metrics

CONFIG = CONFIG_DIR / "realistic.yaml"


def fly(overrides: dict) -> tuple[dict, float]:
    """The run's metrics and the time after the failure at which it was last more than 5 mm off, s."""
    sc = Scenario.from_file(CONFIG, overrides)
    run = simulate(sc, 1)
    m = result_metrics(run)
    k = int(np.argmax(run.time >= sc.fault.time))
    above = np.flatnonzero(run.true_distance[k:, 0] > 5e-3)
    settle = float(run.time[k + above[-1] + 1] - sc.fault.time) if len(above) and k + above[-1] + 1 < len(run.time) \
        else (np.inf if len(above) else 0.0)
    return m, settle


def switch_state(rotor: int):
    """realistic.yaml with ``rotor`` failing: the scenario, and at the switch the extended state (16,), the
    projection's warm start and the last command (4,), N."""
    sc = Scenario.from_file(CONFIG, {"fault.rotor": rotor})
    run = simulate(sc, 1, duration=sc.fault.time + 0.2, engine="compiled")
    k = int(np.flatnonzero(run.mode[:, 0] != 0)[0])
    health = np.ones(4)
    health[rotor - 1] = 0.0
    z = np.concatenate([run.state[k, 0], run.rotor_thrust[k, 0] * health])
    return sc, z, float(run.lam[k, 0]), run.rotor_command[k - 1, 0]


def replan_time(rotor: int, repeats: int) -> dict[str, float]:
    """Best-of-``repeats`` wall time of one re-plan (s) from the switch state, per engine."""
    sc, z, lam, command = switch_state(rotor)
    out = {}
    for engine in ("numpy", "compiled"):
        mpc = RecoveryMPC(sc.vehicle, sc.rotors, sc.path, sc.speed, rotor, sc.recovery, engine=engine)
        mpc.start(z, lam, command)
        mpc.replan(z)  # compiles on the first call
        best = np.inf
        for _ in range(repeats):
            start = time.perf_counter()
            mpc.replan(z)
            best = min(best, time.perf_counter() - start)
        out[engine] = best
    return out


def replan_times_along(rotor: int) -> np.ndarray:
    """Wall time (s) of each compiled re-plan of one recovery from the switch state, each from the previous
    plan's predicted next node (the recovery's 117 re-plans, as the follower meets them without noise)."""
    sc, z, lam, command = switch_state(rotor)
    mpc = RecoveryMPC(sc.vehicle, sc.rotors, sc.path, sc.speed, rotor, sc.recovery, engine="compiled")
    mpc.warm_up()
    mpc.start(z, lam, command)
    times = []
    for _ in range(int(round(sc.recovery.duration / sc.recovery.interval))):
        start = time.perf_counter()
        mpc.replan(z)
        times.append(time.perf_counter() - start)
        z = mpc.nodes[0].copy()
    return np.array(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rotors", default="1,2,3,4")
    ap.add_argument("--announce", default="injected,diagnosed", help="diagnoser.announce modes to fly")
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args()
    header("recovery controller: realistic.yaml, the failure at 10 s, with and without the recovery phase")
    shipped = Scenario.from_file(CONFIG).recovery
    print(f"# as shipped: duration {shipped.duration:g} s, horizon {shipped.horizon:g} s, interval "
          f"{shipped.interval * 1e3:g} ms, weights distance {shipped.distance_weight:g}, velocity "
          f"{shipped.velocity_weight:g}, rates {shipped.rate_weight:g}")
    print(f"{'case':32} {'controller':14} {'end':10} {'excursion':>9} {'> 5 mm until':>12} {'final':>9} "
          f"{'speed':>8}  commands")
    for announce in args.announce.split(","):
        for rotor in (int(r) for r in args.rotors.split(",")):
            case = f"M{rotor}, {announce}"
            for label, extra in (("alone", {"controller.recovery_duration": 0.0}), ("+ recovery", {})):
                m, settle = fly({"fault.rotor": rotor, "diagnoser.announce": announce, **extra})
                excursion = m["true_transversal_error_max_after_fault_m"]
                within = min(m["rotor_thrust_min_N"]) >= 0.0 and max(m["rotor_thrust_max_N"]) <= 30.0
                print(f"{case:32} {label:14} {m['exit_status']:10} {excursion:8.3f}m {settle:11.2f}s "
                      f"{m['true_transversal_error_final_m']:8.1e}m {m['speed_mean_last_third_mps']:8.5f}  "
                      f"{'[0, 30] N' if within else 'OUTSIDE [0, 30] N'}", flush=True)
                if label == "+ recovery":
                    figure(f"excursion, {case}, with the recovery phase", excursion, "m", target="≤ 0.3 m",
                           met=excursion <= 0.3, reproduce=command("bench_recovery_mpc.py", "--rotors", str(rotor),
                                                                   "--announce", announce))
    t = replan_time(2, args.repeats)
    print(f"\none re-plan (M2, from the switch state), best of {args.repeats}: numpy engine "
          f"{t['numpy'] * 1e3:.1f} ms, compiled engine {t['compiled'] * 1e3:.1f} ms "
          f"(the interval is {shipped.interval * 1e3:g} ms)")
    figure("re-plan time, compiled engine", t["compiled"] * 1e3, "ms", target=f"≤ {shipped.interval * 1e3:g} ms "
           "(real time)", met=t["compiled"] <= shipped.interval, reproduce=command("bench_recovery_mpc.py"))
    period = Scenario.from_file(CONFIG).control_period
    for rotor in (2, 3):
        along = replan_times_along(rotor) * 1e3
        print(f"M{rotor}, the {along.size} compiled re-plans of one recovery: median {np.median(along):.2f} ms, "
              f"p90 {np.quantile(along, 0.9):.2f} ms, max {along.max():.2f} ms; "
              f"{np.mean(along > period * 1e3):.0%} longer than the {period * 1e3:g} ms control period")


if __name__ == "__main__":
    main()
