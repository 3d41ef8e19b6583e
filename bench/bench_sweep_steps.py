"""The throughput steps of figure 3, each measured against its own before in one run (interleaved).

256 vehicles of midflight_fault.yaml (initial position ±0.5 m, fault time 5..15 s, the sweep's draws
for seed 0) × ``--duration`` s (default 20), no histories (as a sweep flies), through the compiled
loop (``compiled.closed_loop.run_loop``, what ``headless.simulate`` calls). For each setting the best
of ``--repeats`` interleaved runs: wall time and the process's CPU time per vehicle-period (the CPU
figure is the one that survives a machine shared with other jobs).

    .venv/bin/python bench/bench_sweep_steps.py [--duration 20] [--repeats 3]

Steps: the chunk's work period-major (every vehicle one period, then the next period) against
vehicle-major (one vehicle through the chunk's periods, its state staying in cache), on 1 thread and
on one thread per core. (Tried and reverted: each thread's vehicles as a contiguous block instead of
every threads-th vehicle; this script measures it against the strided shares when run_loop has a
``blocks`` option.)
"""

from __future__ import annotations

import argparse
import inspect
import os
import time

import numpy as np
from _common import command, figure, header
from ftquad_control.compiled.closed_loop import run_loop
from ftquad_control.headless import simulate
from ftquad_control.scenario import CONFIG_DIR, Scenario
from ftquad_control.tools.sweep import draw
from ftquad_control.tools.sweep_cli import parse_variation

PARAMS = CONFIG_DIR / "midflight_fault.yaml"
VARY = ["initial.position=±0.5", "fault.time=5:15"]


def _inputs(scenario: Scenario, size: int):
    d = draw(scenario, [parse_variation(v) for v in VARY], size, seed=0)
    f = d.fault
    n = np.ones(size)
    rotor = np.asarray(f.get("fault_rotor", n * scenario.fault.rotor), dtype=np.int64)
    return (np.ascontiguousarray(d.initial_states), rotor, np.asarray(f.get("fault_time", n * scenario.fault.time)),
            np.asarray(f.get("fault_health", n * scenario.fault.health)),
            np.asarray(f.get("detection_delay", n * scenario.fault.detection_delay)))


def run(scenario, inputs, steps, threads, **options) -> tuple[float, float]:
    """(wall s, CPU s) of one run_loop call without histories."""
    wall, cpu = time.perf_counter(), time.process_time()
    run_loop(scenario, *inputs, steps, threads=threads, keep_history=False, **options)
    return time.perf_counter() - wall, time.process_time() - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--vehicles", type=int, default=256)
    args = parser.parse_args()
    header(f"Figure 3 steps: {args.vehicles} vehicles × {args.duration:g} s, no histories, compiled loop")
    scenario = Scenario.from_file(PARAMS)
    simulate(scenario, size=2, duration=0.01, keep_history=False)  # load the kernels
    inputs = _inputs(scenario, args.vehicles)
    steps = int(round(args.duration / scenario.control_period))
    periods = args.vehicles * (steps + 1)
    cores = len(os.sched_getaffinity(0))
    params = inspect.signature(run_loop).parameters
    has_order, has_blocks = "vehicle_major" in params, "blocks" in params
    # The session-5 steps, each against the setting before it: period-major with strided thread shares
    # (the loop before), vehicle-major chunks, then contiguous blocks of vehicles per thread.
    settings = {}
    for threads in (1, cores):
        if not has_order:
            settings[f"{threads} thread(s), default"] = dict(threads=threads)
            continue
        strided = dict(blocks=False) if has_blocks else {}
        settings[f"{threads} thread(s), period-major, strided"] = dict(threads=threads, vehicle_major=False, **strided)
        settings[f"{threads} thread(s), vehicle-major, strided"] = dict(threads=threads, vehicle_major=True, **strided)
        if has_blocks and threads > 1:
            settings[f"{threads} thread(s), vehicle-major, blocks"] = dict(threads=threads, vehicle_major=True,
                                                                          blocks=True)
    best = {name: (np.inf, np.inf) for name in settings}
    for _ in range(args.repeats):
        for name, options in settings.items():
            wall, cpu = run(scenario, inputs, steps, **options)
            best[name] = (min(best[name][0], wall), min(best[name][1], cpu))
    print(f"  load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    for name, (wall, cpu) in best.items():
        print(f"  {name:40s} wall {wall:6.2f} s = {args.vehicles * args.duration / wall:5.0f} vehicle-s per s; "
              f"CPU {cpu * 1e6 / periods:5.2f} µs per vehicle-period")
    names = list(best)
    for before, after in zip(names, names[1:], strict=False):
        if before.split(",")[0] != after.split(",")[0]:
            continue
        b, a = best[before], best[after]
        figure(f"{after.split(', ', 1)[1]} against {before.split(', ', 1)[1]} ({before.split(',')[0]})",
               b[0] / a[0], "× (wall)", note=f"wall {b[0]:.2f} → {a[0]:.2f} s, CPU per vehicle-period "
               f"{b[1] * 1e6 / periods:.2f} → {a[1] * 1e6 / periods:.2f} µs ({b[1] / a[1]:.2f}×)",
               reproduce=command("bench_sweep_steps.py"))
    if has_order:
        first, last = f"{cores} thread(s), period-major, strided", names[-1]
        b, a = best[first], best[last]
        figure(f"all steps, {cores} thread(s): {last.split(', ', 1)[1]} against {first.split(', ', 1)[1]}",
               b[0] / a[0], "× (wall)", note=f"{args.vehicles * args.duration / b[0]:.0f} → "
               f"{args.vehicles * args.duration / a[0]:.0f} vehicle-s per s", reproduce=command("bench_sweep_steps.py"))


if __name__ == "__main__":
    main()
