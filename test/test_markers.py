"""The markers node (``ftquad_control markers``): /ftquad/markers in-process, from fake peers.

A fake plant/follower/fault manager publishes ground-truth odometry, applied rotor thrusts, the
commanded wrench and the fault status; the test checks what the node publishes: frames, finiteness,
the rate bound in sim time, the rotor colours, the failed rotor's cross, the thrust arrow and the
closest point on the path; and that its parameters are validated at start-up and at run time.
"""

from __future__ import annotations

import math

import _ros_support as rs
import numpy as np
import pytest
import rclpy
from ftquad_control.nodes.markers_node import MarkersNode, check_marker_settings, marker_is_finite
from ftquad_control.view.scene import fraction_colour
from ftquad_msgs_py.param_schema import RosParameterError
from ftquad_msgs_py.records import FaultStatusRecord
from ftquad_msgs_py.topics import VIEW_TOPICS, WORLD_FRAME
from ftquad_sim.dynamics import rotation_matrix
from ftquad_sim.nodes.plant_simulator_node import PlantSimulatorNode
from geometry_msgs.msg import Point
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from visualization_msgs.msg import Marker

from ftquad_msgs_py import TOPICS
from ftquad_msgs_py import converters as cv

TICK_NS = 2_000_000
MASS, GRAVITY, ARM = 4.493, 9.8, 0.1  # config/paper.yaml
THRUSTS = [22.0, 0.0, 22.0, 0.5]  # N; paper.yaml's rotors are unbounded: full scale m g / 2


@pytest.fixture
def ros():
    rs.fresh_context()
    yield
    rclpy.try_shutdown()


class FakePeers(Node):
    """Publishes what the plant, the follower and the fault manager would, and keeps the markers."""

    def __init__(self):
        super().__init__("fake_peers", start_parameter_services=False)
        self.pub = {k: self.create_publisher(TOPICS[k].msg_type, TOPICS[k].name, TOPICS[k].qos)
                    for k in ("ground_truth", "rotor_thrust", "wrench_cmd", "fault_status")}
        spec = VIEW_TOPICS["markers"]
        self.arrays: list = []
        self.create_subscription(spec.msg_type, spec.name, self.arrays.append, spec.qos)


def state_at(tick: int) -> np.ndarray:
    """A vehicle flying along the paper curve's x axis, 3 cm off it, tilted and spinning."""
    t = tick * TICK_NS * 1e-9
    x = np.zeros(12)
    x[0:3] = [0.05, -0.1, 9.5 * t]
    x[5] = 9.5
    x[6:9] = [0.3 * t, math.cos(0.3 * t) + 0.03, math.sin(0.3 * t) + 3.0]
    x[9] = 0.3
    return x


def by_ns(array) -> dict[tuple[str, int], Marker]:
    return {(m.ns, m.id): m for m in array.markers}


def xyz(p) -> np.ndarray:
    return np.array([p.x, p.y, p.z])


def run(node, peers, executor, ticks, fault_at: int | None = None):
    for k in ticks:
        if fault_at is not None and k == fault_at:
            record = FaultStatusRecord(stamp_ns=k * TICK_NS, injected_rotor=2, injected_health=0.0,
                                       injected_time=k * TICK_NS * 1e-9)
            peers.pub["fault_status"].publish(cv.record_message(record))
            assert rs.spin_until(executor, lambda: node._failed_rotor == 2)
        peers.pub["ground_truth"].publish(cv.odometry_from_state(state_at(k), k * TICK_NS))
        assert rs.spin_until(executor, lambda k=k: node._last_ns == k * TICK_NS)


