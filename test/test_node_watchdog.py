"""A node whose teardown blocks is ended after SHUTDOWN_GRACE with its own exit status and its stacks printed."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
from ftquad_msgs_py.node_main import SHUTDOWN_GRACE


@pytest.mark.parametrize("status", [0, 3])
def test_a_stuck_teardown_exits_with_the_nodes_status_and_prints_the_stacks(status):
    code = ("import time; from ftquad_msgs_py import node_main as m; "
            f"m._arm_shutdown_watchdog({status}); time.sleep(60)")
    start = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=4 * SHUTDOWN_GRACE)
    elapsed = time.monotonic() - start
    assert proc.returncode == status
    assert SHUTDOWN_GRACE - 0.5 <= elapsed < 2 * SHUTDOWN_GRACE
    assert f"teardown blocked for {SHUTDOWN_GRACE:g} s; exiting with status {status}" in proc.stderr
    assert "time.sleep" in proc.stderr or "<string>" in proc.stderr  # the stack of the blocked thread


def test_a_disarmed_watchdog_lets_the_process_live():
    code = ("import time; from ftquad_msgs_py import node_main as m; "
            "m._arm_shutdown_watchdog(0); m._disarm_shutdown_watchdog(); time.sleep(1.5 * m.SHUTDOWN_GRACE); "
            "print('alive')")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=4 * SHUTDOWN_GRACE)
    assert proc.returncode == 0 and "alive" in proc.stdout
