"""Figure 7: paced real time, three node processes + recorder + runner (issue 13, goal 1).

``ftquad_run CONFIG --set sim.lockstep=false --set sim.duration=D [--record DIR]`` for
``config/paper.yaml`` and ``config/midflight_fault.yaml``: the plant's real-time factor, its late
commands (steps taken without their tick's command: the newest one held), its largest lag behind
the wall clock, and the path error against the same scenario headless (= lockstep, bit for bit).

With ``--trace`` (default on) the nodes record per-tick timestamps (``FTQUAD_TRACE_DIR``,
:mod:`ftquad_msgs_py.trace`, CLOCK_MONOTONIC shared by the processes) and the script prints where
a tick's round trip goes: plant odometry out → follower callback → command out → plant has it,
against the 2 ms period.

With ``--processes composed`` (or ``both``, the default: each config both ways, interleaved) the
fault manager and the path follower run as one process (``ftquad_nodes``), the plant as the other.

With ``--hogs N`` N busy-looping processes share the machine with each run (the issue's "two CPU
hogs": the run must still complete, stay on the path and count its late commands honestly); a
config whose diagnoser announces (``diagnosed_fault``) also prints its detection latency against
the headless run's.

    .venv/bin/python bench/bench_paced.py [--duration 60] [--configs paper midflight_fault] [--no-record]
        [--processes three|composed|both] [--hogs N]
"""

from __future__ import annotations

import argparse
import contextlib
import glob
import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from _common import ROOT, command, figure, header, ros_environment

LATE_TARGET = 0.001
RTF_TARGET = 0.99
ERROR_RATIO_TARGET = 2.0


def round_trip(trace_dir: str) -> list[str]:
    """Lines: percentiles of each leg of the tick's round trip, µs, from the nodes' traces."""
    from ftquad_msgs_py.trace import EVENTS

    events: dict[tuple[str, str], dict[int, int]] = {}
    for path in glob.glob(os.path.join(trace_dir, "*.npy")):
        rows = np.load(path)
        node = Path(path).stem.rsplit("_", 1)[0]
        for name, code in EVENTS.items():
            sel = rows[rows[:, 0] == code]
            if len(sel):
                stamps, first = np.unique(sel[:, 1], return_index=True)
                events[(node, name)] = dict(zip(stamps.tolist(), sel[first, 2].tolist(), strict=True))

    def get(node: str, name: str) -> dict[int, int]:
        return events.get((node, name), {})

    plant, follower = "plant_simulator", "path_follower"
    legs = [
        ("plant odometry out → follower callback", get(plant, "odom_sent"), get(follower, "odom_in")),
        ("follower callback → law step starts", get("path_follower", "odom_in"), get("path_follower", "step_start")),
        ("law step starts → command out", get("path_follower", "step_start"), get("path_follower", "cmd_sent")),
        ("command out → plant has it", get("path_follower", "cmd_sent"), get("plant_simulator", "cmd_in")),
        ("whole round trip (odometry out → command in)", get("plant_simulator", "odom_sent"),
         get("plant_simulator", "cmd_in")),
    ]
    lines = []
    for name, a, b in legs:
        d = np.array([b[k] - a[k] for k in a if k in b], dtype=float) / 1e3
        if len(d) == 0:
            lines.append(f"      {name:48s} (no samples)")
            continue
        p = np.percentile(d, [50, 90, 99])
        lines.append(f"      {name:48s} p50 {p[0]:7.0f}  p90 {p[1]:7.0f}  p99 {p[2]:7.0f} µs  ({len(d)} ticks)")
    sent = get("plant_simulator", "odom_sent")
    answered = sum(1 for k in sent if k in get("path_follower", "cmd_sent"))
    lines.append(f"      states the follower answered: {answered} of {len(sent)} "
                 f"(the others were stale when it woke: a newer state was waiting)")
    return lines