def test_markers_are_well_formed_rate_bounded_and_mark_the_failed_rotor(ros, tmp_path):
    node = MarkersNode(cli_args=rs.node_args(rs.write_params(tmp_path)))
    peers = FakePeers()
    executor = SingleThreadedExecutor()
    rs.add(executor, node, peers)
    try:
        assert rs.spin_until(executor, lambda: peers.count_publishers(VIEW_TOPICS["markers"].name) == 1
                             and node.count_publishers(TOPICS["ground_truth"].name) == 1)
        peers.pub["rotor_thrust"].publish(cv.rotor_message(THRUSTS, 0))
        peers.pub["wrench_cmd"].publish(cv.wrench_message([MASS * GRAVITY, 0.0, 0.0, 0.0], 0))
        assert rs.spin_until(executor, lambda: node._total_thrust is not None and np.all(np.isfinite(node._thrusts)))
        run(node, peers, executor, range(0, 500), fault_at=250)  # 1 s of sim time, M2 fails at 0.5 s
        assert rs.spin_until(executor, lambda: len(peers.arrays) == node.published)
    finally:
        executor.shutdown()
        node.destroy_node()
        peers.destroy_node()

    arrays = peers.arrays
    # at most 30 Hz of sim time, and no tick skipped beyond the bound: one array per 1/30 s (+ one tick)
    stamps = np.array([cv.ns_from_time(a.markers[0].header.stamp) for a in arrays]) * 1e-9
    assert stamps[0] == 0.0 and len(arrays) == 30  # 0, 0.034, ..., 0.986 s
    gaps = np.diff(stamps)
    assert np.all(gaps >= 1 / 30 - 1e-12) and np.all(gaps <= 1 / 30 + TICK_NS * 1e-9 + 1e-12)
    for array in arrays:
        for m in array.markers:
            assert m.header.frame_id == WORLD_FRAME and marker_is_finite(m)

    before, after = by_ns(arrays[5]), by_ns(arrays[-1])
    assert before[("failed_rotor", 0)].action == Marker.DELETE
    cross, label = after[("failed_rotor", 0)], after[("failed_rotor", 1)]
    assert cross.action == Marker.ADD and cross.type == Marker.LINE_LIST and label.text == "M2 failed"
    m2 = after[("rotors", 2)]
    assert np.allclose(np.mean([xyz(p) for p in cross.points], axis=0), xyz(m2.pose.position))
    assert cross.color.r == 1.0 and cross.color.g == 0.0

    # rotors where eq. (2) puts them, coloured by thrust / (m g / 2); the arms join them to the body
    t = cv.ns_from_time(after[("body", 0)].header.stamp)
    x = state_at(t // TICK_NS)
    R = rotation_matrix(*x[0:3])
    axes = {1: [-1, 0, 0], 2: [0, 1, 0], 3: [1, 0, 0], 4: [0, -1, 0]}
    for i, axis in axes.items():
        disc = after[("rotors", i)]
        assert np.allclose(xyz(disc.pose.position), x[6:9] + ARM * R @ axis, atol=1e-9)
        expected = fraction_colour(min(1.0, max(0.0, THRUSTS[i - 1] / (MASS * GRAVITY / 2))))
        assert np.allclose([disc.color.r, disc.color.g, disc.color.b], expected)
    assert after[("rotors", 1)].color.r > 0.9 and after[("rotors", 2)].color.b == 1.0
    assert len(after[("arms", 0)].points) == 8

    # the commanded thrust: 0.5 m at τf = m g, along −z_body
    arrow = after[("thrust", 0)]
    tail, tip = (xyz(p) for p in arrow.points)
    assert np.allclose(tail, x[6:9]) and np.allclose(tip - tail, -0.5 * R[:, 2], atol=1e-9)

    # the closest point is on σ(λ) = (λ, cos λ, sin λ + 3), 3 cm from the vehicle; the path window surrounds it
    closest = xyz(after[("closest_point", 0)].pose.position)
    assert abs(closest[1] - math.cos(closest[0])) < 1e-9 and abs(closest[2] - math.sin(closest[0]) - 3) < 1e-9
    assert 0.02 < np.linalg.norm(closest - x[6:9]) <= 0.0300001
    path = np.array([xyz(p) for p in after[("path", 0)].points])
    arc = np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1))
    assert abs(arc - 2 * 1.5) < 0.05  # markers.path_window = 1.5 m each side
    assert np.min(np.linalg.norm(path - closest, axis=1)) < 0.05


