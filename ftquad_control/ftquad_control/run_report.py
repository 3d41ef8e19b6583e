"""Metrics of a headless :class:`~ftquad_control.headless.RunResult`."""

from __future__ import annotations

from typing import Any

from .headless import RunResult
from .metrics import run_metrics

__all__ = ["result_metrics", "expected_hover_yaw_rate"]


def expected_hover_yaw_rate(scenario) -> float:
    """d m g / k_r, rad/s: the yaw rate at which rotational drag balances the three rotors' yaw torque."""
    v = scenario.vehicle
    return v.drag_thrust_ratio * v.hover_thrust / v.rotational_drag if v.rotational_drag > 0 else float("inf")


def result_metrics(result: RunResult, vehicle: int = 0) -> dict[str, Any]:
    """The metrics of one vehicle of a headless run."""
    i = vehicle
    desired = result.scenario.speed.derivatives(result.arc_length[:, i])[0]
    return run_metrics(
        time=result.time,
        distance=result.distance[:, i],
        speed=result.speed[:, i],
        yaw_rate=result.yaw_rate[:, i],
        rotor_thrust=result.rotor_thrust[:, i],
        saturated=result.saturated[:, i],
        desired_speed=desired,
        exit_status=result.end[i].label,
        fault_rotor=int(result.fault_rotor[i]),
        fault_time=float(result.fault_time[i]),
        switch_time=float(result.switch_time[i]),
        expected_yaw_rate=expected_hover_yaw_rate(result.scenario),
    )
