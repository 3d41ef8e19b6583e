"""Reliability stress: the same short multi-process ROS run N times, counting failed runs.

Each run is ``run_scenario`` on ``config/midflight_fault.yaml`` for 0.2 s of sim time (M2 fails at
0.1 s), three node processes, recording a bag every third run. A run fails when the runner reports
any problem (a node that did not stop, a lost sample, a traceback's exit status, ...). Load the
machine meanwhile (e.g. ``python3 -c 'while True: pass' &`` twice) to shake out races.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=57 .venv/bin/python bench/stress_runs.py --runs 45

Not part of ``make bench`` (it measures failures, not speed).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from ftquad_control.scenario import CONFIG_DIR
from ftquad_control.tools.scenario_runner import run_scenario

OVERRIDES = {"sim.duration": 0.2, "fault.time": 0.1, "fault.detection_delay": 0.01}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20, help="number of runs (default 20)")
    parser.add_argument("--record-every", type=int, default=3, help="record a bag every Nth run (0: never)")
    args = parser.parse_args()
    if args.runs < 1 or args.record_every < 0:
        parser.error("--runs must be ≥ 1 and --record-every ≥ 0")
    failed = 0
    with tempfile.TemporaryDirectory(prefix="ftquad_stress_") as tmp:
        for i in range(args.runs):
            record = str(Path(tmp) / f"bag{i}") if args.record_every and i % args.record_every == 2 else None
            start = time.monotonic()
            run = run_scenario(str(CONFIG_DIR / "midflight_fault.yaml"), OVERRIDES, log_dir=str(Path(tmp) / str(i)),
                               record=record)
            print(f"run {i:3d}: {'ok    ' if run.ok else 'FAILED'} {time.monotonic() - start:5.1f} s"
                  f"{' (recorded)' if record else ''}", flush=True)
            if not run.ok:
                failed += 1
                print("\n".join("    " + line for p in run.problems for line in p.splitlines()), flush=True)
    print(f"failed runs: {failed} of {args.runs}")


if __name__ == "__main__":
    main()
