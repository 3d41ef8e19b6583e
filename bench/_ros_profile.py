"""Profile one in-process ROS pipeline run: where the wall time goes (bench_ros, bench_recorder)."""

from __future__ import annotations

import contextlib
import cProfile
import io
import pstats
import time
from pathlib import Path

from _common import ROOT

PERIOD = 0.002


#: The runner's node processes with the fault manager and the path follower in one (``ftquad_nodes``).
COMPOSED_MODULES = (
    ("plant_simulator", "ftquad_sim.nodes.plant_simulator_node"),
    ("ftquad_nodes", "ftquad_control.nodes.composed"),
)


@contextlib.contextmanager
def node_processes(composed: bool):
    """``ftquad_run``'s node processes: three (as shipped), or two with ``composed`` (the plant, and
    ``ftquad_nodes``: the fault manager and the path follower in one process)."""
    from ftquad_control.tools import scenario_runner

    saved = scenario_runner.NODE_MODULES
    if composed:
        scenario_runner.NODE_MODULES = COMPOSED_MODULES
    try:
        yield
    finally:
        scenario_runner.NODE_MODULES = saved


def run_pipeline(duration: float, in_process: bool, record: str | None = None, executor: str | None = None,
                 attempts: int = 2, composed: bool = False) -> float:
    """Real-time factor of ``ftquad_run config/paper.yaml``; a failed run is retried once (and said so).
    ``composed``: two processes (plant; fault manager + follower) instead of three."""
    from ftquad_control.tools.scenario_runner import run_scenario

    for attempt in range(attempts):
        with node_processes(composed):
            run = run_scenario(str(ROOT / "config" / "paper.yaml"), {"sim.duration": duration},
                               in_process=in_process, record=record, executor_kind=executor)
        if run.ok:
            return run.metrics["real_time_factor"]
        print(f"  (run failed, attempt {attempt + 1}: {'; '.join(run.problems)[:300]})")
    raise RuntimeError("the pipeline run failed twice")


def profile_in_process(duration: float, executor: str | None = None, record: str | None = None,
                       focus: str | None = None) -> None:
    """Print own time by area, the executor's ftquad callbacks (cumulative) and the top ftquad functions.

    ``focus``: a path fragment (e.g. "bag_recorder") whose callbacks are summed separately.
    """
    from ftquad_control.tools.scenario_runner import run_scenario

    prof = cProfile.Profile()
    start = time.perf_counter()
    prof.enable()
    run_scenario(str(ROOT / "config" / "paper.yaml"), {"sim.duration": duration}, in_process=True,
                 executor_kind=executor, record=record)
    prof.disable()
    wall = time.perf_counter() - start
    stats = pstats.Stats(prof, stream=io.StringIO())
    by_area: dict[str, float] = {}
    ours: list[tuple[float, str]] = []
    callbacks: list[tuple[float, str]] = []
    for (filename, line, name), (_, _, tottime, cumtime, callers) in stats.stats.items():
        mine = str(ROOT) in filename and "/.venv/" not in filename
        if "/rclpy/" in filename or "rpyutils" in filename or "rosidl" in filename:
            area = "rclpy (Python side)"
        elif mine:
            area = "ftquad code"
            ours.append((tottime, f"{Path(filename).relative_to(ROOT)}:{line} {name}"))
            if any("/rclpy/" in c[0] for c in callers):  # called by the executor: a callback
                callbacks.append((cumtime, f"{Path(filename).relative_to(ROOT)}:{line} {name}"))
        elif filename.startswith("~") or filename.startswith("<"):
            area = "C calls (rclpy take/publish/wait, numpy, builtins)"
        else:
            area = "other Python (numpy, mcap, std lib)"
        by_area[area] = by_area.get(area, 0.0) + tottime
    ticks = duration / PERIOD
    what = " with the recorder" if record else ""
    print(f"\n  Profile of one in-process run{what} ({duration:g} s of sim time, {ticks:.0f} ticks, "
          f"{wall:.1f} s wall under cProfile, which inflates Python-heavy code):")
    total = sum(by_area.values())
    print("    own time by area:")
    for area, t in sorted(by_area.items(), key=lambda kv: -kv[1]):
        print(f"      {area:52s} {t / ticks * 1e6:7.0f} µs per tick ({100 * t / total:4.1f} %)")
    print("    ftquad callbacks run by the executor (cumulative, with their publish calls), µs per tick:")
    for t, where in sorted(callbacks, reverse=True)[:10]:
        print(f"      {t / ticks * 1e6:7.0f}  ({100 * t / wall:4.1f} % of wall)  {where}")
    if focus:
        t = sum(c for c, where in callbacks if focus in where)
        print(f"    => callbacks of {focus}: {t / ticks * 1e6:.0f} µs per tick, {100 * t / wall:.1f} % of the wall "
              "time")
    print("    ftquad functions by own time, µs per tick:")
    for t, where in sorted(ours, reverse=True)[:10]:
        print(f"      {t / ticks * 1e6:7.0f}  {where}")
