"""Figure 2: headless closed loop, config/paper.yaml, 60 s of sim time: real-time factor.

1 ms RK4 plant step, 2 ms control period (the file's values). The compiled engine runs the full
60 s (best of 3 runs, after a warm-up that loads the compiled kernels from numba's cache); the
numpy reference runs 5 s of the same scenario in the same script for the ratio. Target ≥ 30×.

    .venv/bin/python bench/bench_headless.py
"""

from __future__ import annotations

import time

from _common import command, figure, header
from ftquad_control.headless import simulate
from ftquad_control.scenario import CONFIG_DIR, Scenario

TARGET = 30.0


def main() -> None:
    header("Figure 2: headless closed loop, config/paper.yaml (1 ms plant step, 2 ms control period)")
    scenario = Scenario.from_file(CONFIG_DIR / "paper.yaml")
    start = time.perf_counter()
    simulate(scenario, duration=0.01, engine="compiled")
    print(f"  first call (loads or compiles the kernels): {time.perf_counter() - start:.2f} s")
    walls = []
    for _ in range(3):
        start = time.perf_counter()
        result = simulate(scenario, engine="compiled")
        walls.append(time.perf_counter() - start)
    sim = float(result.time[-1])
    print(f"  compiled: {sim:g} s of sim time in {', '.join(f'{w:.3f}' for w in walls)} s of wall time "
          f"({result.end[0].label}, final transversal error {result.distance[-1, 0]:.2e} m)")
    start = time.perf_counter()
    reference = simulate(scenario, engine="numpy", duration=5.0)
    numpy_wall = time.perf_counter() - start
    numpy_rtf = float(reference.time[-1]) / numpy_wall
    print(f"  numpy reference: {reference.time[-1]:g} s of sim time in {numpy_wall:.2f} s")
    rtf = sim / min(walls)
    figure("headless real-time factor, compiled engine (60 s, paper.yaml)", rtf, "×", f"≥ {TARGET:g}×", rtf >= TARGET,
           command("bench_headless.py"), note=f"numpy reference in the same run: {numpy_rtf:.2f}× "
           f"(compiled / numpy = {rtf / numpy_rtf:.0f})")


if __name__ == "__main__":
    main()