@contextlib.contextmanager
def cpu_hogs(count: int) -> Iterator[None]:
    """``count`` processes spinning a busy loop while the body runs (stopped, by PID, after)."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(count)]
    try:
        yield
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--duration", type=float, default=60.0, help="sim time of each run, s")
    parser.add_argument("--configs", nargs="+", default=["paper", "midflight_fault"])
    parser.add_argument("--no-record", action="store_true", help="leave the recorder out")
    parser.add_argument("--no-trace", action="store_true", help="no per-tick timestamps")
    parser.add_argument("--processes", choices=("three", "composed", "both"), default="both",
                        help="node processes: three, or the plant + ftquad_nodes (fault manager and follower)")
    parser.add_argument("--hogs", type=int, default=0, help="busy-looping processes running beside each run")
    args = parser.parse_args()
    if args.hogs < 0:
        parser.error(f"--hogs: must be 0 or more, got {args.hogs}")
    ros_environment()
    from _ros_profile import node_processes
    from ftquad_control.headless import simulate
    from ftquad_control.scenario import Scenario
    from ftquad_control.tools.run_report import result_metrics
    from ftquad_control.tools.scenario_runner import run_scenario

    header("Figure 7: paced real time (node processes" + ("" if args.no_record else " + recorder")
           + " + runner)")
    layouts = {"three": [False], "composed": [True], "both": [False, True]}[args.processes]
    for name, composed in [(n, c) for n in args.configs for c in layouts]:
        label = f"{name}.yaml, " + ("2 processes (plant; fault manager + follower)" if composed else "3 processes") \
            + (f", {args.hogs} CPU hogs" if args.hogs else "")
        params = str(ROOT / "config" / f"{name}.yaml")
        overrides = {"sim.lockstep": False, "sim.duration": args.duration}
        try:
            ref = result_metrics(simulate(Scenario.from_file(params, {"sim.duration": args.duration})))
        except Exception as exc:  # noqa: BLE001 - the figure stands without the comparison
            print(f"  (headless reference unavailable: {type(exc).__name__}: {str(exc)[:120]})")
            ref = {}
        with tempfile.TemporaryDirectory() as tmp:
            trace = os.path.join(tmp, "trace")
            if not args.no_trace:
                os.environ["FTQUAD_TRACE_DIR"] = trace
            try:
                with node_processes(composed), cpu_hogs(args.hogs):
                    run = run_scenario(params, overrides, record=None if args.no_record else os.path.join(tmp, "bag"))
            finally:
                os.environ.pop("FTQUAD_TRACE_DIR", None)
            load = os.getloadavg()[0]
            m = run.metrics
            if not run.ok:
                print(f"  {label}: the run failed: {'; '.join(run.problems)[:400]}")
                continue
            late = m["late_command_fraction"]
            rtf = m["real_time_factor"]
            key = "transversal_error_max_last_third_m"
            ratio = m[key] / ref[key] if ref.get(key) else float("nan")
            ref_text = f"{ref[key]:.3g} m" if ref.get(key) else "n/a"
            opts = f"--duration {args.duration:g} --configs {name}" + (" --no-record" if args.no_record else "") \
                + f" --processes {'composed' if composed else 'three'}" \
                + (f" --hogs {args.hogs}" if args.hogs else "") + (" --no-trace" if args.no_trace else "")
            detection = ""
            if m.get("ros_announce_mode") == "diagnosed" or m.get("announce_mode") == "diagnosed":
                def ms(run: dict, key: str) -> str:
                    return "none" if run.get(key) is None else f"{1e3 * run[key]:.0f} ms"

                detection = (f"; the failure detected after {ms(m, 'diagnoser_latency_s')} and the law switched "
                             f"after {ms(m, 'detection_latency_s')} (headless {ms(ref, 'diagnoser_latency_s')} / "
                             f"{ms(ref, 'detection_latency_s')}), false alarm {m.get('false_alarm')}")
            held = "met" if rtf >= RTF_TARGET else "NOT met"
            figure(f"paced {label}, late commands", 100 * late, "% of ticks", f"≤ {100 * LATE_TARGET:g} %",
                   late <= LATE_TARGET, command("bench_paced.py", opts),
                   note=f"real-time factor {rtf:.4f} (target ≥ {RTF_TARGET}: {held}), "
                        f"largest lag behind the wall clock {1e3 * m['max_lag_s']:.1f} ms, {m['late_commands']} late "
                        f"of {int(round(args.duration / 0.002))} ticks; last-third error {m[key]:.3g} m vs headless "
                        f"{ref_text} ({ratio:.2f}×, target ≤ {ERROR_RATIO_TARGET:g}×); status "
                        f"{m.get('exit_status')}{detection}; load average {load:.1f} at the end")
            if not args.no_trace:
                print("    where the round trip goes (per tick, wall time):")
                for line in round_trip(trace):
                    print(line)


if __name__ == "__main__":
    main()
