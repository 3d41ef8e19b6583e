"""What the live 3D view shows, as arrays in world NED: the vehicle, its rotors, the thrust, the path.

Plain numpy, no ROS: the ``markers`` node (:mod:`ftquad_control.nodes.markers_node`) turns a
:class:`Scene` into a ``visualization_msgs/MarkerArray``. Rotor placement is the seed's eq. (2) in
FRD: M3 at +x, M1 at −x, M2 at +y, M4 at −y, at the arm length l from the centre of mass.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ftquad_sim.dynamics import rotation_matrix
from ftquad_sim.rotors import RotorParams
from ftquad_sim.vehicle import VehicleParams

from ftquad_control.geometry.paths import Path

__all__ = ["ROTOR_AXES", "THRUST_ARROW_AT_WEIGHT", "Scene", "thrust_full_scale", "thrust_fractions",
           "fraction_colour", "build_scene"]

#: Unit vectors from the centre of mass to rotors M1..M4 in the body frame (FRD), shape (4, 3).
ROTOR_AXES = np.array([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
#: Length of the commanded thrust arrow when τf = m g, m.
THRUST_ARROW_AT_WEIGHT = 0.5
#: Path samples drawn in the window around the closest point.
PATH_WINDOW_SAMPLES = 60


@dataclass(frozen=True)
class Scene:
    """One frame of the view, world NED.

    Attributes:
        position: (3,) centre of mass, m.
        rotation: (3, 3) body-to-world rotation.
        rotors: (4, 3) rotor centres M1..M4, m.
        fractions: (4,) applied thrust / full scale, clipped to [0, 1].
        failed_rotor: 1..4, or 0 when every rotor is healthy.
        thrust_tip: (3,) end of the commanded thrust arrow (starts at ``position``), m; None: no command yet.
        path_points: (n, 3) desired path around the closest point (n ≥ 2), m; None: no point is finite.
        closest_point: (3,) σ(λ*), m; None when not finite.
        lam: λ* (warm start of the next frame's projection); NaN when unknown.
    """

    position: np.ndarray
    rotation: np.ndarray
    rotors: np.ndarray
    fractions: np.ndarray
    failed_rotor: int
    thrust_tip: np.ndarray | None
    path_points: np.ndarray | None
    closest_point: np.ndarray | None
    lam: float


def thrust_full_scale(vehicle: VehicleParams, rotors: RotorParams) -> float:
    """Thrust shown as fraction 1, N: ``rotors.thrust_max`` when bounded, else m g / 2 (what each rotor
    next to a failed one carries in the three-rotor equilibrium)."""
    if np.isfinite(rotors.thrust_max):
        return float(rotors.thrust_max)
    return vehicle.hover_thrust / 2.0


def thrust_fractions(thrusts: np.ndarray, full_scale: float) -> np.ndarray:
    """(4,) applied thrusts, N, as fractions of ``full_scale`` in [0, 1] (negative and NaN: 0)."""
    fractions = np.asarray(thrusts, dtype=float) / full_scale
    return np.clip(np.nan_to_num(fractions, nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0)


def fraction_colour(fraction: float) -> tuple[float, float, float]:
    """RGB in [0, 1] for a thrust fraction: blue at 0, through green, red at 1."""
    f = float(np.clip(fraction, 0.0, 1.0))
    return (min(1.0, 2.0 * f), 1.0 - abs(2.0 * f - 1.0), min(1.0, 2.0 * (1.0 - f)))


def _path_window(path: Path, position: np.ndarray, lam_guess: float, half_length: float):
    lam = float(path.project(position[:, None], None if not np.isfinite(lam_guess) else np.array([lam_guess]))[0])
    if not np.isfinite(lam):
        return None, None, float("nan")
    closest = np.asarray(path.sample(np.array([lam])), dtype=float)[0]
    lam_arr = np.array([lam])
    tangent = np.stack(np.broadcast_arrays(lam_arr, *path.dsigma(lam_arr))[1:]).reshape(3)
    speed = float(np.linalg.norm(tangent))
    if not np.isfinite(speed) or speed <= 1e-9:
        return None, (closest if np.all(np.isfinite(closest)) else None), lam
    span = half_length / speed
    lo, hi = lam - span, lam + span
    if not path.closed:
        lo, hi = max(lo, path.lambda_range[0]), min(hi, path.lambda_range[1])
    points = np.asarray(path.sample(np.linspace(lo, hi, PATH_WINDOW_SAMPLES)), dtype=float)
    points = points[np.all(np.isfinite(points), axis=1)]
    return (points if len(points) >= 2 else None), (closest if np.all(np.isfinite(closest)) else None), lam


def build_scene(state: np.ndarray, applied_thrusts: np.ndarray, total_thrust_cmd: float | None, failed_rotor: int,
                vehicle: VehicleParams, full_scale: float, path: Path, half_window: float,
                lam_guess: float = float("nan")) -> Scene | None:
    """The frame for one state, or None when the state is not finite (nothing trustworthy to draw).

    Args:
        state: (12,) x = (φ, θ, ψ, p, q, r, x, y, z, ẋ, ẏ, ż), world NED / body FRD.
        applied_thrusts: (4,) thrust of M1..M4 actually applied, N.
        total_thrust_cmd: commanded τf, N (None: no command yet).
        failed_rotor: 1..4, 0 for none.
        vehicle: for the arm length and the weight (arrow scale).
        full_scale: thrust shown as fraction 1, N (:func:`thrust_full_scale`).
        path: the desired path. half_window: arc length drawn each side of the closest point, m.
        lam_guess: the previous frame's λ* (NaN: global search).
    """
    x = np.asarray(state, dtype=float)
    if x.shape != (12,) or not np.all(np.isfinite(x)):
        return None
    position = x[6:9].copy()
    R = rotation_matrix(x[0], x[1], x[2])
    rotors = position + vehicle.arm_length * ROTOR_AXES @ R.T
    tip = None
    if total_thrust_cmd is not None and np.isfinite(total_thrust_cmd):
        length = THRUST_ARROW_AT_WEIGHT * total_thrust_cmd / vehicle.hover_thrust
        tip = position + R @ np.array([0.0, 0.0, -length])  # thrust acts along −z_body
    points, closest, lam = _path_window(path, position, lam_guess, half_window)
    return Scene(position=position, rotation=R, rotors=rotors,
                 fractions=thrust_fractions(applied_thrusts, full_scale),
                 failed_rotor=int(failed_rotor) if failed_rotor in (1, 2, 3, 4) else 0,
                 thrust_tip=tip, path_points=points, closest_point=closest, lam=lam)
