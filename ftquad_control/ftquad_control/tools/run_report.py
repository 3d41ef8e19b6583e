"""Metrics and figures of a headless :class:`~ftquad_control.headless.RunResult`."""

from __future__ import annotations

from pathlib import Path as FilePath
from typing import Any

import numpy as np

from ftquad_control.geometry.paths import Path
from ftquad_control.headless import RunResult

from .figures import FigureData, write_figures
from .metrics import metrics_from_accumulator, run_metrics

__all__ = ["result_metrics", "expected_hover_yaw_rate", "path_samples", "result_figures"]


def expected_hover_yaw_rate(scenario, vehicle=None) -> float:
    """d m g / k_r, rad/s: the yaw rate at which rotational drag balances the three rotors' yaw torque,
    of the plant (``vehicle``: a VehicleParams, default the scenario's plant model)."""
    v = scenario.plant_vehicle if vehicle is None else vehicle
    return v.drag_thrust_ratio * v.hover_thrust / v.rotational_drag if v.rotational_drag > 0 else float("inf")


def result_metrics(result: RunResult, vehicle: int = 0) -> dict[str, Any]:
    """The metrics of one vehicle of a headless run: its streaming accumulator when the run has one
    (every :func:`~ftquad_control.headless.simulate` run), else computed from its histories; the same
    numbers either way (:mod:`ftquad_control.tools.metrics`)."""
    i = vehicle
    events = {
        "exit_status": result.end[i].label,
        "fault_rotor": int(result.fault_rotor[i]),
        "fault_time": float(result.fault_time[i]),
        "switch_time": float(result.switch_time[i]),
        "expected_yaw_rate": expected_hover_yaw_rate(result.scenario, result.plant_vehicle(i)),
        "detected_rotor": int(result.detected_rotor[i]),
        "detection_time": float(result.detection_time[i]),
        "false_alarm": bool(result.false_alarm[i]),
    }
    if result.metrics_accumulator is not None:
        return metrics_from_accumulator(result.metrics_accumulator[i], **events)
    rows = result.vehicle_rows(i)  # its own run, whatever the other vehicles of the batch did
    desired = result.scenario.speed.derivatives(result.arc_length[rows, i])[0]
    return run_metrics(
        time=result.time[rows],
        distance=result.distance[rows, i],
        speed=result.speed[rows, i],
        yaw_rate=result.yaw_rate[rows, i],
        rotor_thrust=result.rotor_thrust[rows, i],
        saturated=result.saturated[rows, i],
        desired_speed=desired,
        scheduled_duration=float(result.time[-1]),
        true_distance=None if result.true_distance is None else result.true_distance[rows, i],
        **events,
    )


def path_samples(path: Path, lam: np.ndarray, margin: float = 0.5, count: int = 800) -> np.ndarray:
    """Points of the desired curve covering the flown stretch (the whole curve if closed), (count, 3)."""
    if path.closed:
        grid = np.linspace(0.0, path.period, count)
    else:
        finite = lam[np.isfinite(lam)]
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else path.lambda_range
        span = max(hi - lo, 1e-3)
        grid = np.linspace(lo - margin * span * 0.1, hi + margin * span * 0.1, count)
    return path.sample(grid)


def result_figures(result: RunResult, out_dir: str | FilePath, vehicle: int = 0) -> list[FilePath]:
    """Figs. 1–3 and the extra plots of one vehicle as PNG files in out_dir (created if needed).

    :raises OutputError: the folder cannot be created or a file in it cannot be written
    """
    i = vehicle
    sc = result.scenario
    data = FigureData(
        time=result.time,
        position=result.state[:, i, 6:9],
        speed=result.speed[:, i],
        desired_speed=sc.speed.derivatives(result.arc_length[:, i])[0],
        yaw_rate=result.yaw_rate[:, i],
        distance=result.distance[:, i],
        rotor_thrust=result.rotor_thrust[:, i],
        mode=result.mode[:, i],
        path_points=path_samples(sc.path, result.lam[:, i]),
        fault_time=float(result.fault_time[i]),
        switch_time=float(result.switch_time[i]),
        expected_yaw_rate=expected_hover_yaw_rate(sc),
        thrust_limits=(sc.rotors.thrust_min, sc.rotors.thrust_max) if sc.rotors.bounded else None,
        title=f"({sc.name})",
    )
    return write_figures(data, out_dir)