def test_a_non_finite_state_draws_nothing(ros, tmp_path):
    node = MarkersNode(cli_args=rs.node_args(rs.write_params(tmp_path)))
    peers = FakePeers()
    executor = SingleThreadedExecutor()
    rs.add(executor, node, peers)
    try:
        assert rs.spin_until(executor, lambda: node.count_publishers(TOPICS["ground_truth"].name) == 1)
        bad = state_at(0)
        bad[6] = math.nan
        peers.pub["ground_truth"].publish(cv.odometry_from_state(bad, 0))
        assert rs.spin_until(executor, lambda: node._last_ns == 0)
        peers.pub["ground_truth"].publish(cv.odometry_from_state(state_at(1), TICK_NS))
        assert rs.spin_until(executor, lambda: len(peers.arrays) == 1)
    finally:
        executor.shutdown()
        node.destroy_node()
        peers.destroy_node()
    assert node.published == 1
    (array,) = peers.arrays
    assert cv.ns_from_time(array.markers[0].header.stamp) == TICK_NS
    # no wrench yet: no arrow (a DELETE), never a NaN one
    assert by_ns(array)[("thrust", 0)].action == Marker.DELETE
    m = Marker()
    m.pose.orientation.w = 1.0
    assert marker_is_finite(m)
    m.points = [Point(x=0.0, y=math.inf, z=0.0)]
    assert not marker_is_finite(m)
    m.points = []
    m.scale.x = math.nan
    assert not marker_is_finite(m)


def test_marker_parameters_are_validated_with_the_range(ros, tmp_path):
    with pytest.raises(RosParameterError, match=r"markers\.rate: must be in \(0, 1000\] Hz, got 0\.0"):
        MarkersNode(cli_args=rs.node_args(rs.write_params(tmp_path, {"markers.rate": 0.0})))
    with pytest.raises(RosParameterError, match=r"markers\.path_window: .*out of range"):
        MarkersNode(cli_args=rs.node_args(rs.write_params(tmp_path, {"markers.path_window": -2.0})))
    with pytest.raises(RosParameterError, match=r"markers\.rate: expected a double"):
        MarkersNode(cli_args=rs.node_args(rs.write_params(tmp_path, {"markers.rate": "fast"})))
    with pytest.raises(RosParameterError, match=r"unknown parameter markers\.rat \(did you mean markers\.rate\?\)"):
        MarkersNode(cli_args=rs.node_args(rs.write_params(tmp_path, {"markers.rat": 10.0})))
    with pytest.raises(RosParameterError, match=r"markers\.rate: must be in \(0, 1000\] Hz, got inf"):
        check_marker_settings({"markers.rate": math.inf, "markers.path_window": 1.0})

    node = MarkersNode(cli_args=rs.node_args(rs.write_params(tmp_path, {"markers.rate": 10})))
    try:
        assert node.rate == 10.0 and node.get_parameter("markers.rate").value == 10.0
        (r,) = node.set_parameters([Parameter("markers.rate", value=0.0)])
        assert not r.successful and "markers.rate: must be in (0, 1000] Hz" in r.reason
        (r,) = node.set_parameters([Parameter("markers.rate", value=60.0)])
        assert r.successful and node.rate == 60.0
        (r,) = node.set_parameters([Parameter("vehicle.mass", value=3.0)])
        assert not r.successful and "read at startup only by markers" in r.reason
    finally:
        node.destroy_node()
    # the loop's nodes accept the markers' keys in a shared /** section (they do not declare them)
    PlantSimulatorNode(cli_args=rs.node_args(rs.write_params(tmp_path, {"markers.rate": 10.0}))).destroy_node()
