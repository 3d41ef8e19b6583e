"""The seed's Figs. 1–3 and the extra plots, drawn from plain arrays (a live run or a bag).

Matplotlib with the Agg backend: no display needed. Every function writes one PNG and returns its
path; a folder or file that cannot be written raises :class:`~ftquad_control.tools.output_paths.OutputError`
naming it and the reason. Coordinates are plotted as recorded (world NED, z down); the 3-D plot inverts its z axis so
that "up" on the page is up in the world.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path as FilePath

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .output_paths import OutputError, make_folder  # noqa: E402

__all__ = ["FigureData", "write_figures"]


@dataclass
class FigureData:
    """What the figures need, for one vehicle.

    Attributes:
        time: (T,) s.
        position: (T, 3) world NED, m.
        speed: (T,) speed along the path dπ/dt, m/s.
        desired_speed: (T,) m/s.
        yaw_rate: (T,) ψ̇, rad/s.
        distance: (T,) transversal error, m.
        rotor_thrust: (T, 4) thrust each rotor applies, N.
        mode: (T,) 0 nominal, i three-rotor law for rotor i.
        path_points: (M, 3) samples of the desired curve, m.
        fault_time, switch_time: s or None.
        expected_yaw_rate: d m g / k_r, rad/s, or None.
        thrust_limits: (thrust_min, thrust_max) of the rotors, N, drawn on the thrust plot (None or
            ±inf: unbounded).
        title: scenario name.
    """

    time: np.ndarray
    position: np.ndarray
    speed: np.ndarray
    desired_speed: np.ndarray
    yaw_rate: np.ndarray
    distance: np.ndarray
    rotor_thrust: np.ndarray
    mode: np.ndarray
    path_points: np.ndarray
    fault_time: float | None = None
    switch_time: float | None = None
    expected_yaw_rate: float | None = None
    thrust_limits: tuple[float, float] | None = None
    title: str = ""


def _events(ax, data: FigureData) -> None:
    if data.fault_time is not None and np.isfinite(data.fault_time) and data.fault_time > data.time[0]:
        ax.axvline(data.fault_time, color="tab:red", ls=":", lw=1, label="fault injected")
    if data.switch_time is not None and np.isfinite(data.switch_time) and data.switch_time > data.time[0]:
        ax.axvline(data.switch_time, color="tab:purple", ls="--", lw=1, label="switch to three-rotor law")


def _save(fig, out_dir: FilePath, name: str) -> FilePath:
    path = out_dir / name
    try:
        fig.tight_layout()
        fig.savefig(path, dpi=110)
    except OSError as exc:
        raise OutputError(f"cannot write the figure {path}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
    return path


def fig1_path(data: FigureData, out_dir: FilePath) -> FilePath:
    fig = plt.figure(figsize=(7, 5.5))
    ax = fig.add_subplot(projection="3d")
    p, c = data.position, data.path_points
    ax.plot(c[:, 0], c[:, 1], c[:, 2], "k--", lw=1, label="desired path")
    ax.plot(p[:, 0], p[:, 1], p[:, 2], "b-", lw=2, label="flown")
    ax.scatter([p[0, 0]], [p[0, 1]], [p[0, 2]], color="k", s=30, label="start")
    ax.set_xlabel("x (m, north)")
    ax.set_ylabel("y (m, east)")
    ax.set_zlabel("z (m, down)")
    ax.invert_zaxis()
    ax.set_title(f"Fig. 1 — path followed {data.title}")
    ax.legend(loc="upper left")
    return _save(fig, out_dir, "fig1_path_3d.png")


def fig2_speed(data: FigureData, out_dir: FilePath) -> FilePath:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(data.time, data.speed, "b-", label="speed along the path dπ/dt")
    ax.plot(data.time, data.desired_speed, "k--", label="desired")
    _events(ax, data)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("m/s")
    ax.set_title(f"Fig. 2 — speed along the path {data.title}")
    ax.legend()
    ax.grid(alpha=0.3)
    return _save(fig, out_dir, "fig2_speed.png")


def fig3_yaw_rate(data: FigureData, out_dir: FilePath) -> FilePath:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(data.time, data.yaw_rate, "b-", label="yaw rate ψ̇ = μ̇1")
    if data.expected_yaw_rate is not None and np.isfinite(data.expected_yaw_rate):
        ax.axhline(data.expected_yaw_rate, color="gray", ls="--", label="d m g / k_r (hover balance)")
    _events(ax, data)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("rad/s")
    ax.set_title(f"Fig. 3 — yaw rate {data.title}")
    ax.legend()
    ax.grid(alpha=0.3)
    return _save(fig, out_dir, "fig3_yaw_rate.png")


def transversal_error(data: FigureData, out_dir: FilePath) -> FilePath:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.semilogy(data.time, np.maximum(data.distance, 1e-12), "b-")
    _events(ax, data)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("distance to the path (m)")
    ax.set_title(f"Transversal error {data.title}")
    ax.grid(alpha=0.3, which="both")
    return _save(fig, out_dir, "transversal_error.png")


def rotor_thrusts(data: FigureData, out_dir: FilePath) -> FilePath:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for i in range(4):
        ax.plot(data.time, data.rotor_thrust[:, i], label=f"M{i + 1}")
    for limit in data.thrust_limits or ():
        if np.isfinite(limit):
            ax.axhline(limit, color="k", linestyle="--", linewidth=0.8)
    _events(ax, data)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("rotor thrust (N)" + (" (dashed: limits)" if data.thrust_limits else ""))
    ax.set_title(f"Rotor thrusts {data.title}")
    ax.legend(ncol=4)
    ax.grid(alpha=0.3)
    return _save(fig, out_dir, "rotor_thrusts.png")


def mode_timeline(data: FigureData, out_dir: FilePath) -> FilePath:
    fig, ax = plt.subplots(figsize=(7, 2.2))
    ax.step(data.time, data.mode, where="post")
    _events(ax, data)
    ax.set_yticks([0, 1, 2, 3, 4], ["nominal", "M1 out", "M2 out", "M3 out", "M4 out"])
    ax.set_xlabel("t (s)")
    ax.set_title(f"Controller mode {data.title}")
    ax.grid(alpha=0.3)
    return _save(fig, out_dir, "mode_timeline.png")


def write_figures(data: FigureData, out_dir: str | FilePath) -> list[FilePath]:
    """All plots as PNG files in ``out_dir`` (created if needed).

    :raises OutputError: the folder cannot be created or a file in it cannot be written
    """
    out = make_folder(out_dir, "figure folder")
    return [
        fig1_path(data, out),
        fig2_speed(data, out),
        fig3_yaw_rate(data, out),
        transversal_error(data, out),
        rotor_thrusts(data, out),
        mode_timeline(data, out),
    ]
