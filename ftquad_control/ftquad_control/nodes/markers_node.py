"""``markers``: the live 3D view as ``visualization_msgs/MarkerArray`` on ``/ftquad/markers``.

An observer, never in the control loop: the plant, the fault manager and the follower run the same
with or without it, and the runner and the benchmarks do not start it (the launch file does, with
``markers:=true``, its default). It reads the ground-truth odometry, the applied rotor thrusts, the
commanded wrench and the latched fault status, and draws in ``odom_ned`` (so no TF is needed):

* ns ``body`` (sphere) and ``arms`` (lines from the centre of mass to each rotor);
* ns ``rotors``, ids 1..4: a disc per rotor in the body plane, coloured by its applied thrust as a
  fraction of ``rotors.thrust_max`` (m g / 2 when unbounded): blue 0, green ½, red 1;
* ns ``failed_rotor``: a red cross over the failed rotor (id 0) and its label (id 1), deleted when
  every rotor is healthy;
* ns ``thrust``: the commanded thrust vector along −z_body, 0.5 m long at τf = m g;
* ns ``path``: the desired path ± ``markers.path_window`` m of arc length around the vehicle's
  closest point; ns ``closest_point``: that point (id 0) and the transversal-error segment (id 1).

At most one MarkerArray per 1/``markers.rate`` s of odometry stamps (sim time; default 30 Hz), so
the cost is bounded whatever the plant's rate. Nothing non-finite is published: a non-finite state
draws nothing, and a marker with a non-finite number is left out. It declares the scenario's
parameters (for the vehicle, rotor limits and path) and its own ``markers.*``; ``markers.rate``
and ``markers.path_window`` can be changed at run time, and bad values are refused naming the
parameter and its range.

    ros2 run ftquad_control markers --ros-args --params-file config/paper.yaml
"""

from __future__ import annotations

import math
import sys

import numpy as np
from ftquad_msgs_py.param_schema import MARKER_PARAMS, NodeParameters, RosParameterError, declare_parameters
from ftquad_msgs_py.topics import VIEW_TOPICS, WORLD_FRAME
from geometry_msgs.msg import Point
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from ftquad_control.scenario import validate
from ftquad_control.view.scene import Scene, build_scene, fraction_colour, thrust_full_scale
from ftquad_msgs_py import TOPICS, FaultStatusRecord, run_node
from ftquad_msgs_py import converters as cv

__all__ = ["MarkersNode", "check_marker_settings", "marker_is_finite", "main"]

#: Accepted ranges of the node's own parameters (exclusive low end, inclusive high end).
_RANGES = {"markers.rate": (0.0, 1000.0), "markers.path_window": (0.0, 1000.0)}
_UNITS = {"markers.rate": "Hz", "markers.path_window": "m"}


