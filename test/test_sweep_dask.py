"""ftquad_sweep on Dask (issue 12, item 5): a worker killed mid-sweep costs its chunk's time, not the
sweep: Dask reruns the chunk and every row is the one of the local run. LocalCluster on 127.0.0.1 only."""

from __future__ import annotations

import os
import signal

import pytest
from ftquad_control.scenario import CONFIG_DIR
from ftquad_control.tools.sweep import parse_variation, run_sweep

distributed = pytest.importorskip("distributed")

PARAMS = str(CONFIG_DIR / "midflight_fault.yaml")
VARY = [parse_variation(v) for v in ("initial.position=±0.2", "fault.time=0.1:0.4", "fault.rotor=1,2,3,4",
                                     "plant.vehicle.mass=±5%")]
# The numpy engine: ~0.5 s of wall time per one-vehicle chunk, long enough to kill a worker in the middle of one.
SWEEP = dict(vehicles=6, variations=VARY, seed=11, duration=0.5, chunk=1, engine="numpy")


@pytest.fixture
def cluster():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None, silence_logs=40) as local:
        with distributed.Client(local) as client:
            yield local, client


def test_a_worker_killed_mid_sweep_costs_its_chunk_not_the_result(cluster):
    local, client = cluster
    assert local.scheduler_address.startswith("tcp://127.0.0.1:")
    killed: list[int] = []

    def kill_a_busy_worker(result, done):
        if killed:
            return
        busy = [address for address, keys in client.processing().items() if keys]
        assert busy, "no chunk in flight to interrupt"
        pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
        os.kill(pid, signal.SIGKILL)  # a worker process this test started (through its LocalCluster)
        killed.append(pid)

    on_dask = run_sweep(PARAMS, dask=local.scheduler_address, on_chunk=kill_a_busy_worker, **SWEEP)
    assert killed and on_dask["executor"] == local.scheduler_address
    assert killed[0] not in client.run(os.getpid).values()  # the nanny restarted the worker
    here = run_sweep(PARAMS, **SWEEP)
    assert on_dask["per_vehicle"] == here["per_vehicle"]
    assert len(on_dask["per_vehicle"]) == 6 and [r["vehicle"] for r in on_dask["per_vehicle"]] == list(range(6))
