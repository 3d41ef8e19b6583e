"""``make demo``: the whole ROS 2 system on the paper's scenario, then a diagnosed mid-flight fault.

1. ``ftquad_run config/paper.yaml --record runs/paper/bag``: the three nodes as separate processes
   in lockstep, recorded to an MCAP bag; prints the metrics table, writes runs/paper/metrics.json.
2. ``ftquad_analyze runs/paper/bag --out runs/paper``: the seed's Figs. 1–3 and the extra plots
   drawn from the bag, with the same metrics.
3. ``ftquad_run config/diagnosed_fault.yaml``: nominal flight, M2 fails at 10 s, the diagnoser
   detects and isolates it from odometry and rotor commands, the controller switches.
4. Baseline (headless): the same failure with the nominal law kept in charge.
5. Real rotors (headless): ``config/paper_limited.yaml`` (thrust in [0, 30] N) and
   ``config/realistic.yaml`` (30 ms motor lag, the failure announced 50 ms late), then the same with the
   residual diagnoser announcing it, all flown by the feasible controller (docs/feasible_control.md);
   rotor thrust plots with the limits drawn.

``--headless`` runs the scenarios without ROS instead (seconds instead of minutes).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

from ftquad_control.scenario import CONFIG_DIR

__all__ = ["main"]


def _run(args: list[str]) -> int:
    print("\n$ " + " ".join(["python", "-m", *args]), flush=True)
    return subprocess.call([sys.executable, "-m", *args])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ftquad demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--headless", action="store_true", help="run without ROS (the numerical core only)")
    parser.add_argument("--quick", action="store_true", help="shorter runs (15 s each)")
    args = parser.parse_args(argv)
    short = ["--set", "sim.duration=15"] if args.quick else []
    paper = str(CONFIG_DIR / "paper.yaml")
    diagnosed = str(CONFIG_DIR / "diagnosed_fault.yaml")
    midflight = str(CONFIG_DIR / "midflight_fault.yaml")
    os.environ.setdefault("FTQUAD_EXECUTOR", "events")  # 2–3× faster than the default executor
    codes = []
    if args.headless:
        codes.append(_run(["ftquad_control.tools.headless_cli", paper, "--out", "runs/paper",
                           "--json", "runs/paper/metrics.json", *short]))
        codes.append(_run(["ftquad_control.tools.headless_cli", midflight, "--out", "runs/midflight_fault",
                           "--json", "runs/midflight_fault/metrics.json", *short]))
    else:
        codes.append(_run(["ftquad_control.tools.scenario_runner", paper, "--record", "runs/paper/bag",
                           "--json", "runs/paper/metrics.json", *short]))
        if codes[-1] == 0:
            codes.append(_run(["ftquad_control.tools.analyze_cli", "runs/paper/bag", "--out", "runs/paper",
                               "--json", "runs/paper/metrics_from_bag.json"]))
        codes.append(_run(["ftquad_control.tools.scenario_runner", diagnosed, "--record", "runs/diagnosed_fault/bag",
                           "--json", "runs/diagnosed_fault/metrics.json", *short]))
    print("\nBaseline: the nominal law kept in charge after the failure (expected to lose the vehicle).")
    _run(["ftquad_control.tools.headless_cli", midflight, "--set", "controller.law=nominal_only",
          "--set", "sim.duration=13", "--set", "scenario.name=baseline_nominal_only",
          "--out", "runs/baseline_nominal_only", "--json", "runs/baseline_nominal_only/metrics.json"])
    print("\nReal rotors: the feasible controller on the paper's scenario with thrust in [0, 30] N, then the")
    print("mid-flight fault with 30 ms motor lag, announced 50 ms late, then announced by the residual diagnoser.")
    codes.append(_run(["ftquad_control.tools.headless_cli", str(CONFIG_DIR / "paper_limited.yaml"), "--out",
                       "runs/paper_limited", "--json", "runs/paper_limited/metrics.json", *short]))
    codes.append(_run(["ftquad_control.tools.headless_cli", str(CONFIG_DIR / "realistic.yaml"), "--out",
                       "runs/realistic", "--json", "runs/realistic/metrics.json", *short]))
    codes.append(_run(["ftquad_control.tools.headless_cli", str(CONFIG_DIR / "realistic.yaml"), "--set",
                       "diagnoser.announce=diagnosed", "--set", "scenario.name=realistic_diagnosed", "--out",
                       "runs/realistic_diagnosed", "--json", "runs/realistic_diagnosed/metrics.json", *short]))
    failed = sum(1 for c in codes if c != 0)
    if failed:
        print(f"\n{failed} step(s) failed", file=sys.stderr)
        return 1
    print("\nfigures and metrics: runs/paper/, runs/diagnosed_fault/, runs/baseline_nominal_only/, runs/paper_limited/,"
          " runs/realistic/, runs/realistic_diagnosed/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
