"""``ftquad_sweep``: Monte Carlo over a params file, many vehicles in one headless run.

    ftquad_sweep config/midflight_fault.yaml --vehicles 256 --vary initial.position=±0.5 \\
        --vary fault.time=5:15 --seed 0 --json runs/sweep.json

Each vehicle gets its own draw of the varied quantities (vehicle i's values depend only on the seed,
the key and i); the vehicles fly in chunks of ``--chunk`` through batched ``headless.simulate`` calls
(the compiled engine runs a chunk's vehicles in parallel), here or as tasks on a Dask cluster
(``--dask tcp://HOST:8786`` or ``--dask local:N``). Their metrics are streamed as they fly (no
per-period history unless ``--keep-history DIR``); every vehicle's row equals its single headless run
(:mod:`ftquad_control.tools.sweep`). They are summarized as min / median / p95 / max over vehicles, next to
the throughput in simulated vehicle-seconds per wall-second; ``--json`` writes the report with every
row, ``--csv`` one line per vehicle (drawn values and metrics). A progress bar with an ETA goes to a
terminal's stderr (nothing when it is not a terminal). The residual diagnoser flies
in every vehicle (it announces the fault with ``diagnoser.announce: diagnosed``): the report's
``diagnosis`` counts the faults it detected, the false alarms, and its latency distribution.

Variations (``--vary KEY=SPEC``, repeatable):
    ``±D`` (or ``+-D``)   uniform offset in [−D, D] added to the file's value (each component of a vector)
    ``±P%``               uniform relative offset: the file's value times 1 + U(−P/100, P/100)
    ``A:B``               uniform in [A, B] (integers A..B for fault.rotor)
    ``a,b,c``             one of the listed values
Keys that can differ between vehicles of one run: initial.position, initial.attitude,
initial.velocity, initial.body_rates (vectors), fault.rotor, fault.time, fault.health,
fault.detection_delay, and the plant's own model (model mismatch: the simulated vehicle differs from
the controller's model, which stays the file's ``vehicle.*`` / ``rotors.*``): ``plant.vehicle.<field>``
(mass, inertia_x/y/z, arm_length, drag_thrust_ratio, translational_drag, rotational_drag, gravity) and
``plant.rotors.<field>`` (thrust_min, thrust_max, time_constant); their base value is the file's
``plant.*`` value, else its ``vehicle.*`` / ``rotors.*`` one. Anything else is one value per run: set it
with ``--set KEY=VALUE``.

    ftquad_sweep config/realistic.yaml --set diagnoser.announce=diagnosed --vary plant.vehicle.mass=±10% \
        --vary plant.vehicle.inertia_z=±20% --vary plant.rotors.time_constant=0:0.05
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any, TextIO

from ftquad_control.compiled import EngineError
from ftquad_control.scenario import ScenarioError

from .cli_common import fail, parse_overrides
from .output_paths import OutputError, check_file, check_folder, write_text
from .sweep import (
    VARIABLE_KEYS,
    ChunkResult,
    SweepError,
    Variation,
    csv_text,
    diagnosis_summary,
    parse_dask_address,
    parse_variation,
    run_sweep,
    summarize,
)

__all__ = ["Variation", "parse_variation", "run_sweep", "main", "VARIABLE_KEYS", "SweepError", "format_report",
           "summarize", "diagnosis_summary", "ProgressBar"]


class ProgressBar:
    """``[#####.....]  45%  115/256 vehicles  ETA 0:12`` on a terminal, redrawn as chunks finish.

    Silent when ``stream`` is not a terminal (a log file, a pipe, CI). The ETA assumes the remaining
    vehicles cost what the finished ones did on average, s.
    """

    def __init__(self, total: int, stream: TextIO | None = None, width: int = 30):
        self.total = total
        self.stream = sys.stderr if stream is None else stream
        self.width = width
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.perf_counter()

    def line(self, done: int, elapsed: float) -> str:
        """The bar for ``done`` of ``total`` vehicles after ``elapsed`` s."""
        fraction = done / self.total if self.total else 1.0
        filled = int(round(fraction * self.width))
        eta = elapsed * (self.total - done) / done if done else float("nan")
        eta_text = "--:--" if eta != eta else f"{int(eta // 60)}:{int(eta % 60):02d}"
        return (f"[{'#' * filled}{'.' * (self.width - filled)}] {100 * fraction:5.1f}%  {done}/{self.total} vehicles  "
                f"ETA {eta_text}")

    def update(self, result: ChunkResult, done: int) -> None:
        if not self.enabled:
            return
        self.stream.write("\r" + self.line(done, time.perf_counter() - self.start))
        if done >= self.total:
            self.stream.write("\n")
        self.stream.flush()


def format_report(report: dict[str, Any]) -> str:
    def num(v):
        return "—" if v is None else f"{v:.4g}"

    lines = [f"ftquad sweep: {report['params']}, {report['vehicles']} vehicles, seed {report['seed']}, "
             f"engine {report['engine']}, {report['chunks']} chunk(s) of ≤ {report['chunk']} on {report['executor']}"
             + (f" ({report['workers']} workers)" if report["executor"] != "local" else "")]
    for key, text in report["vary"].items():
        lines.append(f"  vary {key} = {text}")
    lines.append("  exit status: " + ", ".join(f"{k} {v}" for k, v in sorted(report["exit_status"].items())))
    rows = [(key, s) for key, s in report["distribution"].items() if s["count"]]
    width = max(len(k) for k, _ in rows) if rows else 10
    lines.append(f"  {'metric'.ljust(width)}  {'n':>4} {'min':>11} {'median':>11} {'p95':>11} {'max':>11}")
    for key, s in rows:
        lines.append(f"  {key.ljust(width)}  {s['count']:>4} {num(s['min']):>11} {num(s['median']):>11} "
                     f"{num(s['p95']):>11} {num(s['max']):>11}")
    d = report["diagnosis"]
    lat = d["latency_s"]
    latency = (f"latency median {lat['median'] * 1e3:.3g} ms, p95 {lat['p95'] * 1e3:.3g} ms, "
               f"max {lat['max'] * 1e3:.3g} ms" if lat["count"] else "no latency measured")
    lines.append(f"  diagnoser (announce: {report['announce']}): {d['detected']} of {d['faults']} faults detected, "
                 f"{d['undetected']} undetected, {d['false_alarms']} false alarm(s); {latency}")
    lines.append(f"  throughput: {report['simulated_vehicle_seconds']:.4g} simulated vehicle-s in "
                 f"{report['wall_time_s']:.3g} s wall = {report['vehicle_seconds_per_second']:.4g} vehicle-s per s")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ftquad_sweep", description=__doc__.split("\n\n")[0],
                                     epilog="Variations: ±D offset, ±P%% relative offset, A:B uniform, a,b,c "
                                     "choice. Variable keys: " + ", ".join(VARIABLE_KEYS))
    parser.add_argument("params", help="ROS 2 params file, e.g. config/midflight_fault.yaml")
    parser.add_argument("--vehicles", type=int, default=256, help="number of vehicles (default 256)")
    parser.add_argument("--vary", action="append", default=[], metavar="KEY=SPEC",
                        help="vary a quantity per vehicle, e.g. initial.position=±0.5, fault.time=5:15, "
                        "plant.vehicle.mass=±10%% (repeatable)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a parameter for every vehicle, e.g. sim.duration=20 (repeatable)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    parser.add_argument("--duration", type=float, default=None, help="simulated time per vehicle, s (default: file)")
    parser.add_argument("--chunk", "--batch", dest="chunk", type=int, default=None, metavar="N",
                        help="vehicles per headless call / Dask task (default 256; with --dask, enough chunks for "
                        "every worker)")
    parser.add_argument("--engine", choices=("compiled", "numpy"), default=None,
                        help="headless engine (default: sim.engine, compiled when numba imports)")
    parser.add_argument("--dask", default=None, metavar="ADDRESS",
                        help="run the chunks on Dask: tcp://HOST:PORT (an existing scheduler) or local:N (a "
                        "LocalCluster of N single-threaded workers on 127.0.0.1)")
    parser.add_argument("--dask-timeout", type=float, default=10.0, metavar="S",
                        help="how long to try to reach the Dask scheduler, s (default 10)")
    parser.add_argument("--keep-history", default=None, metavar="DIR",
                        help="also keep every chunk's per-period histories, as DIR/chunk_<first vehicle>.npz "
                        "(default: none, memory O(vehicles))")
    parser.add_argument("--json", default=None, help="write the report (with every vehicle's metrics) to this file")
    parser.add_argument("--csv", default=None, help="write one row per vehicle (drawn values and metrics) to this file")
    parser.add_argument("--report", default=None, metavar="DIR",
                        help="write the campaign figures (PNG) and their data to this folder")
    args = parser.parse_args(argv)
    try:
        variations = [parse_variation(item) for item in args.vary]
        if args.chunk is not None and args.chunk < 1:
            raise SweepError(f"--chunk: need at least 1 vehicle per chunk, got {args.chunk}")
        if args.vehicles < 1:
            raise SweepError(f"--vehicles: need at least 1, got {args.vehicles}")
        if args.dask:
            parse_dask_address(args.dask)
        if not args.dask_timeout > 0:
            raise SweepError(f"--dask-timeout: must be > 0 s, got {args.dask_timeout!r}")
        # Outputs before the sweep, not after it.
        for path, what in ((args.json, "report file"), (args.csv, "CSV file")):
            if path:
                check_file(path, what)
        for folder, what in ((args.keep_history, "history folder"), (args.report, "report folder")):
            if folder:
                check_folder(folder, what)
        progress = ProgressBar(args.vehicles)
        report = run_sweep(args.params, args.vehicles, variations, args.seed, parse_overrides(args.set),
                           args.duration, args.chunk, args.engine, dask=args.dask, history_folder=args.keep_history,
                           on_chunk=progress.update, connect_timeout=args.dask_timeout)
    except (ScenarioError, SweepError, EngineError, ValueError, OutputError) as exc:
        return fail(str(exc))
    print(format_report(report))
    try:
        if args.json:
            write_text(args.json, json.dumps(report, indent=1) + "\n", "report file")
            print(f"  wrote {args.json}")
        if args.csv:
            write_text(args.csv, csv_text(report["per_vehicle"]), "CSV file")
            print(f"  wrote {args.csv}")
        if args.report:
            from .sweep_report import write_campaign_report

            for path in write_campaign_report(report, args.report):
                print(f"  wrote {path}")
    except OutputError as exc:
        return fail(str(exc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
