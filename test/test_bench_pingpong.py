"""The ping-pong model behind figure 4 (bench/_pingpong.py) sends and takes what it says it does.

Figure 4's fractions and bench_protocol.py's rows are only as good as this model. These runs (one
process, a few dozen ticks, no timing asserted) check four things: every tick is answered; the
collector and the null recorder take every sample of the topics they stand for; the wire is raw CDR
bytes; and a part of the tick a row removes is really gone.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

import _pingpong as pp  # noqa: E402

TICKS = 40
#: The runner's per-tick streams (what the collector takes) and every per-tick topic (the recorder).
RUNNER_STREAMS = ("ground_truth", "rotor_cmd", "rotor_thrust", "wrench_cmd", "controller_status")
EVERY_TICK = RUNNER_STREAMS + ("odom", "clock", "rotor_health", "diagnosis")


def _run(**options) -> tuple[float, dict]:
    import _ros_support as rs
    import rclpy

    rs.fresh_context()
    nodes: list = []
    try:
        rate = pp.run_in_process(TICKS, keep=nodes, **options)
    finally:
        rclpy.try_shutdown()
    return rate, {type(node).__name__: node for node in nodes}  # (destroyed nodes have no name)


def _sent(nodes: dict, keys) -> int:
    return sum(node.sent.get(key, 0) for node in nodes.values() for key in keys)


def test_the_ping_pong_answers_every_tick_and_its_collector_takes_each_runner_stream_sample():
    rate, nodes = _run()
    plant, fault, follower = nodes["PingPlant"], nodes["PingFault"], nodes["PingFollower"]
    assert math.isfinite(rate) and rate > 0
    last = (TICKS - 1) * pp.PERIOD_NS
    assert plant.tick == TICKS - 1 and plant.last_sent["odom"] == last
    assert follower.last_sent["rotor_cmd"] == last and follower.sent["rotor_cmd"] >= TICKS
    # tick k's state sets tick k+1's outputs, so the fault manager's last answer is a tick ahead
    assert fault.last_sent["diagnosis"] == fault.last_sent["rotor_health"] == last + pp.PERIOD_NS
    # in one process the collector taps the publishers: every sample of its streams, nothing else
    assert nodes["PingCollector"].taken == _sent(nodes, RUNNER_STREAMS) >= 5 * TICKS


def test_the_null_recorder_takes_every_sample_of_every_per_tick_topic_and_hands_the_streams_over():
    _, nodes = _run(recorder=True)
    recorder = nodes["NullRecorder"]
    every = _sent(nodes, EVERY_TICK)
    assert every >= 9 * TICKS
    # the per-tick topics through the tap, plus at most the fault status (latched, from its queue)
    assert every <= recorder.taken <= every + 1
    assert nodes["PingCollector"].taken == 0  # the recorder takes the streams for it, as in ftquad_run


def test_the_wire_is_raw_cdr_bytes_restamped_as_the_nodes_write_them():
    from rclpy.serialization import deserialize_message

    from ftquad_msgs_py import TOPICS, cdr
    from ftquad_msgs_py import converters as cv

    assert pp.RAW
    _, nodes = _run()
    odom = nodes["PingPlant"].msgs["odom"]
    assert isinstance(odom, bytes)
    msg = deserialize_message(cdr.restamped(odom, 7 * pp.PERIOD_NS), TOPICS["odom"].msg_type)
    assert cv.ns_from_time(msg.header.stamp) == 7 * pp.PERIOD_NS
    assert msg.header.frame_id and msg.child_frame_id  # the converters' frames, not an empty message


def test_a_removed_health_or_diagnosis_is_gone_from_the_tick_and_every_tick_is_still_answered():
    _, no_health = _run(removed=pp.TODAY | {"no_health"})
    assert "rotor_health" not in no_health["PingFault"].sent
    assert no_health["PingPlant"].tick == TICKS - 1
    assert no_health["PingFault"].sent["diagnosis"] >= TICKS
    _, no_diagnosis = _run(removed=pp.TODAY | {"no_diagnosis"})
    assert "diagnosis" not in no_diagnosis["PingFault"].sent
    assert no_diagnosis["PingFollower"].last_sent["rotor_cmd"] == (TICKS - 1) * pp.PERIOD_NS


def test_the_fault_manager_two_ticks_ahead_answers_tick_k_with_tick_k_plus_2():
    _, nodes = _run(removed=pp.TODAY | {"fm_ahead"})
    fault = nodes["PingFault"]
    assert fault.last_sent["diagnosis"] == (TICKS - 1 + 2) * pp.PERIOD_NS
    assert nodes["PingPlant"].tick == TICKS - 1


def test_the_kernels_fly_paper_yaml_in_closed_loop_on_the_wire_as_the_headless_runner_does():
    """bench_protocol's bare rows: with ``pp.KERNELS`` the plant, the follower and the fault manager
    each do their node's computation on the tick, on what the others really sent (not the canned
    payloads): the closed loop is paper.yaml's, so the plant's state and the follower's command at
    the last tick are the headless runner's (an independent loop: one compiled kernel, no wire)."""
    import numpy as np
    from ftquad_control.headless import simulate

    from ftquad_msgs_py import cdr

    _, nodes = _run(removed=pp.TODAY | {pp.KERNELS})
    plant, fault, follower = nodes["PingPlant"], nodes["PingFault"], nodes["PingFollower"]
    assert plant.tick == TICKS - 1
    # every tick stepped once by each kernel (the plant's last state is not stepped on)
    assert (plant.kernel.steps, follower.kernel.steps, fault.kernel.steps) == (TICKS - 1, TICKS, TICKS)
    scenario = pp._scenario()
    assert scenario.fault.rotor == 2 and scenario.fault.time == 0.0  # the three-rotor law from tick 0
    headless = simulate(scenario, duration=TICKS * scenario.control_period)
    last = TICKS - 1
    stamp, command = cdr.rotor_command(follower.command)
    assert stamp == last * pp.PERIOD_NS
    # the odometry's quaternion and frame conversions round-trip to a few ulp
    np.testing.assert_allclose(plant.kernel.plant.state[0], headless.state[last, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(command, headless.rotor_command[last, 0], rtol=0, atol=1e-9)
    assert command[1] == 0.0 and np.all(command[[0, 2, 3]] > 0.0)  # M2 failed: the three-rotor law
    # the fault manager diagnosed the last state with the command that acted before it
    np.testing.assert_allclose(fault.kernel.command, headless.rotor_command[last - 1, 0], rtol=0, atol=1e-9)
