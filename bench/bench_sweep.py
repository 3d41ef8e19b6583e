"""Figure 3: batched Monte Carlo, 256 vehicles through the headless runner, streamed metrics; Dask scaling.

``ftquad_sweep config/midflight_fault.yaml --vehicles 256 --vary initial.position=±0.5
--vary fault.time=5:15 --duration 60`` (the user feature; one ``headless.simulate`` call, the
compiled engine running the vehicles on one thread per core). Figure: simulated vehicle-seconds per
wall-second. Target ≥ 5000 (chunks of 256: one simulate call here).

The sweep streams every vehicle's metrics (no per-period history); the gain of dropping the histories
is measured on one simulate call. On a Dask LocalCluster (127.0.0.1): the throughput with 1 and 2
single-threaded workers and the cost of one chunk beyond its simulation, from which the wall time of
10⁶ vehicles on 100 workers and the chunk size keeping the overhead under 5 % are estimated.

The same run also measures what one vehicle-period (2 ms: two 1 ms RK4 plant steps and one
follower step) costs inside the kernels, and the whole loop's CPU time per vehicle-period on one
thread (the residual diagnoser, metrics and bookkeeping included), which bounds the throughput: with
C µs per vehicle-period and P cores the best possible figure is P · 1e6 / (500 · C). The session-5
steps (vehicle-major chunks, thread blocks) are measured against their befores by
``bench/bench_sweep_steps.py``.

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
    # The whole loop as the sweep flies it (diagnoser, metrics and bookkeeping included), on one thread:
    # CPU time, which another job on the same cores does not inflate as much as the wall time.
    periods = 64 * (int(round(20.0 / scenario.control_period)) + 1)
    cpu = []
    for _ in range(2):
        begin = time.process_time()
        simulate(scenario, size=64, duration=20.0, fault_time=10.0, keep_history=False, threads=1)
        cpu.append(time.process_time() - begin)
    out["whole loop, one thread (CPU)"] = min(cpu) / periods * 1e6
    return out


def _timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def _history_gain(scenario: Scenario, fault_rotor=None, fault_time: float = 10.0) -> tuple[float, float]:
    """Throughput (scheduled vehicle-s per s) of 256 vehicles × 20 s (fault at ``fault_time`` s) with and without
    per-period histories, the best of 2 interleaved runs each."""
    best = {True: 0.0, False: 0.0}
    for _ in range(2):
        for keep in (True, False):
            begin = time.perf_counter()
            simulate(scenario, size=256, duration=20.0, fault_time=fault_time, fault_rotor=fault_rotor,
                     keep_history=keep)
            best[keep] = max(best[keep], 256 * 20.0 / (time.perf_counter() - begin))
    return best[True], best[False]


def _dask_figures(variations) -> dict[str, float]:
    """On a LocalCluster (127.0.0.1): throughput with 1 and 2 single-threaded workers, and the cost of one
    chunk beyond its simulation (scheduling, transfer, the worker's bookkeeping), s."""
    from distributed import Client, LocalCluster

    out: dict[str, float] = {}
    for workers in (1, 2):
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address=None, silence_logs=40) as cluster, Client(cluster):
            address = cluster.scheduler_address
            run_sweep(str(PARAMS), 2 * workers, variations, seed=1, duration=0.1, chunk=1, dask=address)  # warm up
            report = run_sweep(str(PARAMS), 64, variations, seed=0, duration=20.0, chunk=8, dask=address)
            out[f"rate_{workers}"] = report["vehicle_seconds_per_second"]
            if workers == 1:
                tiny = run_sweep(str(PARAMS), 200, variations, seed=0, duration=0.002, chunk=1, dask=address)
                out["chunk_overhead_s"] = (tiny["wall_time_s"] - tiny["simulate_wall_time_s"]) / tiny["chunks"]
                out["chunk_simulate_s"] = tiny["simulate_wall_time_s"] / tiny["chunks"]
                # one worker: vehicle-s per worker-second of a 60 s vehicle
                out["worker_s_per_vehicle_60s"] = 60.0 / report["vehicle_seconds_per_second"]
    local = run_sweep(str(PARAMS), 200, variations, seed=0, duration=0.002, chunk=1)
    out["local_chunk_overhead_s"] = (local["wall_time_s"] - local["simulate_wall_time_s"]) / local["chunks"]
    return out


