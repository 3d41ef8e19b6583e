"""Ctrl-C in the middle of a lockstep run: every node stops cleanly, however often it is signalled.

Before: rclpy's own SIGINT handler shut the context down from its signal thread while a callback was
running, and the EventsExecutor logged ``[FATAL] Exception in 'subscriptions' callback: Failed to
publish: publisher's context is invalid`` (2 of 4 mid-run stops of the three nodes, on the commit
before the fix); and a second SIGINT (under ``ros2 launch``: the terminal's, then launch's own) that
came while the interpreter finalized found the default handler back and killed the node (exit code
-2; this test: [-2, -2, -2] twice on that commit). Now the spin loop stops between callbacks and a
stopping node ignores further stop signals (ftquad_msgs_py.node_main)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import _ros_support as rs

NODES = ("ftquad_sim.nodes.fault_manager_node", "ftquad_control.nodes.path_follower_node",
         "ftquad_sim.nodes.plant_simulator_node")


def test_two_sigints_mid_run_stop_every_node_cleanly(tmp_path):
    params = rs.write_params(tmp_path, {"sim.duration": 600.0}, base="midflight_fault.yaml")
    logs = [tmp_path / f"{module.rsplit('.', 1)[1]}.log" for module in NODES]
    procs = []
    for module, log in zip(NODES, logs, strict=True):
        with open(log, "w") as out:
            procs.append(subprocess.Popen([sys.executable, "-m", module, "--ros-args", "--params-file", params],
                                          stdout=out, stderr=subprocess.STDOUT, env=dict(os.environ)))
    try:
        # Running: the plant has logged its scenario line and the loop has had time to get going.
        deadline = time.monotonic() + 60
        while "lockstep" not in logs[2].read_text() and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(3.0)
        assert all(p.poll() is None for p in procs), [log.read_text()[-2000:] for log in logs]
        for p in procs:  # as the terminal's Ctrl-C and launch's own SIGINT do
            p.send_signal(signal.SIGINT)
        time.sleep(0.05)
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        codes = [p.wait(timeout=20) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    texts = [log.read_text() for log in logs]
    assert codes == [0, 0, 0], list(zip(codes, [t[-2000:] for t in texts], strict=True))
    for text in texts:
        assert "FATAL" not in text and "Traceback" not in text and "context is invalid" not in text, text[-3000:]
