"""What each per-tick message costs across processes: figure 4's ping-pong with parts of the tick removed.

Figure 4's pipeline across processes runs at 41-48 % of a ping-pong of its own messages with no
computation (bench/_pingpong.py; bench_ros.py prints both; session 14, on the nodes' raw wire), so
the messages are part of its tick, not all of it. This script measures that ping-pong (plant, fault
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
6. and no ground truth, no status and nothing collected (session 13's "deterministic floor"): the
   odometry to the follower and the fault manager, the command to the plant and the fault
   manager, the health to the plant and the diagnosis to the follower;
7. and the diagnosis not on the tick (the follower answers the odometry alone): this drops the
   token that makes a lockstep run deterministic (the follower then cannot know that no
   announcement for this tick is on its way);
8. and the health not on the tick either: the fault manager off the tick altogether.

Then protocols that keep the topic contract (``PROPOSALS``: today's tick with the runner's
collector off the streams, the health an event, the fault manager two ticks ahead, /clock only
while subscribed) and the fewest deliveries any deterministic tick can have (the floor with the
health an event: odometry and command to two processes each, the diagnosis to one). The wire is
raw CDR bytes, as the nodes' (``--typed``: the typed messages of every run before session 14).

Last, bare pipelines (``BARE``, session 15): protocols with the kernels on the tick
(``_pingpong.TickKernels``: the compiled plant, path follower and diagnoser of paper.yaml in closed
loop, with the conversions of what they read and write, none of the nodes' other Python). The one
on the fewest deliveries is a measured bound on any deterministic pipeline built on these kernels
with rclpy on this machine. ``--in-process`` runs every row with the four nodes in one process.

    .venv/bin/python bench/bench_protocol.py [--ticks 2000] [--repeats 2] [--only ROW ...] [--typed]
        [--in-process]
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
REMOVABLE_FLOOR = pp.REMOVABLE[:pp.REMOVABLE.index("floor") + 1]
#: Other protocols, each today's tick with the parts named removed (the topic contract kept unless the
#: label says otherwise):
#: (label, removed parts, what it is)
PROPOSALS = (
    ("no_collector", {"no_collector"}, "today's, the collector off the streams"),
    ("health_event", {"no_collector", "no_health"},
     "and the health an event (its revision in the diagnosis and the status)"),
    ("health_event_no_obs", {"no_collector", "no_health", "no_observers"},
     "and the observers' streams only when subscribed"),
    ("fm_ahead", {"no_collector", "fm_ahead"}, "the collector off, the fault manager two ticks ahead"),
    ("fm_ahead_health_event", {"no_collector", "fm_ahead", "no_health"}, "and the health an event"),
    ("no_collector_clock", {"no_collector", "clock_unsubscribed"},
     "the collector off, /clock published only while subscribed (here: never)"),
    ("health_event_clock", {"no_collector", "clock_unsubscribed", "no_health"}, "and the health an event"),
    ("fewest", set(REMOVABLE_FLOOR) | {"no_health"},
     "the fewest deliveries of any deterministic tick: the floor with the health an event (not the contract)"),
)
#: Bare pipelines: a protocol with the kernels on the tick (``pp.TickKernels``: paper.yaml's compiled
#: plant, path follower and diagnoser in closed loop, with the conversions of what they read and
#: write, and nothing else of the nodes'): what the pipeline could reach on that protocol were the
#: nodes' own per-tick Python free. ``fewest_kernels`` bounds every deterministic pipeline with
#: these kernels on this machine.
def _proposal(label: str) -> set[str]:
    return next(parts for name, parts, _ in PROPOSALS if name == label)


BARE = (
    ("today_kernels", {pp.KERNELS}, "today's tick with the kernels"),
    ("health_event_kernels", _proposal("health_event") | {pp.KERNELS},
     "the collector off, the health an event, with the kernels"),
    ("fewest_kernels", _proposal("fewest") | {pp.KERNELS},
     "the fewest deliveries with the kernels: a bound on any deterministic pipeline with them"),
)
OTHERS = PROPOSALS + BARE


def _removed(step: str) -> frozenset[str]:
    names = [s for s, _ in STEPS]
    if step in names:
        return frozenset(names[1:names.index(step) + 1])
    return pp.TODAY | next(parts for label, parts, _ in OTHERS if label == step)


def _role(role: str, step: str, ticks: int, out: str | None) -> int:
    import rclpy

    rclpy.init(args=[])
    removed = _removed(step)
    node = {"plant": lambda: pp.PingPlant(ticks, lean=False, removed=removed),
            "fault": lambda: pp.PingFault(lean=False, removed=removed),
            "follower": lambda: pp.PingFollower(lean=False, removed=removed)}[role]()
    return pp.serve(node, make_executor(None), role == "plant", ticks, out)


def run_step(step: str, ticks: int, in_process: bool = False) -> float:
    """Real-time factor of the ping-pong with ``step``'s parts of the tick removed (three processes
    and the collector in this one, or with ``in_process`` all four in one executor here), on the
    wire of ``pp.RAW``."""
    from bench_ros import pingpong_processes

    if in_process:
        return pp.run_in_process(ticks, removed=_removed(step)) * PERIOD

    extra = ("--step", step) + (() if pp.RAW else ("--typed",))
    return pingpong_processes(ticks, None, script=str(Path(__file__).resolve()), extra=extra,
                              collector=pp.PingCollector(_removed(step)))


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--ticks", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--role", choices=("plant", "fault", "follower"), help=argparse.SUPPRESS)
    parser.add_argument("--step", choices=[s for s, _ in STEPS] + [p for p, _, _ in OTHERS], default="clock_unread",
                        help=argparse.SUPPRESS)
    parser.add_argument("--only", nargs="+", metavar="ROW", help="measure these rows only (labels as printed)")
    parser.add_argument("--out", help=argparse.SUPPRESS)
    parser.add_argument("--in-process", action="store_true",
                        help="the rows with all four nodes in one process (the limit stays two processes)")
    parser.add_argument("--typed", action="store_true",
                        help="typed messages on the wire (every ping-pong before session 14), not raw bytes")
    args = parser.parse_args()
    pp.RAW = not args.typed
    ros_environment()
    if args.role:
        return _role(args.role, args.step, args.ticks, args.out)
    import rclpy
    from bench_ros import pingpong_minimal

    where = "in one process" if args.in_process else "across processes"
    header(f"Protocol: figure 4's ping-pong {where} with parts of the tick removed")
    rclpy.init(args=[])
    try:
        rows = [(s, w) for s, w in STEPS] + [(p, w) for p, _, w in OTHERS]
        if args.only:
            rows = [(s, w) for s, w in rows if s in args.only]
        rates: dict[str, list[float]] = {s: [] for s, _ in rows}
        limits = []
        for _ in range(args.repeats):
            limits.append(pingpong_minimal(args.ticks, None, typed=args.typed))
            for step, _ in rows:
                rates[step].append(run_step(step, args.ticks, args.in_process))
            print(f"  (load {os.getloadavg()[0]:.1f}) minimal exchange {limits[-1]:.3f}×, "
                  + ", ".join(f"{s} {rates[s][-1]:.3f}×" for s, _ in rows))
        limit = statistics.median(limits)
        wire = "typed messages" if args.typed else "raw CDR bytes, as the nodes' hot messages"
        print(f"\n  minimal exchange (two processes): {limit:.3f}× real time (median of {args.repeats}); wire: {wire}")
        for step, what in rows:
            if step == PROPOSALS[0][0]:
                print("  other protocols (the topic contract kept unless said):")
            if step == BARE[0][0]:
                print("  bare pipelines (the kernels on the tick, none of the nodes' other Python):")
            rate = statistics.median(rates[step])
            print(f"  {step:<15} {rate:6.3f}×  {100 * rate / limit:4.0f} % of the minimal exchange  {what}")
        opts = f"--ticks {args.ticks} --repeats {args.repeats}" + (" --typed" if args.typed else "") \
            + (" --in-process" if args.in_process else "") + (f" --only {' '.join(args.only)}" if args.only else "")
        print(f"\n  reproduce: {command('bench_protocol.py', opts)}")
    finally:
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
