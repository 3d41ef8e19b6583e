"""Figure 3: batched Monte Carlo, 256 vehicles through the headless runner in one call.

``ftquad_sweep config/midflight_fault.yaml --vehicles 256 --vary initial.position=±0.5
--vary fault.time=5:15 --duration 60`` (the user feature; one ``headless.simulate`` call, the
compiled engine running the vehicles on one thread per core). Figure: simulated vehicle-seconds per
wall-second. Target ≥ 5000.

The same run also measures what one vehicle-period (2 ms: two 1 ms RK4 plant steps and one
follower step) costs inside the kernels, which bounds the throughput: with C µs per vehicle-period
and P cores the best possible figure is P · 1e6 / (500 · C).

    .venv/bin/python bench/bench_sweep.py
"""

from __future__ import annotations

import os
import time

import numpy as np
from _common import command, figure, header
from ftquad_control.compiled import layout as L
from ftquad_control.compiled.closed_loop import loop_data
from ftquad_control.compiled.follower_kernel import follower_step_one
from ftquad_control.compiled.law_kernel import new_scratch
from ftquad_control.headless import simulate
from ftquad_control.scenario import CONFIG_DIR, Scenario
from ftquad_control.tools.sweep_cli import format_report, parse_variation, run_sweep
from ftquad_sim.compiled_plant import new_plant_scratch, plant_step

TARGET = 5000.0
PARAMS = CONFIG_DIR / "midflight_fault.yaml"
VARY = ["initial.position=±0.5", "fault.time=5:15"]


def _kernels():
    import numba

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def follower_only(fd, states, thrust0, mode):
        W = new_scratch(fd.law)
        rec, status, cmd = np.zeros(L.RECORD_SIZE), np.zeros(2, dtype=np.int64), np.zeros(L.COMMAND_SIZE)
        fstate = np.zeros(4)
        fstate[L.F_THRUST], fstate[L.F_MODE], fstate[L.F_LAM] = thrust0, mode, np.nan
        for k in range(states.shape[0]):
            follower_step_one(fd, states[k], fstate, rec, status, cmd, W)
        return cmd[0]

    @numba.njit(cache=True, nogil=True, error_model="numpy")
    def plant_only(pc, n, dt):
        x, f, h = np.zeros(12), np.full(4, 11.0), np.ones(4)
        c, sat, ws = np.full(4, 11.0), np.zeros(4, dtype=np.int64), new_plant_scratch()
        for _ in range(n):
            plant_step(pc, x, f, h, c, dt, sat, ws)
        return x[8]

    return follower_only, plant_only


def cost_breakdown(scenario: Scenario) -> dict[str, float]:
    """µs per vehicle-period: the follower (both laws, on states of a real run), two plant steps."""
    follower_only, plant_only = _kernels()
    run = simulate(scenario, duration=20.0, fault_time=10.0)
    states = np.ascontiguousarray(run.state[:, 0, :])
    ld = loop_data(scenario, 10)
    out = {}
    for mode, label in ((0, "follower, nominal law"), (2, "follower, three-rotor law")):
        follower_only(ld.follower, states[:10], scenario.initial_thrust, mode)
        best = min(_timed(lambda mode=mode: follower_only(ld.follower, states, scenario.initial_thrust, mode))
                   for _ in range(3))
        out[label] = best / len(states) * 1e6
    plant_only(ld.plant, 10, scenario.plant_step)
    n = 2 * len(states)
    out["plant, 2 RK4 steps"] = min(_timed(lambda: plant_only(ld.plant, n, scenario.plant_step)) for _ in range(3)) \
        / len(states) * 1e6
    return out


def _timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def main() -> None:
    header("Figure 3: batched Monte Carlo, 256 vehicles, one headless call")
    cores = len(os.sched_getaffinity(0))
    scenario = Scenario.from_file(PARAMS)
    simulate(scenario, size=2, duration=0.01)  # load the kernels
    variations = [parse_variation(v) for v in VARY]
    report = run_sweep(str(PARAMS), 256, variations, seed=0, duration=60.0)
    print(format_report(report))
    rate = report["vehicle_seconds_per_second"]
    figure("batched Monte Carlo throughput (256 vehicles × 60 s, midflight_fault.yaml)", rate,
           "simulated vehicle-s per wall-s", f"≥ {TARGET:g}", rate >= TARGET,
           f"ftquad_sweep {PARAMS.relative_to(CONFIG_DIR.parent)} --vehicles 256 --vary {VARY[0]} --vary {VARY[1]} "
           f"--duration 60 --seed 0   (or {command('bench_sweep.py')})")
    small = run_sweep(str(PARAMS), 4, variations, seed=0, duration=2.0, engine="numpy")
    print(f"  numpy engine, same sweep on 4 vehicles × 2 s: {small['vehicle_seconds_per_second']:.1f} vehicle-s per s "
          f"(compiled / numpy = {rate / small['vehicle_seconds_per_second']:.0f})")
    costs = cost_breakdown(scenario)
    print("\n  Profile: cost of one vehicle-period inside the kernels (µs, one core, best of 3):")
    for label, us in costs.items():
        print(f"    {label:28s} {us:6.2f}")
    per_period = max(costs["follower, nominal law"], costs["follower, three-rotor law"]) + costs["plant, 2 RK4 steps"]
    bound = cores * 1e6 / (500 * per_period)
    plant_bound = cores * 1e6 / (500 * costs["plant, 2 RK4 steps"])
    print(f"    => ≈ {per_period:.2f} µs per vehicle-period: at most {bound:.0f} vehicle-s per s on {cores} cores "
          f"(the plant alone: {plant_bound:.0f})")
    figure("throughput bound from the kernel costs", bound, "vehicle-s per s",
           note=f"{cores} cores × 1e6 / (500 periods/s × {per_period:.2f} µs); the recorded histories and the "
           f"per-vehicle bookkeeping come on top", reproduce=command("bench_sweep.py"))


if __name__ == "__main__":
    main()
