"""Figure 4: the ROS pipeline in lockstep against the messaging limit, in-process and as processes.

The pipeline: ``ftquad_run config/paper.yaml`` (plant simulator, fault manager and path follower,
lockstep, 2 ms ticks), its real-time factor as the runner reports it. The limit (issue 13): the
cheapest lockstep exchange rclpy can do here, one Odometry out and one JointState back per tick
between two processes (bench/_pingpong.py MinPlant / MinFollower), as raw CDR bytes both ways (the
nodes' wire; typed messages run at about 0.55 of its rate, and were the limit until session 14,
which made the figure look better than it was), as a real-time factor (ticks per second × 2 ms).
Also printed: a ping-pong of the pipeline's own messages between the same
nodes with the same per-tick dependencies and no computation (what the protocol costs). All are
measured in this run, interleaved, in each mode; the figure is pipeline / minimal. Target ≥ 70 %.
As processes it also runs the pipeline with two (the plant; ``ftquad_nodes``: the fault manager and
the follower in one process), interleaved with the others.

A profile of one in-process pipeline run then splits the wall time between rclpy/middleware and
ftquad's own code (node callbacks, message conversions, the plant and the follower).

    .venv/bin/python bench/bench_ros.py [--duration 4] [--repeats 2] [--executor single|events]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import command, figure, header, ros_environment
from _ros_profile import profile_in_process, run_pipeline

TARGET = 0.70
PERIOD = 0.002


def pingpong_in_process(ticks: int, executor: str | None, recorder: bool = False) -> float:
    from _pingpong import run_in_process

    return run_in_process(ticks, executor, recorder) * PERIOD


def pingpong_processes(ticks: int, executor: str | None, recorder: bool = False, script: str | None = None,
                       extra: tuple[str, ...] = (), collector=None) -> float:
    """Plant, fault manager and follower as processes; the collector spins here (as the runner's),
    and with ``recorder`` the null recorder too, handing the collector its streams (as
    ``ftquad_run --record`` does). ``script`` (default bench/_pingpong.py) runs a role given
    ``--role R``, ``extra`` and, for the plant, ``--ticks N --out FILE``; ``collector``: the node
    spun here (default PingCollector)."""
    from _pingpong import TODAY, NullRecorder, PingCollector
    from ftquad_msgs_py.node_main import spin_slice

    from ftquad_msgs_py import make_executor

    script = script or str(Path(__file__).with_name("_pingpong.py"))
    extra = [*extra, *(["--executor", executor] if executor else [])]
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "plant.json")
        peers = [subprocess.Popen([sys.executable, script, "--role", role, *extra]) for role in ("fault", "follower")]
        plant = subprocess.Popen([sys.executable, script, "--role", "plant", "--ticks", str(ticks), "--out", out,
                                  *extra])
        ex = make_executor(executor)
        if collector is None:
            collector = PingCollector(TODAY | {"no_collector"}) if recorder else PingCollector()
        here = [collector] + ([NullRecorder(lean=False)] if recorder else [])
        for node in here:
            ex.add_node(node)
        try:
            while plant.poll() is None:
                spin_slice(ex, 0.05)  # as the runner spins its collector
        finally:
            for p in peers:
                p.send_signal(2)
            for p in peers:
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
            for node in here:
                ex.remove_node(node)
                node.destroy_node()
            ex.shutdown()
        if plant.returncode != 0:
            raise RuntimeError("ping-pong plant process failed")
        with open(out) as fh:
            return json.load(fh)["ticks_per_s"] * PERIOD


def pingpong_minimal(ticks: int, executor: str | None, typed: bool = False) -> float:
    """The cheapest lockstep exchange rclpy can do here: one state (Odometry) out, one command
    (JointState) back per tick, between two processes (bench/_pingpong.py MinPlant, MinFollower),
    as raw CDR bytes; ``typed``: as typed messages (the limit every session before 14 used)."""
    script = str(Path(__file__).with_name("_pingpong.py"))
    extra = (["--executor", executor] if executor else []) + (["--typed"] if typed else [])
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "plant.json")
        follower = subprocess.Popen([sys.executable, script, "--role", "min-follower", *extra])
        try:
            plant = subprocess.run([sys.executable, script, "--role", "min-plant", "--ticks", str(ticks), "--out", out,
                                    *extra], timeout=300)
        finally:
            follower.send_signal(2)
            try:
                follower.wait(10)
            except subprocess.TimeoutExpired:
                follower.kill()
        if plant.returncode != 0:
            raise RuntimeError("minimal ping-pong plant process failed")
        with open(out) as fh:
            return json.load(fh)["ticks_per_s"] * PERIOD


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--duration", type=float, default=4.0, help="sim time of each pipeline run, s")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--executor", default=None, help="rclpy executor: single (default) or events")
    parser.add_argument("--no-profile", action="store_true")
    args = parser.parse_args()
    ros_environment()
    import rclpy

    header("Figure 4: ROS pipeline (lockstep) vs the rclpy messaging limit")
    ticks = int(round(args.duration / PERIOD))
    rclpy.init(args=[])
    try:
        for mode, in_process in (("in-process", True), ("separate processes", False)):
            ratios, flow_ratios, limits, flows, rtfs, composed, typed = [], [], [], [], [], [], []
            for _ in range(args.repeats):
                limit = pingpong_minimal(ticks, args.executor)
                typed.append(pingpong_minimal(ticks, args.executor, typed=True))
                flow = (pingpong_in_process if in_process else pingpong_processes)(ticks, args.executor)
                rtf = run_pipeline(args.duration, in_process, executor=args.executor)
                limits.append(limit)
                flows.append(flow)
                rtfs.append(rtf)
                ratios.append(rtf / limit)
                flow_ratios.append(rtf / flow)
                print(f"  {mode} (load {os.getloadavg()[0]:.1f}): minimal exchange {limit:.3f}× (typed messages "
                      f"{typed[-1]:.3f}×), ping-pong of the pipeline's messages {flow:.3f}×, pipeline {rtf:.3f}× real "
                      f"time → {100 * rtf / limit:.0f} % of the minimal exchange ({100 * rtf / typed[-1]:.0f} % of the "
                      f"typed one), {100 * rtf / flow:.0f} % of the same-messages ping-pong")
                if not in_process:
                    composed.append(run_pipeline(args.duration, False, executor=args.executor, composed=True))
                    print(f"  two processes (plant; fault manager + follower) (load {os.getloadavg()[0]:.1f}): "
                          f"pipeline {composed[-1]:.3f}× → {100 * composed[-1] / limit:.0f} % of the minimal exchange")
            ratio = statistics.median(ratios)
            opts = f"--duration {args.duration:g}" + (f" --executor {args.executor}" if args.executor else "")
            figure(f"ROS pipeline {mode}, fraction of the minimal lockstep exchange", 100 * ratio, "%",
                   f"≥ {100 * TARGET:.0f} %", ratio >= TARGET, command("bench_ros.py", opts),
                   note=f"pipeline {statistics.median(rtfs):.3f}× real time, minimal exchange (one Odometry out, one "
                        f"JointState back, two processes, raw CDR bytes) {statistics.median(limits):.3f}× (as typed "
                        f"messages, the limit before session 14: {statistics.median(typed):.3f}×, the pipeline "
                        f"{100 * statistics.median(r / t for r, t in zip(rtfs, typed, strict=True)):.0f} % of it); "
                        f"ping-pong of the "
                        f"pipeline's own messages {statistics.median(flows):.3f}× "
                        f"({100 * statistics.median(flow_ratios):.0f} % of it); medians of {args.repeats}, "
                        f"interleaved, load average {os.getloadavg()[0]:.1f}")
            if composed:
                ratio2 = statistics.median(c / lim for c, lim in zip(composed, limits, strict=True))
                figure("ROS pipeline, two processes (plant; ftquad_nodes), fraction of the minimal lockstep exchange",
                       100 * ratio2, "%", f"≥ {100 * TARGET:.0f} %", ratio2 >= TARGET, command("bench_ros.py", opts),
                       note=f"pipeline {statistics.median(composed):.3f}× real time (three processes "
                            f"{statistics.median(rtfs):.3f}× in the same run); medians of {args.repeats}")
        if not args.no_profile:
            profile_in_process(min(args.duration, 2.0), args.executor)
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
