"""The figures that matter for a run: transversal error, speed, yaw rate, rotor thrusts, switch,
and what the residual diagnoser detected (rotor, time, latency, false alarm)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["run_metrics", "format_metrics_table", "METRIC_KEYS"]

METRIC_KEYS = (
    "exit_status",
    "duration_s",
    "transversal_error_final_m",
    "transversal_error_max_last_third_m",
    "transversal_error_max_after_fault_m",
    "speed_mean_last_third_mps",
    "speed_error_rms_last_third_mps",
    "yaw_rate_max_abs_radps",
    "yaw_rate_final_radps",
    "yaw_rate_expected_hover_radps",
    "rotor_thrust_min_N",
    "rotor_thrust_max_N",
    "saturated_fraction",
    "fault_rotor",
    "fault_time_s",
    "switch_time_s",
    "detection_latency_s",
    "detected_rotor",
    "detection_time_s",
    "diagnoser_latency_s",
    "false_alarm",
)


def _none_if_nan(value: float) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def run_metrics(
    time: np.ndarray,
    distance: np.ndarray,
    speed: np.ndarray,
    yaw_rate: np.ndarray,
    rotor_thrust: np.ndarray,
    saturated: np.ndarray,
    desired_speed: np.ndarray,
    exit_status: str,
    fault_rotor: int,
    fault_time: float,
    switch_time: float,
    expected_yaw_rate: float,
    detected_rotor: int = 0,
    detection_time: float | None = None,
    false_alarm: bool | None = None,
) -> dict[str, Any]:
    """Metrics of one vehicle's run from its histories (all (T,) or (T, 4) arrays).

    ``transversal_error_max_after_fault_m`` is the largest transversal error from the fault time on
    (the post-failure excursion; None without a fault).

    "Last third" is the final third of the run's duration; speed error is against the desired
    speed at the same samples. ``detection_latency_s`` is the time from the fault to the switch of
    law (s; what the controller experienced, whatever announced the fault);
    ``diagnoser_latency_s`` the time from the fault to the residual diagnoser's detection (s; None
    when nothing was detected or the detection was a false alarm). ``detected_rotor`` (0: none),
    ``detection_time`` (s, None or NaN: none) and ``false_alarm`` (None: unknown, e.g. a bag without
    the fault status) are the diagnoser's result.
    """
    t_end = float(time[-1])
    start_last = time[0] + (t_end - time[0]) * 2.0 / 3.0
    # Tolerance: times rebuilt from nanosecond stamps (a bag) differ from the runner's by ulps.
    last = time >= start_last - 1e-9 * (1.0 + abs(start_last))
    if not np.any(last):
        last = np.ones_like(time, dtype=bool)
    speed_err = speed[last] - desired_speed[last]
    after_fault = None
    if fault_rotor and fault_time is not None and np.isfinite(fault_time):
        since = time >= fault_time - 1e-9 * (1.0 + abs(fault_time))
        after_fault = float(np.max(distance[since])) if np.any(since) else None
    return {
        "exit_status": exit_status,
        "duration_s": t_end,
        "transversal_error_final_m": float(distance[-1]),
        "transversal_error_max_last_third_m": float(np.max(distance[last])),
        "transversal_error_max_after_fault_m": after_fault,
        "speed_mean_last_third_mps": float(np.mean(speed[last])),
        "speed_error_rms_last_third_mps": float(np.sqrt(np.mean(speed_err**2))),
        "yaw_rate_max_abs_radps": float(np.max(np.abs(yaw_rate))),
        "yaw_rate_final_radps": float(yaw_rate[-1]),
        "yaw_rate_expected_hover_radps": float(expected_yaw_rate),
        "rotor_thrust_min_N": [float(v) for v in np.min(rotor_thrust, axis=0)],
        "rotor_thrust_max_N": [float(v) for v in np.max(rotor_thrust, axis=0)],
        "saturated_fraction": float(np.mean(saturated)),
        "fault_rotor": int(fault_rotor),
        "fault_time_s": _none_if_nan(fault_time),
        "switch_time_s": _none_if_nan(switch_time),
        "detection_latency_s": _none_if_nan(switch_time - fault_time)
        if fault_time is not None and switch_time is not None
        else None,
        "detected_rotor": int(detected_rotor),
        "detection_time_s": _none_if_nan(detection_time),
        "diagnoser_latency_s": _none_if_nan(detection_time - fault_time)
        if detection_time is not None and fault_time is not None and not false_alarm
        else None,
        "false_alarm": None if false_alarm is None else bool(false_alarm),
    }


def format_metrics_table(metrics: dict[str, Any], title: str = "") -> str:
    """A two-column text table of the metrics, units in the key names."""
    rows = []
    for key in METRIC_KEYS:
        if key not in metrics:
            continue
        value = metrics[key]
        if isinstance(value, list):
            text = "[" + ", ".join(f"{v:.3f}" for v in value) + "]"
        elif isinstance(value, float):
            text = f"{value:.6g}"
        elif value is None:
            text = "—"
        else:
            text = str(value)
        rows.append((key, text))
    width = max(len(k) for k, _ in rows)
    lines = [title] if title else []
    lines += [f"  {k.ljust(width)}  {v}" for k, v in rows]
    return "\n".join(lines)
