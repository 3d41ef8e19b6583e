"""``ftquad_analyze``: the metrics and the paper's Figs. 1–3 (plus the extra plots) from a bag.

    ftquad_analyze runs/bags/paper [--out DIR] [--json FILE] [--params FILE] [--no-figures]

What comes from where (topics of the ftquad contract):

- time, transversal error, speed along the path, arc length, λ, yaw rate, mode, saturation:
  ``/ftquad/controller_status`` (one sample per command; safe-hold commands are left out, and a
  stamp is counted once, as the scenario runner does);
- position: ``/ftquad/ground_truth/odom`` (or ``/ftquad/true_state``, ``/ftquad/odom``,
  ``/ftquad/state``, the first the bag has), sample at or before each controller stamp;
- rotor thrusts: ``/ftquad/rotor_thrust`` (applied; else ``/ftquad/rotor_cmd``);
- fault rotor and time: ``/ftquad/fault_status``; switch time: the first command of a
  three-rotor law; exit status: the last ``/ftquad/sim_status``;
- desired speed, expected hover yaw rate and the desired curve need the scenario: from
  ``--params``, else from the params files stored in the bag (the recorder's ``params_files``
  attachments, or ``ros_parameters.yaml``); without one the desired speed is NaN and Fig. 1
  draws the recorded ``/ftquad/path``.

Exit status: 0 (analysed), 2 (the bag or the params cannot be used; the message says why).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import tempfile
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from .cli_common import fail, parse_overrides

__all__ = ["main", "analyze_bag", "BagAnalysis", "AnalysisError"]

STATUS_TOPIC = "/ftquad/controller_status"
POSITION_TOPICS = ("/ftquad/ground_truth/odom", "/ftquad/true_state", "/ftquad/odom", "/ftquad/state")
THRUST_TOPICS = ("/ftquad/rotor_thrust", "/ftquad/rotor_cmd")
FAULT_TOPIC = "/ftquad/fault_status"
SIM_TOPIC = "/ftquad/sim_status"
PATH_TOPIC = "/ftquad/path"


class AnalysisError(ValueError):
    """A bag that does not hold what the analysis needs; the message says what is missing."""


class BagAnalysis:
    """The arrays, metrics and provenance of one analysed bag."""

    def __init__(self, figure_data, metrics: dict[str, Any], notes: list[str], sources: dict[str, str]) -> None:
        self.figure_data = figure_data
        self.metrics = metrics
        self.notes = notes
        self.sources = sources


def _stamp_ns(topic) -> np.ndarray:
    return topic["header.stamp.sec"].astype(np.int64) * 1_000_000_000 + topic["header.stamp.nanosec"]


def _hold(times: np.ndarray, source_times: np.ndarray, values: np.ndarray) -> np.ndarray:
    """values (source sample at or before each time; the first sample before the source starts)."""
    order = np.argsort(source_times, kind="stable")
    st, sv = source_times[order], values[order]
    idx = np.clip(np.searchsorted(st, times, side="right") - 1, 0, len(st) - 1)
    return sv[idx]


def _stamped(topic) -> bool:
    return "header.stamp.sec" in topic and topic["header.stamp.sec"].dtype != object


def _missing_topics(bag) -> list[str]:
    """The ftquad topics (or groups of alternatives) the analysis reads that have no message in the bag."""
    groups = [(STATUS_TOPIC,), POSITION_TOPICS, THRUST_TOPICS, (FAULT_TOPIC,), (SIM_TOPIC,), (PATH_TOPIC,)]
    return [" or ".join(group) for group in groups
            if not any(name in bag and bag[name].count for name in group)]


def _check_status_topic(bag) -> None:
    """Raise AnalysisError unless the bag has a decoded ``/ftquad/controller_status``, naming what is wrong."""
    if STATUS_TOPIC not in bag or bag[STATUS_TOPIC].count == 0:
        topics = ", ".join(f"{name} ({bag[name].type or 'no type'})" for name in bag) or "none"
        raise AnalysisError(f"bag {bag.path} has no {STATUS_TOPIC} messages, so it is not a recording of an "
                            f"ftquad run; ftquad topics missing: {'; '.join(_missing_topics(bag))} "
                            f"(topics in the bag: {topics})")
    status = bag[STATUS_TOPIC]
    if status.type.replace("/msg/", "/") != "diagnostic_msgs/DiagnosticArray":
        raise AnalysisError(f"bag {bag.path}: {STATUS_TOPIC} has type {status.type or 'none'}, not "
                            "diagnostic_msgs/msg/DiagnosticArray, so it is not a recording of an ftquad run")
    if not _stamped(status):
        why = "; ".join(w for w in bag.warnings if STATUS_TOPIC in w) or "no header stamps"
        raise AnalysisError(f"bag {bag.path}: {STATUS_TOPIC} cannot be read ({why})")


def _column(topic, key: str, n: int, default: float = np.nan) -> np.ndarray:
    if key in topic:
        arr = topic[key]
        if arr.dtype != object:
            return arr
    return np.full(n, default)


def _scenario_from_bag(bag_path: FilePath, overrides: dict):
    """(scenario, source) from the params files stored in the bag, or (None, reason)."""
    from ftquad_msgs_py.bag.reader import BagReader

    from ftquad_control.scenario import Scenario, ScenarioError

    attachments = [a for a in BagReader(bag_path).attachments() if a.name.endswith((".yaml", ".yml"))]
    # explicit params files first, then the parameters the recorder was given
    attachments.sort(key=lambda a: a.name == "ros_parameters.yaml")
    problems = []
    for attachment in attachments:
        with tempfile.TemporaryDirectory() as tmp:
            path = FilePath(tmp) / attachment.name
            path.write_bytes(attachment.data)
            try:
                scenario = Scenario.from_file(path, overrides)
            except ScenarioError as exc:
                problems.append(f"{attachment.name}: {exc}")
                continue
        return scenario, f"bag attachment {attachment.name}"
    if problems:
        return None, "; ".join(problems)
    return None, "no params file stored in the bag"


def analyze_bag(bag_path: str | FilePath, params: str | None = None, overrides: dict | None = None) -> BagAnalysis:
    """Load a bag of an ftquad run and compute the figure data and metrics.

    :raises BagError: missing or corrupt bag; AnalysisError: not an ftquad run;
        ScenarioError: bad ``params`` file
    """
    from ftquad_msgs_py.bag.loader import load_bag

    from ftquad_control.scenario import Scenario

    from .figures import FigureData
    from .metrics import run_metrics
    from .run_report import expected_hover_yaw_rate, path_samples

    bag = load_bag(bag_path)
    notes = list(bag.warnings)
    sources: dict[str, str] = {}
    _check_status_topic(bag)
    status = bag[STATUS_TOPIC]
    stamps = _stamp_ns(status)
    keep = np.ones(status.count, dtype=bool)
    if "holding" in status and status["holding"].dtype == bool:
        keep &= ~status["holding"]
    _, first = np.unique(stamps, return_index=True)
    unique = np.zeros(status.count, dtype=bool)
    unique[first] = True
    keep &= unique
    if not np.any(keep):
        raise AnalysisError(f"{STATUS_TOPIC}: every command in the bag is a safe hold; nothing to analyse")
    order = np.argsort(stamps[keep], kind="stable")

    def col(key: str, default: float = np.nan) -> np.ndarray:
        return _column(status, key, status.count, default)[keep][order]

    t_ns = stamps[keep][order]
    time_s = t_ns * 1e-9
    n = len(time_s)
    distance, speed, yaw_rate = col("transversal_error"), col("speed"), col("yaw_rate")
    arc_length, lam = col("arc_length"), col("lam")
    mode = col("mode", 0).astype(int)
    saturated = status["saturated"][keep][order] if "saturated" in status and \
        status["saturated"].dtype == bool else np.zeros(n, dtype=bool)
    sources["controller"] = STATUS_TOPIC

    position = np.full((n, 3), np.nan)
    for name in POSITION_TOPICS:
        if name in bag and bag[name].count and _stamped(bag[name]):
            topic = bag[name]
            if "position" in topic and topic["position"].dtype != object:
                values = topic["position"]
            elif all(f"position.{c}" in topic for c in "xyz"):
                values = np.stack([topic[f"position.{c}"] for c in "xyz"], axis=1)
            else:
                continue
            position = _hold(t_ns, _stamp_ns(topic), values)
            sources["position"] = name
            break
    else:
        notes.append(f"no position topic ({', '.join(POSITION_TOPICS)}): Fig. 1 has no flown path")

    thrust = np.full((n, 4), np.nan)
    for name in THRUST_TOPICS:
        if name in bag and bag[name].count and _stamped(bag[name]):
            topic = bag[name]
            if all(f"effort.m{i}" in topic for i in range(1, 5)):
                values = np.stack([topic[f"effort.m{i}"] for i in range(1, 5)], axis=1)
                thrust = _hold(t_ns, _stamp_ns(topic), values)
                sources["rotor_thrust"] = name
                break
    else:
        notes.append(f"no rotor thrusts ({', '.join(THRUST_TOPICS)})")

    fault_rotor, fault_time = 0, math.nan
    detected_rotor, detected_time, false_alarm = 0, math.nan, None
    if FAULT_TOPIC in bag and bag[FAULT_TOPIC].count:
        fs = bag[FAULT_TOPIC]
        if "injected_rotor" in fs and fs["injected_rotor"].dtype != object:
            fault_rotor = int(fs["injected_rotor"][-1])
        if "injected_time" in fs and fs["injected_time"].dtype != object:
            fault_time = float(fs["injected_time"][-1])
        # The diagnoser's result, as the runner reports it (the latched status's last word).
        if "detected_rotor" in fs and fs["detected_rotor"].dtype != object:
            detected_rotor = int(fs["detected_rotor"][-1])
        if "detected_time" in fs and fs["detected_time"].dtype != object:
            detected_time = float(fs["detected_time"][-1])
        if "false_alarms" in fs and fs["false_alarms"].dtype != object:
            false_alarm = bool(fs["false_alarms"][-1])
    switched = np.flatnonzero(mode != 0)
    switch_time = float(time_s[switched[0]]) if switched.size else math.nan

    exit_status = "not ended (no final /ftquad/sim_status)"
    if SIM_TOPIC in bag and bag[SIM_TOPIC].count and "state" in bag[SIM_TOPIC]:
        sim = bag[SIM_TOPIC]
        ended = np.flatnonzero(sim["state"] == "ended")
        if ended.size and "reason" in sim:
            exit_status = str(sim["reason"][ended[-1]]) or "ended"
    if bag.truncated:
        exit_status += " (recording cut short)"

    scenario, scenario_source = None, ""
    if params:
        scenario = Scenario.from_file(params, overrides)
        scenario_source = f"params file {params}"
    else:
        scenario, scenario_source = _scenario_from_bag(bag.path, overrides or {})
    if scenario is not None:
        desired_speed = scenario.speed.derivatives(arc_length)[0]
        expected = expected_hover_yaw_rate(scenario)
        curve = path_samples(scenario.path, lam)
        sources["scenario"] = scenario_source
        title = f"({scenario.name})"
    else:
        notes.append(f"scenario unknown ({scenario_source}): desired speed and expected yaw rate are NaN; "
                     "pass --params FILE")
        desired_speed = np.full(n, np.nan)
        expected = math.nan
        curve = np.empty((0, 3))
        title = f"({bag.path.name})"
    if (scenario is None or not np.isfinite(lam).any()) and PATH_TOPIC in bag and "points" in bag[PATH_TOPIC]:
        points = bag[PATH_TOPIC]["points"][-1]
        curve = np.asarray(points, dtype=float).reshape(-1, 3)
        sources["path"] = PATH_TOPIC

    metrics = run_metrics(
        time=time_s, distance=distance, speed=speed, yaw_rate=yaw_rate, rotor_thrust=thrust,
        saturated=saturated, desired_speed=desired_speed, exit_status=exit_status, fault_rotor=fault_rotor,
        fault_time=fault_time, switch_time=switch_time, expected_yaw_rate=expected, detected_rotor=detected_rotor,
        detection_time=detected_time, false_alarm=false_alarm)
    metrics["bag_messages"] = bag.messages
    metrics["bag_truncated"] = bag.truncated
    data = FigureData(
        time=time_s, position=position, speed=speed, desired_speed=desired_speed, yaw_rate=yaw_rate,
        distance=distance, rotor_thrust=thrust, mode=mode, path_points=curve,
        fault_time=fault_time if math.isfinite(fault_time) else None,
        switch_time=switch_time if math.isfinite(switch_time) else None,
        expected_yaw_rate=expected if math.isfinite(expected) else None, title=title)
    return BagAnalysis(data, metrics, notes, sources)


def _json_value(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return _json_value(value.item())
    if isinstance(value, list):
        return [_json_value(v) for v in value]
    return value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ftquad_analyze", description=__doc__.split("\n\n")[0])
    parser.add_argument("bag", help="bag directory (metadata.yaml + .mcap), or one .mcap file")
    parser.add_argument("--out", default=None, help="folder for the PNG figures (default: <bag>_analysis)")
    parser.add_argument("--json", default=None, help="write the metrics as JSON to this file")
    parser.add_argument("--params", default=None,
                        help="the run's params file (default: the one stored in the bag, if any)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scenario parameter (with --params or the stored one)")
    parser.add_argument("--no-figures", action="store_true", help="metrics only")
    args = parser.parse_args(argv)
    # The bag reader's and loader's warnings come back as notes (printed below) or in the error:
    # not also on stderr through logging's last-resort handler.
    sim_log = logging.getLogger("ftquad_msgs_py.bag")
    if not any(isinstance(h, logging.NullHandler) for h in sim_log.handlers):
        sim_log.addHandler(logging.NullHandler())

    from ftquad_msgs_py.bag.loader import BagError

    from ftquad_control.scenario import ScenarioError

    from .figures import write_figures
    from .metrics import format_metrics_table
    from .output_paths import OutputError, check_file, check_folder, write_text

    figures: list[FilePath] = []
    out = FilePath(args.out) if args.out else FilePath(str(FilePath(args.bag).resolve()).rstrip("/") + "_analysis")
    try:
        overrides = parse_overrides(args.set)
        # Outputs first (the checks leave nothing behind): no analysis for nothing, no half-written results.
        if not args.no_figures:
            check_folder(out, "figure folder")
        if args.json:
            check_file(args.json, "metrics file")
        analysis = analyze_bag(args.bag, params=args.params, overrides=overrides)
    except (BagError, AnalysisError, ScenarioError, ValueError, OutputError) as exc:
        return fail(str(exc))
    try:
        if not args.no_figures:
            figures = write_figures(analysis.figure_data, out)
        if args.json:
            payload = {k: _json_value(v) for k, v in analysis.metrics.items()}
            payload["sources"] = analysis.sources
            payload["notes"] = analysis.notes
            payload["figures"] = [str(p) for p in figures]
            write_text(args.json, json.dumps(payload, indent=2) + "\n", "metrics file")
    except OutputError as exc:
        return fail(str(exc))
    except OSError as exc:
        return fail(f"cannot write output: {exc}")
    print(format_metrics_table(analysis.metrics, title=f"ftquad bag analysis: {args.bag}"))
    print(f"  {'bag_messages'.ljust(36)}{analysis.metrics['bag_messages']}")
    for what, source in analysis.sources.items():
        print(f"  {('source: ' + what).ljust(36)}{source}")
    for note in analysis.notes:
        print(f"  note: {note}")
    for p in figures:
        print(f"  wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
