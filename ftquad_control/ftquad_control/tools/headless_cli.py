"""``ftquad_headless``: run a scenario without ROS, print the metrics, draw the figures.

    ftquad_headless config/paper.yaml --out runs/paper --json runs/paper/metrics.json
    ftquad_headless config/paper.yaml --set controller.law=nominal_only --set sim.duration=10
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path as FilePath

from ftquad_control.headless import RunEnd, simulate
from ftquad_control.scenario import CONFIG_DIR, Scenario, ScenarioError

from .cli_common import fail, parse_overrides
from .metrics import format_metrics_table
from .output_paths import OutputError, check_file, check_folder, write_text
from .run_report import result_figures, result_metrics

__all__ = ["main", "run_headless"]


def run_headless(params_file: str, out_dir: str | None, json_file: str | None, overrides: dict,
                 figures: bool = True) -> tuple[dict, list]:
    """Simulate, then write the figures to ``out_dir`` and the metrics to ``json_file``.

    :raises ScenarioError: bad params; OutputError: an output that cannot be written (checked
        before the simulation)
    """
    scenario = Scenario.from_file(params_file, overrides)
    if figures and out_dir:
        check_folder(out_dir, "figure folder")
    if json_file:
        check_file(json_file, "metrics file")
    start = time.perf_counter()
    result = simulate(scenario)
    wall = time.perf_counter() - start
    metrics = result_metrics(result)
    metrics["wall_time_s"] = wall
    metrics["real_time_factor"] = float(result.time[-1] / wall) if wall > 0 else None
    paths = result_figures(result, out_dir) if (figures and out_dir) else []
    if json_file:
        write_text(json_file, json.dumps(metrics, indent=2) + "\n", "metrics file")
    return metrics, paths


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ftquad_headless", description=__doc__.split("\n\n")[0])
    parser.add_argument("params", nargs="?", default=str(CONFIG_DIR / "paper.yaml"),
                        help="ROS 2 params file (default: config/paper.yaml)")
    parser.add_argument("--out", default=None, help="folder for the PNG figures (default: runs/<scenario>)")
    parser.add_argument("--json", default=None, help="write the metrics as JSON to this file")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a parameter, e.g. --set sim.duration=10 (repeatable)")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    args = parser.parse_args(argv)
    try:
        overrides = parse_overrides(args.set)
        out = args.out or str(FilePath("runs") / FilePath(args.params).stem)
        metrics, paths = run_headless(args.params, out, args.json, overrides, figures=not args.no_figures)
    except (ScenarioError, ValueError, OutputError) as exc:
        return fail(str(exc))
    except OSError as exc:
        return fail(f"cannot write output: {exc}")
    print(format_metrics_table(metrics, title=f"ftquad headless run: {args.params}"))
    print(f"  real_time_factor                    {metrics['real_time_factor']:.2f}")
    for p in paths:
        print(f"  wrote {p}")
    return 0 if metrics["exit_status"] == RunEnd.COMPLETED.label else 1


if __name__ == "__main__":
    sys.exit(main())
