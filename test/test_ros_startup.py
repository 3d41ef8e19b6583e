"""Start-up of a lockstep run: a path follower that is still being built (numba compiling its
kernels on a cold cache, the first run of a fresh install) is waited for; a follower that never
comes still ends the run loudly (test_ros_nodes: tick 0 unanswered; here: no follower at all).

The compile is stood in for by a slow ``build_follower`` (the real follower node, its real startup
heartbeat); the durations are lower bounds the test arranges, nothing is asserted about timing."""

from __future__ import annotations

import threading
import time

import _ros_support as rs
import pytest
from ftquad_control.nodes import path_follower_node as pfn
from ftquad_msgs_py.records import ControllerStatusRecord
from ftquad_sim.nodes.plant_simulator_node import PlantSimulatorNode

from ftquad_msgs_py import converters as cv

TIMEOUT = 3.0  # lockstep.startup_timeout of these plants, s
BUILD = 4.0  # wall time each build_follower call of the slow follower takes (two calls), s


def plant(tmp_path, **overrides):
    params = rs.write_params(tmp_path, {"sim.duration": 0.02, "lockstep.startup_timeout": TIMEOUT,
                                        "lockstep.wait_for_fault_manager": False, **overrides})
    return PlantSimulatorNode(cli_args=rs.node_args(params, sim_time=False), start_parameter_services=False), params


@pytest.mark.parametrize("lockstep", [True, False], ids=["lockstep", "paced"])
def test_plant_waits_for_a_follower_that_is_still_compiling(ex, tmp_path, monkeypatch, lockstep):
    real_build = pfn.build_follower

    built: dict = {}

    def slow_build(*args, **kwargs):  # as numba compiling on a cold cache: the node exists, no command yet
        time.sleep(BUILD)
        follower = real_build(*args, **kwargs)
        built["compiled"] = time.monotonic()
        return follower

    monkeypatch.setattr(pfn, "build_follower", slow_build)
    monkeypatch.setattr(pfn, "STARTUP_GRACE", 0.0)
    monkeypatch.setattr(pfn, "STARTUP_HEARTBEAT", 0.2)
    extra = {} if lockstep else {"sim.lockstep": False, "sim.real_time_factor": 0.5}
    params = rs.write_params(tmp_path, {"sim.duration": 0.02, "lockstep.wait_for_fault_manager": False, **extra},
                             name="follower.yaml")

    def build():
        start = time.monotonic()
        try:
            built["node"] = pfn.PathFollowerNode(cli_args=rs.node_args(params), start_parameter_services=False)
        except BaseException as exc:  # noqa: BLE001 - reported by the test thread
            built["error"] = exc
        built["seconds"] = time.monotonic() - start

    thread = threading.Thread(target=build)
    thread.start()
    sim, _ = plant(tmp_path, **extra)
    log = rs.spy(sim)
    rs.add(ex, sim)
    while thread.is_alive():
        ex.spin_once(timeout_sec=0.02)
        # (paced, the run may start and end in the instant between the build and the thread's end)
        assert sim.state == "waiting" or "compiled" in built, f"the plant did not wait: {sim.detail}"
    thread.join()
    assert "error" not in built, built.get("error")
    assert built["seconds"] > TIMEOUT + 1.0  # the build really outlasted the plant's startup timeout
    assert sim._wall_start is None or sim._wall_start >= built["compiled"]  # started after the build only
    rs.add(ex, built["node"])
    assert rs.spin_until(ex, lambda: sim.done, 60)
    assert sim.reason == "completed", sim.detail
    waiting = [text for level, text, _ in log.calls
               if level == "info" and text.startswith("waiting for /path_follower: ")]
    assert waiting and ("compiling numba kernels (first run)" in waiting[0]
                        or "building the follower" in waiting[0])
    assert not log.warnings()  # the heartbeats are no bad status messages


def test_plant_still_times_out_without_any_follower(ex, tmp_path):
    sim, _ = plant(tmp_path, **{"lockstep.startup_timeout": 1.0})
    rs.add(ex, sim)
    assert rs.spin_until(ex, lambda: sim.done, 30)
    assert sim.reason == "lockstep_timeout" and sim.tick == 0
    assert "no publisher of /ftquad/rotor_cmd (path_follower)" in sim.detail
    assert "last said" not in sim.detail


def test_plant_times_out_once_a_compiling_follower_falls_silent(ex, tmp_path):
    """A follower that said it was compiling and then died: the timeout counts from its last word."""
    sim, _ = plant(tmp_path, **{"lockstep.startup_timeout": 1.0})
    probe = rs.add(ex, rs.Probe([], name="dying_follower"))
    status = probe.publisher("controller_status")
    rs.add(ex, sim)
    note = "compiling numba kernels (first run), 1 s"
    deadline = time.monotonic() + 10
    while not sim._follower_heard and not sim.done and time.monotonic() < deadline:
        status.publish(cv.record_message(ControllerStatusRecord(stamp_ns=0, holding=True, note=note)))
        rs.spin_for(ex, 0.1)
    assert sim._follower_heard and not sim.done
    heard = sim._follower_heard
    assert rs.spin_until(ex, lambda: sim.done, 30)
    assert sim.reason == "lockstep_timeout"
    assert f"the path follower last said {note!r}" in sim.detail
    assert time.monotonic() - heard >= 1.0  # counted from the heartbeat (a lower bound, no timing claim)
