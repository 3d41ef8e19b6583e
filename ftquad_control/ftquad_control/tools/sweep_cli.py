"""``ftquad_sweep``: Monte Carlo over a params file, many vehicles in one headless run.

    ftquad_sweep config/midflight_fault.yaml --vehicles 256 --vary initial.position=±0.5 \\
        --vary fault.time=5:15 --seed 0 --json runs/sweep.json

Each vehicle gets its own draw of the varied quantities; all of them fly through one batched
``headless.simulate`` call (the compiled engine runs the vehicles in parallel). The metrics of every
vehicle (``run_report.result_metrics``) are summarized as min / median / p95 / max over vehicles,
next to the throughput in simulated vehicle-seconds per wall-second. The residual diagnoser flies
in every vehicle (it announces the fault with ``diagnoser.announce: diagnosed``): the report's
``diagnosis`` counts the faults it detected, the false alarms, and its latency distribution.

Variations (``--vary KEY=SPEC``, repeatable):
    ``±D`` (or ``+-D``)   uniform offset in [−D, D] added to the file's value (each component of a vector)
    ``A:B``               uniform in [A, B] (integers A..B for fault.rotor)
    ``a,b,c``             one of the listed values
Keys that can differ between vehicles of one run: initial.position, initial.attitude,
initial.velocity, initial.body_rates (vectors), fault.rotor, fault.time, fault.health,
fault.detection_delay. Anything else is one value per run: set it with ``--set KEY=VALUE``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ftquad_control.compiled import EngineError
from ftquad_control.headless import announce_mode, scenario_engine, simulate
from ftquad_control.scenario import Scenario, ScenarioError

from .cli_common import fail, parse_overrides
from .metrics import METRIC_KEYS
from .output_paths import OutputError, check_file, write_text
from .run_report import result_metrics

__all__ = ["Variation", "parse_variation", "run_sweep", "main", "VARIABLE_KEYS"]

#: Per-vehicle keys: state slices of the initial 12-state, or fault arguments of simulate().
STATE_SLICES = {
    "initial.attitude": slice(0, 3),
    "initial.body_rates": slice(3, 6),
    "initial.position": slice(6, 9),
    "initial.velocity": slice(9, 12),
}
FAULT_KEYS = {"fault.rotor": "fault_rotor", "fault.time": "fault_time", "fault.health": "fault_health",
              "fault.detection_delay": "detection_delay"}
VARIABLE_KEYS = tuple(STATE_SLICES) + tuple(FAULT_KEYS)


class SweepError(ValueError):
    """A --vary specification that cannot be applied; the message names it."""


@dataclass(frozen=True)
class Variation:
    """One ``--vary`` item: kind "offset" (±D), "uniform" (A:B) or "choice" (a,b,c)."""

    key: str
    kind: str
    values: tuple[float, ...]
    text: str

    def sample(self, base, n: int, rng: np.random.Generator) -> np.ndarray:
        base = np.asarray(base, dtype=float)
        shape = (n,) + base.shape
        if self.kind == "offset":
            return base + rng.uniform(-self.values[0], self.values[0], shape)
        if self.kind == "uniform":
            lo, hi = self.values
            if self.key == "fault.rotor":
                return rng.integers(int(lo), int(hi) + 1, shape).astype(float)
            return rng.uniform(lo, hi, shape)
        return rng.choice(np.asarray(self.values), shape)


def parse_variation(item: str) -> Variation:
    key, sep, spec = item.partition("=")
    key, spec = key.strip(), spec.strip().replace(" ", "")
    if not sep or not spec:
        raise SweepError(f"--vary {item!r}: expected KEY=SPEC, e.g. initial.position=±0.5 or fault.time=5:15")
    if key not in VARIABLE_KEYS:
        raise SweepError(f"--vary {key}: not variable per vehicle; accepted: {', '.join(VARIABLE_KEYS)} "
                         f"(use --set {key}=VALUE for one value per run)")
    offset = spec[0] == "±" or spec.startswith("+-")
    if offset and key == "fault.rotor":
        raise SweepError("--vary fault.rotor: use A:B or a list such as 1,2,3,4 for rotors")
    try:
        if offset:
            width = float(spec.lstrip("±").removeprefix("+-"))
            if not (math.isfinite(width) and width >= 0):
                raise ValueError
            return Variation(key, "offset", (width,), spec)
        if ":" in spec:
            lo, hi = (float(v) for v in spec.split(":"))
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError
            return Variation(key, "uniform", (lo, hi), spec)
        values = tuple(float(v) for v in spec.split(","))
        if not all(math.isfinite(v) for v in values):
            raise ValueError
        return Variation(key, "choice", values, spec)
    except ValueError:
        raise SweepError(f"--vary {item!r}: SPEC must be ±D, A:B (A ≤ B) or a,b,c with finite numbers") from None


def _check(variation: Variation, samples: np.ndarray) -> None:
    key = variation.key
    if key == "fault.rotor" and not np.all(np.isin(samples, (0, 1, 2, 3, 4))):
        raise SweepError(f"--vary fault.rotor={variation.text}: rotors are 0 (no fault) or 1..4")
    if key == "fault.health" and not np.all((samples >= 0) & (samples <= 1)):
        raise SweepError(f"--vary fault.health={variation.text}: health must stay in [0, 1]")
    if key in ("fault.time", "fault.detection_delay") and not np.all(samples >= 0):
        raise SweepError(f"--vary {key}={variation.text}: must stay ≥ 0 s")


def _draws(scenario: Scenario, variations: Sequence[Variation], n: int, seed: int):
    rng = np.random.default_rng(seed)
    x0 = np.tile(scenario.initial_state, (n, 1))
    fault: dict[str, np.ndarray] = {}
    drawn: dict[str, np.ndarray] = {}
    base_fault = {"fault.rotor": scenario.fault.rotor, "fault.time": scenario.fault.time,
                  "fault.health": scenario.fault.health, "fault.detection_delay": scenario.fault.detection_delay}
    for v in variations:
        if v.key in STATE_SLICES:
            sl = STATE_SLICES[v.key]
            x0[:, sl] = v.sample(scenario.initial_state[sl], n, rng)
            drawn[v.key] = x0[:, sl].copy()
        else:
            samples = v.sample(base_fault[v.key], n, rng)
            _check(v, samples)
            fault[FAULT_KEYS[v.key]] = samples.astype(np.int64) if v.key == "fault.rotor" else samples
            drawn[v.key] = samples
    return x0, fault, drawn


def _summary(values: list) -> dict[str, Any]:
    finite = np.array([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    if finite.size == 0:
        return {"count": 0, "min": None, "median": None, "p95": None, "max": None}
    return {"count": int(finite.size), "min": float(finite.min()), "median": float(np.median(finite)),
            "p95": float(np.percentile(finite, 95)), "max": float(finite.max())}


def summarize(per_vehicle: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """min / median / p95 / max (and count of defined values) of every numeric metric over vehicles."""
    out: dict[str, dict[str, Any]] = {}
    for key in METRIC_KEYS:
        values = [m.get(key) for m in per_vehicle]
        if key in ("exit_status", "fault_rotor", "detected_rotor", "false_alarm"):  # labels, counted elsewhere
            continue
        if values and isinstance(values[0], list):
            for r in range(len(values[0])):
                out[f"{key}[m{r + 1}]"] = _summary([v[r] for v in values])
        else:
            out[key] = _summary(values)
    return out


def diagnosis_summary(per_vehicle: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """What the residual diagnoser did over the vehicles.

    Returns: faults (vehicles with a fault injected), detected (the injected rotor detected, no
    false alarm), undetected (faults not detected: losses below ``diagnoser.min_loss``, or runs
    that ended first), false_alarms (vehicles whose detection named another rotor or came before
    the injection, faulty or not), latency_s (min / median / p95 / max of the detection latency, s).
    """
    faults = [m for m in per_vehicle if m.get("fault_rotor")]
    detected = [m for m in faults if m.get("detected_rotor") == m.get("fault_rotor") and not m.get("false_alarm")]
    return {
        "faults": len(faults),
        "detected": len(detected),
        "undetected": sum(1 for m in faults if not m.get("detected_rotor")),
        "false_alarms": sum(1 for m in per_vehicle if m.get("false_alarm")),
        "latency_s": _summary([m.get("diagnoser_latency_s") for m in per_vehicle]),
    }


def run_sweep(params_file: str, vehicles: int, variations: Sequence[Variation], seed: int = 0,
              overrides: dict | None = None, duration: float | None = None, batch: int | None = None,
              engine: str | None = None) -> dict[str, Any]:
    """Run the sweep; returns the report (the --json content). ``batch`` bounds the vehicles per
    simulate call (memory: the histories of a call take ≈ 0.3 kB per vehicle and control period)."""
    if vehicles < 1:
        raise SweepError(f"--vehicles: need at least 1, got {vehicles}")
    scenario = Scenario.from_file(params_file, overrides)
    chosen = scenario_engine(scenario, engine)
    x0, fault, drawn = _draws(scenario, variations, vehicles, seed)
    batch = vehicles if batch is None else max(1, int(batch))
    per_vehicle: list[dict[str, Any]] = []
    wall = 0.0
    simulated = 0.0
    for start in range(0, vehicles, batch):
        sl = slice(start, min(start + batch, vehicles))
        size = sl.stop - sl.start
        begin = time.perf_counter()
        result = simulate(scenario, size=size, initial_states=x0[sl], duration=duration, engine=chosen,
                          **{name: values[sl] for name, values in fault.items()})
        wall += time.perf_counter() - begin
        simulated += size * float(result.time[-1])
        per_vehicle += [result_metrics(result, i) for i in range(size)]
        del result
    for i, metrics in enumerate(per_vehicle):
        metrics["drawn"] = {key: np.asarray(values[i]).tolist() for key, values in drawn.items()}
    return {
        "params": str(params_file),
        "vehicles": vehicles,
        "seed": seed,
        "vary": {v.key: v.text for v in variations},
        "set": dict(overrides or {}),
        "engine": chosen,
        "announce": announce_mode(scenario),
        "duration_s": float(scenario.duration if duration is None else duration),
        "wall_time_s": wall,
        "simulated_vehicle_seconds": simulated,
        "vehicle_seconds_per_second": simulated / wall if wall > 0 else None,
        "exit_status": dict(Counter(m["exit_status"] for m in per_vehicle)),
        "distribution": summarize(per_vehicle),
        "diagnosis": diagnosis_summary(per_vehicle),
        "per_vehicle": per_vehicle,
    }


def format_report(report: dict[str, Any]) -> str:
    def num(v):
        return "—" if v is None else f"{v:.4g}"

    lines = [f"ftquad sweep: {report['params']}, {report['vehicles']} vehicles, seed {report['seed']}, "
             f"engine {report['engine']}"]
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
                                     epilog="Variations: ±D offset, A:B uniform, a,b,c choice. Variable keys: "
                                     + ", ".join(VARIABLE_KEYS))
    parser.add_argument("params", help="ROS 2 params file, e.g. config/midflight_fault.yaml")
    parser.add_argument("--vehicles", type=int, default=256, help="number of vehicles (default 256)")
    parser.add_argument("--vary", action="append", default=[], metavar="KEY=SPEC",
                        help="vary a quantity per vehicle, e.g. initial.position=±0.5, fault.time=5:15 (repeatable)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a parameter for every vehicle, e.g. sim.duration=20 (repeatable)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    parser.add_argument("--duration", type=float, default=None, help="simulated time per vehicle, s (default: file)")
    parser.add_argument("--batch", type=int, default=None,
                        help="vehicles per headless call (default: all in one; ≈ 0.3 kB per vehicle and period)")
    parser.add_argument("--engine", choices=("compiled", "numpy"), default=None,
                        help="headless engine (default: sim.engine, compiled when numba imports)")
    parser.add_argument("--json", default=None, help="write the report (with every vehicle's metrics) to this file")
    args = parser.parse_args(argv)
    try:
        variations = [parse_variation(item) for item in args.vary]
        if args.json:
            check_file(args.json, "report file")  # before the sweep, not after it
        report = run_sweep(args.params, args.vehicles, variations, args.seed, parse_overrides(args.set),
                           args.duration, args.batch, args.engine)
    except (ScenarioError, SweepError, EngineError, ValueError, OutputError) as exc:
        return fail(str(exc))
    print(format_report(report))
    if args.json:
        try:
            write_text(args.json, json.dumps(report, indent=1) + "\n", "report file")
        except OutputError as exc:
            return fail(str(exc))
        print(f"  wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