def check_marker_settings(values: dict) -> dict[str, float]:
    """``markers.rate`` and ``markers.path_window`` as floats; RosParameterError names a bad one and its range."""
    out = {}
    for key, (lo, hi) in _RANGES.items():
        value = values.get(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise RosParameterError(f"{key}: expected a number in ({lo:g}, {hi:g}] {_UNITS[key]}, got {value!r}")
        value = float(value)
        if not (math.isfinite(value) and lo < value <= hi):
            raise RosParameterError(f"{key}: must be in ({lo:g}, {hi:g}] {_UNITS[key]}, got {value!r}")
        out[key] = value
    return out


def marker_is_finite(marker: Marker) -> bool:
    """Every number a viewer would read from ``marker`` is finite."""
    p, o, s = marker.pose.position, marker.pose.orientation, marker.scale
    numbers = [p.x, p.y, p.z, o.x, o.y, o.z, o.w, s.x, s.y, s.z]
    numbers += [v for q in marker.points for v in (q.x, q.y, q.z)]
    return all(math.isfinite(v) for v in numbers)


def _point(xyz) -> Point:
    return Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def _colour(r: float, g: float, b: float, a: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(a))


class MarkersNode(Node):
    """The visualization node. Raises RosParameterError for invalid parameters."""

    def __init__(self, **kwargs):
        super().__init__("markers", **kwargs)
        self.params = NodeParameters(self, validate)
        own = declare_parameters(self, MARKER_PARAMS)
        settings = check_marker_settings(own)
        self.rate = settings["markers.rate"]
        self.path_window = settings["markers.path_window"]
        self.add_on_set_parameters_callback(self._on_set)
        sc = self.params.scenario
        self.scenario = sc
        self.full_scale = thrust_full_scale(sc.vehicle, sc.rotors)
        self._yaw_reference = float(sc.initial_state[2])
        self._thrusts = np.full(4, np.nan)
        self._total_thrust: float | None = None
        self._failed_rotor = 0
        self._lam = float("nan")
        self._next_ns: int | None = None
        self._last_ns = -1
        self.published = 0  # MarkerArrays sent
        self.dropped_markers = 0  # markers left out for a non-finite number
        self.refused = 0  # input messages that could not be read
        spec = VIEW_TOPICS["markers"]
        self._pub = self.create_publisher(spec.msg_type, spec.name, spec.qos)
        for key, callback in (("ground_truth", self._on_state), ("rotor_thrust", self._on_thrust),
                              ("wrench_cmd", self._on_wrench), ("fault_status", self._on_fault_status)):
            self.create_subscription(TOPICS[key].msg_type, TOPICS[key].name, callback, TOPICS[key].live_qos)
        self.get_logger().info(f"markers on {spec.name} in {WORLD_FRAME} at most {self.rate:g} Hz of sim time")

    # --- parameters ---------------------------------------------------------------------------

    def _on_set(self, parameters):
        changed = {p.name: p.value for p in parameters if p.name in _RANGES}
        if not changed:
            return SetParametersResult(successful=True)
        try:
            settings = check_marker_settings({"markers.rate": self.rate, "markers.path_window": self.path_window,
                                              **changed})
        except RosParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.rate = settings["markers.rate"]
        self.path_window = settings["markers.path_window"]
        self._next_ns = None if self._next_ns is None else self._last_ns + self._period_ns()
        return SetParametersResult(successful=True)

    def _period_ns(self) -> int:
        return max(1, int(round(1e9 / self.rate)))

    # --- inputs -------------------------------------------------------------------------------

    def _refuse(self, what: str, exc: Exception) -> None:
        self.refused += 1
        self.get_logger().warning(f"markers: ignoring a {what} message: {exc}", throttle_duration_sec=5.0)

    def _on_thrust(self, msg) -> None:
        try:
            self._thrusts = np.asarray(cv.rotors_from_message(msg), dtype=float)
        except (cv.ConversionError, ValueError) as exc:
            self._refuse("rotor thrust", exc)

    def _on_wrench(self, msg) -> None:
        try:
            total = float(cv.wrench_from_message(msg)[0])
        except (cv.ConversionError, ValueError) as exc:
            self._refuse("wrench", exc)
            return
        self._total_thrust = total if math.isfinite(total) else None

    def _on_fault_status(self, msg) -> None:
        try:
            record = cv.record_from_message(msg, FaultStatusRecord)
        except (cv.ConversionError, ValueError) as exc:
            self._refuse("fault status", exc)
            return
        recovered = (record.recovered_time is not None and record.injected_time is not None
                     and record.recovered_time >= record.injected_time)
        failing = record.injected_rotor in (1, 2, 3, 4) and record.injected_health < 1.0 and not recovered
        self._failed_rotor = record.injected_rotor if failing else 0

    def _on_state(self, msg) -> None:
        try:
            state = cv.state_from_odometry(msg, self._yaw_reference)
            stamp = cv.ns_from_time(msg.header.stamp)
        except (cv.ConversionError, ValueError) as exc:
            self._refuse("odometry", exc)
            return
        if stamp < self._last_ns:  # time went back (a new run, a bag looping): start over
            self._next_ns = None
            self._lam = float("nan")
        self._last_ns = stamp
        if self._next_ns is not None and stamp < self._next_ns:
            return
        if not np.all(np.isfinite(state)):
            return
        self._yaw_reference = float(state[2])
        sc = self.scenario
        scene = build_scene(state, self._thrusts, self._total_thrust, self._failed_rotor, sc.vehicle,
                            self.full_scale, sc.path, self.path_window, self._lam)
        if scene is None:
            return
        self._lam = scene.lam
        self._next_ns = stamp + self._period_ns()
        self._pub.publish(self.marker_array(scene, msg.header.stamp))
        self.published += 1

    # --- output -------------------------------------------------------------------------------

    def marker_array(self, scene: Scene, stamp) -> MarkerArray:
        """The markers of ``scene`` (non-finite ones left out and counted in ``dropped_markers``)."""
        q = cv.quaternion_from_euler(*self._euler(scene))
        markers: list[Marker] = []

        def add(ns: str, mid: int, kind: int, **fields) -> Marker:
            m = Marker(ns=ns, id=mid, type=kind, action=Marker.ADD, **fields)
            m.header.frame_id = WORLD_FRAME
            m.header.stamp = stamp
            if "pose" not in fields:
                m.pose.orientation.w = 1.0
            markers.append(m)
            return m

        def delete(ns: str, mid: int) -> None:
            m = Marker(ns=ns, id=mid, action=Marker.DELETE)
            m.header.frame_id = WORLD_FRAME
            m.header.stamp = stamp
            m.pose.orientation.w = 1.0
            markers.append(m)

        body = add("body", 0, Marker.SPHERE, color=_colour(0.25, 0.25, 0.25))
        body.pose.position = _point(scene.position)
        body.scale.x = body.scale.y = body.scale.z = 0.05
        arms = add("arms", 0, Marker.LINE_LIST, color=_colour(0.4, 0.4, 0.4))
        arms.scale.x = 0.012
        arms.points = [_point(p) for rotor in scene.rotors for p in (scene.position, rotor)]
        for i in range(4):
            disc = add("rotors", i + 1, Marker.CYLINDER, color=_colour(*fraction_colour(scene.fractions[i]), 0.9))
            disc.pose.position = _point(scene.rotors[i])
            disc.pose.orientation.x, disc.pose.orientation.y, disc.pose.orientation.z, disc.pose.orientation.w = q
            disc.scale.x = disc.scale.y = 0.09
            disc.scale.z = 0.012
        if scene.failed_rotor:
            centre = scene.rotors[scene.failed_rotor - 1]
            half = 0.06
            u, v = scene.rotation[:, 0] + scene.rotation[:, 1], scene.rotation[:, 0] - scene.rotation[:, 1]
            cross = add("failed_rotor", 0, Marker.LINE_LIST, color=_colour(1.0, 0.0, 0.0))
            cross.scale.x = 0.015
            cross.points = [_point(centre + s * half * w / np.sqrt(2.0)) for w in (u, v) for s in (-1.0, 1.0)]
            label = add("failed_rotor", 1, Marker.TEXT_VIEW_FACING, color=_colour(1.0, 0.0, 0.0),
                        text=f"M{scene.failed_rotor} failed")
            label.pose.position = _point(centre - 0.12 * scene.rotation[:, 2])  # above it: −z_body
            label.scale.z = 0.06
        else:
            delete("failed_rotor", 0)
            delete("failed_rotor", 1)
        if scene.thrust_tip is not None:
            arrow = add("thrust", 0, Marker.ARROW, color=_colour(1.0, 0.6, 0.0))
            arrow.points = [_point(scene.position), _point(scene.thrust_tip)]
            arrow.scale.x, arrow.scale.y, arrow.scale.z = 0.012, 0.03, 0.05
        else:
            delete("thrust", 0)
        if scene.path_points is not None:
            line = add("path", 0, Marker.LINE_STRIP, color=_colour(0.0, 0.8, 0.2))
            line.scale.x = 0.01
            line.points = [_point(p) for p in scene.path_points]
        else:
            delete("path", 0)
        if scene.closest_point is not None:
            dot = add("closest_point", 0, Marker.SPHERE, color=_colour(0.0, 0.8, 0.2))
            dot.pose.position = _point(scene.closest_point)
            dot.scale.x = dot.scale.y = dot.scale.z = 0.03
            error = add("closest_point", 1, Marker.LINE_LIST, color=_colour(0.9, 0.9, 0.0))
            error.scale.x = 0.005
            error.points = [_point(scene.position), _point(scene.closest_point)]
        else:
            delete("closest_point", 0)
            delete("closest_point", 1)
        kept = [m for m in markers if marker_is_finite(m)]
        self.dropped_markers += len(markers) - len(kept)
        return MarkerArray(markers=kept)

    @staticmethod
    def _euler(scene: Scene) -> tuple[float, float, float]:
        R = scene.rotation
        return (float(np.arctan2(R[2, 1], R[2, 2])), float(-np.arcsin(np.clip(R[2, 0], -1.0, 1.0))),
                float(np.arctan2(R[1, 0], R[0, 0])))


def main(args: list[str] | None = None) -> int:
    return run_node("markers", MarkersNode, RosParameterError, args)


if __name__ == "__main__":
    sys.exit(main())
