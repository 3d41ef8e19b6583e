"""Figure 5: recorder overhead: the ROS pipeline's real-time factor with and without the MCAP recorder.

``ftquad_run config/paper.yaml --record DIR`` against ``ftquad_run config/paper.yaml``, lockstep,
in-process and as processes, interleaved in one run (median of the repeats). Target: ≤ 10 % slower.
For the bound, the same run measures the ping-pong of figure 4 with and without a null recorder
(raw subscriptions to every topic that drop the bytes): what recording costs the messaging alone.

    .venv/bin/python bench/bench_recorder.py [--duration 4] [--repeats 2]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

from _common import command, figure, header, ros_environment
from _ros_profile import profile_in_process, run_pipeline
from bench_ros import pingpong_in_process, pingpong_processes

TARGET = 0.10


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--duration", type=float, default=4.0)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--no-profile", action="store_true")
    args = parser.parse_args()
    ros_environment()
    import rclpy

    header("Figure 5: recorder overhead (ROS pipeline with and without the MCAP recorder)")
    rclpy.init(args=[])
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for mode, in_process in (("in-process", True), ("separate processes", False)):
                slowdowns, plain, recorded = [], [], []
                for i in range(args.repeats):
                    a = run_pipeline(args.duration, in_process)
                    b = run_pipeline(args.duration, in_process, str(Path(tmp) / f"{mode.split()[0]}_{i}"))
                    plain.append(a)
                    recorded.append(b)
                    slowdowns.append(1.0 - b / a)
                    print(f"  {mode}: without recorder {a:.3f}×, with recorder {b:.3f}× → {100 * (1 - b / a):+.1f} %")
                ping = pingpong_in_process if in_process else pingpong_processes
                ticks = int(round(args.duration / 0.002))
                bare, null = ping(ticks, None), ping(ticks, None, recorder=True)
                print(f"  {mode}: ping-pong without a recorder {bare:.3f}×, with a null recorder {null:.3f}× "
                      f"→ {100 * (1 - null / bare):+.1f} % (the messaging's share)")
                slowdown = statistics.median(slowdowns)
                figure(f"recorder slowdown, {mode}", 100 * slowdown, "% slower", f"≤ {100 * TARGET:.0f} %",
                       slowdown <= TARGET, command("bench_recorder.py", f"--duration {args.duration:g}"),
                       note=f"real-time factor {statistics.median(plain):.3f}× without, "
                            f"{statistics.median(recorded):.3f}× with (medians of {args.repeats}, interleaved); "
                            f"a null recorder costs the bare ping-pong {100 * (1 - null / bare):.0f} %")
            if not args.no_profile:
                profile_in_process(min(args.duration, 2.0), record=str(Path(tmp) / "profiled"), focus="bag_recorder")
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