def main() -> None:
    header("Figure 3: batched Monte Carlo, 256 vehicles × 60 s, streamed metrics (no histories)")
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
    with_history, without = _history_gain(scenario)
    print(f"  step: per-period histories dropped (256 × 20 s, one simulate call): {with_history:.0f} → {without:.0f} "
          f"vehicle-s per s ({without / with_history:.2f}×)")
    seed_law = {"controller.coning_bias": 0.0, "controller.lag_compensation": False, "controller.allocation": "clip",
                "controller.recovery_duration": 0.0}
    failing = Scenario.from_file(CONFIG_DIR / "realistic.yaml", seed_law)
    kept, bare = _history_gain(failing, fault_rotor=np.tile([0, 2, 4, 2], 64), fault_time=5.0)
    print(f"  step: the same on realistic.yaml with the seed's law, M2/M4 failing at 5 s in 3 of 4 vehicles (they "
          f"diverge at ~10 s, the others fly 20 s; without histories the vehicles that ended are skipped): "
          f"{kept:.0f} → {bare:.0f} vehicle-s per s "
          f"({bare / kept:.2f}×, scheduled vehicle-s)")
    small = run_sweep(str(PARAMS), 4, variations, seed=0, duration=2.0, engine="numpy")
    print(f"  numpy engine, same sweep on 4 vehicles × 2 s: {small['vehicle_seconds_per_second']:.1f} vehicle-s per s "
          f"(compiled / numpy = {rate / small['vehicle_seconds_per_second']:.0f})")
    costs = cost_breakdown(scenario)
    print("\n  Profile: cost of one vehicle-period inside the kernels (µs, one core, best of 3):")
    for label, us in costs.items():
        print(f"    {label:28s} {us:6.2f}")
    kernels = max(costs["follower, nominal law"], costs["follower, three-rotor law"]) + costs["plant, 2 RK4 steps"]
    per_period = costs["whole loop, one thread (CPU)"]
    bound = cores * 1e6 / (500 * per_period)
    plant_bound = cores * 1e6 / (500 * costs["plant, 2 RK4 steps"])
    print(f"    => follower + plant {kernels:.2f} µs, the whole loop {per_period:.2f} µs per vehicle-period (the "
          f"rest: the residual diagnoser, metrics, bookkeeping): at most {bound:.0f} vehicle-s per s on {cores} "
          f"idle cores (the plant alone: {plant_bound:.0f})")
    figure("throughput bound from the kernel costs", bound, "vehicle-s per s",
           note=f"{cores} cores × 1e6 / (500 periods/s × {per_period:.2f} µs); measured {100 * rate / bound:.0f} % "
           f"of it; 5000 needs ≤ {cores * 1e6 / (500 * TARGET):.2f} µs per vehicle-period",
           reproduce=command("bench_sweep.py"))

    print("\n# Dask LocalCluster on 127.0.0.1 (single-threaded workers), 64 vehicles × 20 s, chunks of 8")
    try:
        d = _dask_figures(variations)
    except ImportError:
        print("  distributed is not installed: pip install -r requirements.txt")
        return
    figure("Dask scaling, 2 workers / 1 worker", d["rate_2"] / d["rate_1"], "×",
           note=f"1 worker {d['rate_1']:.0f}, 2 workers {d['rate_2']:.0f} vehicle-s per s (2 cores, one shared "
           f"with the scheduler and this process)", reproduce=command("bench_sweep.py"))
    figure("Dask overhead per chunk (scheduling, transfer, bookkeeping; 200 one-vehicle chunks)",
           d["chunk_overhead_s"] * 1e3, "ms",
           note=f"in-process, without Dask: {d['local_chunk_overhead_s'] * 1e3:.2f} ms; simulating one vehicle-period "
           f"in a chunk: {d['chunk_simulate_s'] * 1e3:.2f} ms", reproduce=command("bench_sweep.py"))
    per_vehicle = d["worker_s_per_vehicle_60s"]
    overhead = d["chunk_overhead_s"] + d["chunk_simulate_s"]
    chunk_5 = 20.0 * overhead / per_vehicle  # overhead ≤ 5 % of a chunk's work
    workers, vehicles = 100, 1e6
    wall = vehicles * per_vehicle / workers
    chunk = max(64, int(np.ceil(chunk_5)))
    tasks = vehicles / chunk
    print(f"  estimate: 10^6 vehicles × 60 s on {workers} such workers: {vehicles:.0e} × {per_vehicle:.3f} worker-s "
          f"/ {workers} = {wall / 3600:.2f} h of compute; chunks of ≥ {chunk_5:.1f} vehicles keep the per-chunk "
          f"overhead under 5 %; with chunks of {chunk}: {100 * overhead / (chunk * per_vehicle):.2f} % overhead, "
          f"{tasks:.0f} tasks, {tasks / wall:.2f} tasks/s at the scheduler")


if __name__ == "__main__":
    main()
