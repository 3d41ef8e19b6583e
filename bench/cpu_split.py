"""Where the CPU of a running ``ftquad_run`` goes: each process's share of a core, mid-run (Linux /proc).

Starts ``ftquad_run ARGS --quiet``, waits ``--settle`` s of wall time (start-up and kernel loading),
reads the user + system time of every process of the run's tree over ``--window`` s, prints each
process's share of one core and the total, and, with ``--json FILE`` among the run's arguments,
CPU per tick from the run's real-time factor (the window must lie inside the run: choose the
run's ``sim.duration`` long enough).

    .venv/bin/python bench/cpu_split.py config/paper.yaml --set sim.duration=40 [--record DIR] \\
        [--json FILE] [--settle 9] [--window 6]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

PERIOD = 0.002  # the control period of the configs, s


def _tree(root: int) -> dict[int, tuple[int, str]]:
    """pid → (user + system clock ticks, command line) of ``root`` and its descendants."""
    table: dict[int, tuple[int, int, str]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            cmdline = Path(f"/proc/{entry}/cmdline").read_text().replace("\0", " ").strip()
        except OSError:
            continue
        fields = stat[stat.rfind(")") + 2:].split()  # after "pid (comm) "
        table[int(entry)] = (int(fields[1]), int(fields[11]) + int(fields[12]), cmdline)
    keep, grown = {root}, True
    while grown:
        grown = False
        for pid, (parent, _, _) in table.items():
            if parent in keep and pid not in keep:
                keep.add(pid)
                grown = True
    return {pid: table[pid][1:] for pid in keep if pid in table}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    parser.add_argument("--settle", type=float, default=9.0, help="wall time before the window, s")
    parser.add_argument("--window", type=float, default=6.0, help="wall time measured, s")
    args, run_args = parser.parse_known_args()
    run = subprocess.Popen([str(Path(sys.executable).with_name("ftquad_run")), *run_args, "--quiet"],
                           stdout=subprocess.DEVNULL)
    time.sleep(args.settle)
    before, t0 = _tree(run.pid), time.monotonic()
    time.sleep(args.window)
    after, t1 = _tree(run.pid), time.monotonic()
    hz = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for pid, (ticks, cmdline) in sorted(after.items()):
        if pid not in before:
            continue
        share = (ticks - before[pid][0]) / hz / (t1 - t0)
        total += share
        print(f"{100 * share:6.1f} %  {cmdline.split(' --ros-args')[0][-70:]}")
    print(f"{100 * total:6.1f} %  total (of one core)")
    code = run.wait()
    if "--json" in run_args and code == 0:
        metrics = json.loads(Path(run_args[run_args.index("--json") + 1]).read_text())
        rate = metrics["real_time_factor"] / PERIOD
        print(f"real-time factor {metrics['real_time_factor']:.3f}: {1e6 * total / rate:.0f} µs of CPU per tick")
    return code


if __name__ == "__main__":
    sys.exit(main())
