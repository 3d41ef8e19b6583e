"""What each per-tick message costs across processes: figure 4's ping-pong with parts of the tick removed.

Figure 4 across processes is bounded by the messages of a lockstep tick, not by computation: the
pipeline runs at about the rate of a ping-pong of its own messages with no computation
(bench/_pingpong.py; bench_ros.py prints both). This script measures that ping-pong (plant, fault
manager and follower as three processes, the runner's collector here) with the parts of the tick a
topic-contract change could remove, one after the other, against the minimal exchange (one Odometry
out, one JointState back, two processes), interleaved in one run:

1. session 12's tick: odometry, /clock, ground truth and applied thrusts from the plant; the
   diagnosis and the health of the next tick from the fault manager; status, command and wrench
   from the follower; the follower and the fault manager read /clock;
2. today's tick: /clock still on every tick, but read by no node of the loop (their clocks follow
   the stamps of the odometry they are given, as the nodes' do since session 13);
3. and /clock on every 10th tick only (the nodes' clocks then step 20 ms at a time; bag log times too);
4. and the observers' streams (applied thrusts, wrench) neither published nor collected;
5. and the plant not reading the controller status (its divergence check and run end elsewhere);
6. and no ground truth, no status and nothing collected: the deterministic floor, the fewest
   messages a deterministic three-process lockstep tick needs with a diagnoser that sees every
   state and command: the odometry to the follower and the fault manager, the command to the
   plant and the fault manager, the health to the plant and the diagnosis to the follower;
7. and the diagnosis not on the tick (the follower answers the odometry alone): this drops the
   token that makes a lockstep run deterministic (the follower then cannot know that no
   announcement for this tick is on its way);
8. and the health not on the tick either: the fault manager off the tick altogether, the floor of
   any three-process protocol in which the controller and the diagnoser see every state.

    .venv/bin/python bench/bench_protocol.py [--ticks 2000] [--repeats 2]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path

import _pingpong as pp
from _common import command, header, ros_environment

from ftquad_msgs_py import make_executor

PERIOD = 0.002
#: (label, what the step removes), cumulative
STEPS = (
    ("session12", "session 12's tick: the follower and the fault manager read /clock"),
    ("clock_unread", "today's: /clock read by no node of the loop"),
    ("clock10", "/clock on every 10th tick"),
    ("no_observers", "+ no applied thrusts or wrench"),
    ("no_status_read", "+ the plant does not read the status"),
    ("floor", "+ no ground truth, status or collector (deterministic floor)"),
    ("no_diagnosis", "+ no diagnosis on the tick (not deterministic)"),
    ("no_health", "+ no health on the tick (fault manager off the tick)"),
)
assert tuple(s for s, _ in STEPS[1:]) == pp.REMOVABLE, "the steps are _pingpong's removable parts, in order"


def _removed(step: str) -> frozenset[str]:
    names = [s for s, _ in STEPS]
    return frozenset(names[1:names.index(step) + 1])


def _role(role: str, step: str, ticks: int, out: str | None) -> int:
    import rclpy

    rclpy.init(args=[])
    removed = _removed(step)
    node = {"plant": lambda: pp.PingPlant(ticks, lean=False, removed=removed),
            "fault": lambda: pp.PingFault(lean=False, removed=removed),
            "follower": lambda: pp.PingFollower(lean=False, removed=removed)}[role]()
    return pp.serve(node, make_executor(None), role == "plant", ticks, out)


def run_step(step: str, ticks: int) -> float:
    """Real-time factor of the ping-pong with ``step``'s parts of the tick removed (three processes
    and the collector in this one)."""
    from bench_ros import pingpong_processes

    return pingpong_processes(ticks, None, script=str(Path(__file__).resolve()), extra=("--step", step),
                              collector=pp.PingCollector(_removed(step)))


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--ticks", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--role", choices=("plant", "fault", "follower"), help=argparse.SUPPRESS)
    parser.add_argument("--step", choices=[s for s, _ in STEPS], default="clock_unread", help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    args = parser.parse_args()
    ros_environment()
    if args.role:
        return _role(args.role, args.step, args.ticks, args.out)
    import rclpy
    from bench_ros import pingpong_minimal

    header("Protocol: figure 4's ping-pong across processes with parts of the tick removed")
    rclpy.init(args=[])
    try:
        rates: dict[str, list[float]] = {s: [] for s, _ in STEPS}
        limits = []
        for _ in range(args.repeats):
            limits.append(pingpong_minimal(args.ticks, None))
            for step, _ in STEPS:
                rates[step].append(run_step(step, args.ticks))
            print(f"  (load {os.getloadavg()[0]:.1f}) minimal exchange {limits[-1]:.3f}×, "
                  + ", ".join(f"{s} {rates[s][-1]:.3f}×" for s, _ in STEPS))
        limit = statistics.median(limits)
        print(f"\n  minimal exchange (two processes): {limit:.3f}× real time (median of {args.repeats})")
        for step, what in STEPS:
            rate = statistics.median(rates[step])
            print(f"  {step:<15} {rate:6.3f}×  {100 * rate / limit:4.0f} % of the minimal exchange  {what}")
        print(f"\n  reproduce: {command('bench_protocol.py', f'--ticks {args.ticks} --repeats {args.repeats}')}")
    finally:
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
