"""The figures that matter for a run: transversal error, speed, yaw rate, rotor thrusts, switch,
and what the residual diagnoser detected (rotor, time, latency, false alarm)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["run_metrics", "metrics_from_accumulator", "accumulate_history", "new_accumulator", "window_threshold",
           "fault_threshold", "accumulate_period", "format_metrics_table", "METRIC_KEYS", "ACC_SIZE"]

METRIC_KEYS = (
    "exit_status",
    "duration_s",
    "transversal_error_final_m",
    "transversal_error_max_last_third_m",
    "transversal_error_max_after_fault_m",
    "true_transversal_error_final_m",
    "true_transversal_error_max_last_third_m",
    "true_transversal_error_max_after_fault_m",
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


#: Accumulator columns of one vehicle's streaming metrics (:func:`metrics_from_accumulator`): row counts,
#: running maxima / minima and sums in the order the periods were flown. The numpy engine
#: (:func:`accumulate_period`), the compiled kernel
#: (:mod:`ftquad_control.compiled.metrics_kernel`) and :func:`run_metrics` (from histories) fill the same
#: columns with the same floating-point operations, so a vehicle's metrics do not depend on how they
#: were computed or on the other vehicles of its batch.
(ACC_ROWS, ACC_LAST_TIME, ACC_LAST_DISTANCE, ACC_LAST_YAW_RATE, ACC_MAX_ABS_YAW_RATE, ACC_WINDOW_ROWS,
 ACC_WINDOW_MAX_DISTANCE, ACC_WINDOW_SPEED_SUM, ACC_WINDOW_SQUARED_SPEED_ERROR_SUM, ACC_AFTER_FAULT_ROWS,
 ACC_AFTER_FAULT_MAX_DISTANCE, ACC_SATURATED_COUNT) = range(12)
ACC_THRUST_MIN = 12  # 4 rotors
ACC_THRUST_MAX = 16  # 4 rotors
#: The same three distance columns for the true transversal error (the plant's true state against the path;
#: NaN where the caller has no true state). Without sensor noise it is the law's distance itself.
ACC_TRUE_LAST_DISTANCE, ACC_TRUE_WINDOW_MAX_DISTANCE, ACC_TRUE_AFTER_FAULT_MAX_DISTANCE = 20, 21, 22
ACC_SIZE = 23


def new_accumulator(size: int) -> np.ndarray:
    """Empty accumulators of ``size`` vehicles, (size, ACC_SIZE): counts and sums 0, maxima −inf, minima +inf."""
    acc = np.zeros((size, ACC_SIZE))
    for col in (ACC_MAX_ABS_YAW_RATE, ACC_WINDOW_MAX_DISTANCE, ACC_AFTER_FAULT_MAX_DISTANCE,
                ACC_TRUE_WINDOW_MAX_DISTANCE, ACC_TRUE_AFTER_FAULT_MAX_DISTANCE):
        acc[:, col] = -np.inf
    acc[:, ACC_THRUST_MIN:ACC_THRUST_MIN + 4] = np.inf
    acc[:, ACC_THRUST_MAX:ACC_THRUST_MAX + 4] = -np.inf
    return acc


def window_threshold(end: float, start: float = 0.0) -> float:
    """Time from which a period is in the last third of a run from ``start`` to ``end`` (s), s.

    The tolerance: times rebuilt from nanosecond stamps (a bag) differ from the runner's by ulps.
    """
    first = start + (end - start) * 2.0 / 3.0
    return first - 1e-9 * (1.0 + abs(first))


def fault_threshold(fault_rotor: int, fault_time: float | None) -> float:
    """Time from which a period is after the fault, s (+inf without a fault: no period is)."""
    if not fault_rotor or fault_time is None or not np.isfinite(fault_time):
        return np.inf
    return fault_time - 1e-9 * (1.0 + abs(fault_time))


def _sequential_sum(values: np.ndarray) -> float:
    """0 + v0 + v1 + ... in that order (as the streaming accumulators add; np.sum is pairwise)."""
    return float(np.cumsum(np.concatenate(([0.0], values)))[-1])


def accumulate_history(time: np.ndarray, distance: np.ndarray, speed: np.ndarray, yaw_rate: np.ndarray,
                       rotor_thrust: np.ndarray, saturated: np.ndarray, desired_speed: np.ndarray,
                       window_from: float, fault_from: float, true_distance: np.ndarray | None = None) -> np.ndarray:
    """One vehicle's accumulator (ACC_SIZE,) from its histories, (T,) and (T, 4) arrays; ``window_from`` and
    ``fault_from`` (s) from :func:`window_threshold` and :func:`fault_threshold`; ``true_distance`` (T,) the
    true transversal error, m (None: unknown, the ``true_*`` metrics are None)."""
    acc = new_accumulator(1)[0]
    true_distance = np.full(len(time), np.nan) if true_distance is None else np.asarray(true_distance, dtype=float)
    acc[ACC_TRUE_LAST_DISTANCE] = true_distance[-1]
    acc[ACC_ROWS] = len(time)
    acc[ACC_LAST_TIME] = time[-1]
    acc[ACC_LAST_DISTANCE] = distance[-1]
    acc[ACC_LAST_YAW_RATE] = yaw_rate[-1]
    acc[ACC_MAX_ABS_YAW_RATE] = np.max(np.abs(yaw_rate))
    window = time >= window_from
    if np.any(window):
        error = speed[window] - desired_speed[window]
        acc[ACC_WINDOW_ROWS] = np.count_nonzero(window)
        acc[ACC_WINDOW_MAX_DISTANCE] = np.max(distance[window])
        acc[ACC_TRUE_WINDOW_MAX_DISTANCE] = np.max(true_distance[window])
        acc[ACC_WINDOW_SPEED_SUM] = _sequential_sum(speed[window])
        acc[ACC_WINDOW_SQUARED_SPEED_ERROR_SUM] = _sequential_sum(error * error)
    after = time >= fault_from
    if np.any(after):
        acc[ACC_AFTER_FAULT_ROWS] = np.count_nonzero(after)
        acc[ACC_AFTER_FAULT_MAX_DISTANCE] = np.max(distance[after])
        acc[ACC_TRUE_AFTER_FAULT_MAX_DISTANCE] = np.max(true_distance[after])
    acc[ACC_SATURATED_COUNT] = np.count_nonzero(saturated)
    acc[ACC_THRUST_MIN:ACC_THRUST_MIN + 4] = np.min(rotor_thrust, axis=0)
    acc[ACC_THRUST_MAX:ACC_THRUST_MAX + 4] = np.max(rotor_thrust, axis=0)
    return acc


def accumulate_period(acc: np.ndarray, vehicles: np.ndarray, t: float, distance: np.ndarray, speed: np.ndarray,
                      desired_speed: np.ndarray, yaw_rate: np.ndarray, rotor_thrust: np.ndarray,
                      saturated: np.ndarray, window_from: float, fault_from: np.ndarray,
                      true_distance: np.ndarray) -> None:
    """Add one period at time t (s) to the accumulators of the vehicles ``vehicles`` (indices), in place.

    acc: (N, ACC_SIZE); distance and true_distance (m; the law's and the true transversal error), speed,
    desired_speed (m/s), yaw_rate (rad/s): (N,); rotor_thrust
    (N, 4) applied thrusts, N; saturated (N, 4) bool; fault_from (N,) s (:func:`fault_threshold`). The
    operations per vehicle are those of the compiled kernel (ftquad_control.compiled.metrics_kernel).
    """
    if vehicles.size == 0:
        return
    a = acc[vehicles]
    d, s, y = distance[vehicles], speed[vehicles], yaw_rate[vehicles]
    dt = true_distance[vehicles]
    a[:, ACC_ROWS] += 1.0
    a[:, ACC_TRUE_LAST_DISTANCE] = dt
    a[:, ACC_LAST_TIME] = t
    a[:, ACC_LAST_DISTANCE] = d
    a[:, ACC_LAST_YAW_RATE] = y
    a[:, ACC_MAX_ABS_YAW_RATE] = np.maximum(a[:, ACC_MAX_ABS_YAW_RATE], np.abs(y))
    if t >= window_from:
        error = s - desired_speed[vehicles]
        a[:, ACC_WINDOW_ROWS] += 1.0
        a[:, ACC_WINDOW_MAX_DISTANCE] = np.maximum(a[:, ACC_WINDOW_MAX_DISTANCE], d)
        a[:, ACC_TRUE_WINDOW_MAX_DISTANCE] = np.maximum(a[:, ACC_TRUE_WINDOW_MAX_DISTANCE], dt)
        a[:, ACC_WINDOW_SPEED_SUM] += s
        a[:, ACC_WINDOW_SQUARED_SPEED_ERROR_SUM] += error * error
    after = t >= fault_from[vehicles]
    a[after, ACC_AFTER_FAULT_ROWS] += 1.0
    a[after, ACC_AFTER_FAULT_MAX_DISTANCE] = np.maximum(a[after, ACC_AFTER_FAULT_MAX_DISTANCE], d[after])
    a[after, ACC_TRUE_AFTER_FAULT_MAX_DISTANCE] = np.maximum(a[after, ACC_TRUE_AFTER_FAULT_MAX_DISTANCE], dt[after])
    thrust = rotor_thrust[vehicles]
    a[:, ACC_THRUST_MIN:ACC_THRUST_MIN + 4] = np.minimum(a[:, ACC_THRUST_MIN:ACC_THRUST_MIN + 4], thrust)
    a[:, ACC_THRUST_MAX:ACC_THRUST_MAX + 4] = np.maximum(a[:, ACC_THRUST_MAX:ACC_THRUST_MAX + 4], thrust)
    a[:, ACC_SATURATED_COUNT] += np.count_nonzero(saturated[vehicles], axis=1)
    acc[vehicles] = a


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
    scheduled_duration: float | None = None,
    true_distance: np.ndarray | None = None,
) -> dict[str, Any]:
    """Metrics of one vehicle's run from its histories (all (T,) or (T, 4) arrays, time from 0 s).

    ``scheduled_duration`` (s): the run's scheduled length from ``time[0]``, whose last third is the window
    of the ``*_last_third`` metrics; None: the run's own length (the same for a completed run).
    ``true_distance`` (T,): the true transversal error, m (None: unknown).
    See :func:`metrics_from_accumulator` for the metrics.
    """
    start = float(time[0])
    end = float(time[-1]) if scheduled_duration is None else start + float(scheduled_duration)
    acc = accumulate_history(time, distance, speed, yaw_rate, rotor_thrust, saturated, desired_speed,
                             window_threshold(end, start), fault_threshold(fault_rotor, fault_time), true_distance)
    return metrics_from_accumulator(acc, exit_status, fault_rotor, fault_time, switch_time, expected_yaw_rate,
                                    detected_rotor, detection_time, false_alarm)


def metrics_from_accumulator(
    acc: np.ndarray,
    exit_status: str,
    fault_rotor: int,
    fault_time: float,
    switch_time: float,
    expected_yaw_rate: float,
    detected_rotor: int = 0,
    detection_time: float | None = None,
    false_alarm: bool | None = None,
) -> dict[str, Any]:
    """The metrics of one vehicle from its accumulator (ACC_SIZE,) and its event times.

    ``duration_s`` is the vehicle's own flight (to the period its run ended). "Last third" is the
    final third of the run's *scheduled* duration (the same window for every vehicle of a sweep); a
    run that ended before it has no last-third metrics (None). Speed error is against the desired
    speed at the same samples. ``transversal_error_max_after_fault_m`` is the largest transversal
    error from the fault time on (the post-failure excursion; None without a fault). The ``transversal_error_*``
    metrics are the law's distance, at the state it measured; the ``true_transversal_error_*`` ones are the
    distance of the true state (equal without sensor noise; None where the true state is unknown).
    ``detection_latency_s`` is the time from the fault to the switch of law (s; what the controller
    experienced, whatever announced the fault); ``diagnoser_latency_s`` the time from the fault to
    the residual diagnoser's detection (s; None when nothing was detected or the detection was a
    false alarm). ``detected_rotor`` (0: none), ``detection_time`` (s, None or NaN: none) and
    ``false_alarm`` (None: unknown, e.g. a bag without the fault status) are the diagnoser's result.
    ``saturated_fraction``: clipped rotor commands over all commands of the flight.
    """
    rows, window_rows = acc[ACC_ROWS], acc[ACC_WINDOW_ROWS]
    in_window = window_rows > 0
    return {
        "exit_status": exit_status,
        "duration_s": float(acc[ACC_LAST_TIME]),
        "transversal_error_final_m": float(acc[ACC_LAST_DISTANCE]),
        "transversal_error_max_last_third_m": float(acc[ACC_WINDOW_MAX_DISTANCE]) if in_window else None,
        "transversal_error_max_after_fault_m":
            float(acc[ACC_AFTER_FAULT_MAX_DISTANCE]) if acc[ACC_AFTER_FAULT_ROWS] > 0 else None,
        "true_transversal_error_final_m": _none_if_nan(acc[ACC_TRUE_LAST_DISTANCE]),
        "true_transversal_error_max_last_third_m":
            _none_if_nan(acc[ACC_TRUE_WINDOW_MAX_DISTANCE]) if in_window else None,
        "true_transversal_error_max_after_fault_m":
            _none_if_nan(acc[ACC_TRUE_AFTER_FAULT_MAX_DISTANCE]) if acc[ACC_AFTER_FAULT_ROWS] > 0 else None,
        "speed_mean_last_third_mps": float(acc[ACC_WINDOW_SPEED_SUM] / window_rows) if in_window else None,
        "speed_error_rms_last_third_mps":
            float(math.sqrt(acc[ACC_WINDOW_SQUARED_SPEED_ERROR_SUM] / window_rows)) if in_window else None,
        "yaw_rate_max_abs_radps": float(acc[ACC_MAX_ABS_YAW_RATE]),
        "yaw_rate_final_radps": float(acc[ACC_LAST_YAW_RATE]),
        "yaw_rate_expected_hover_radps": float(expected_yaw_rate),
        "rotor_thrust_min_N": [float(v) for v in acc[ACC_THRUST_MIN:ACC_THRUST_MIN + 4]],
        "rotor_thrust_max_N": [float(v) for v in acc[ACC_THRUST_MAX:ACC_THRUST_MAX + 4]],
        "saturated_fraction": float(acc[ACC_SATURATED_COUNT] / (4.0 * rows)),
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
