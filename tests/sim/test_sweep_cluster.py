"""Grid sweeps on a real Dask cluster: one LocalCluster of 2 worker processes on loopback
for the module, reached by its scheduler address (the ``tcp://HOST:8786`` path)."""

import os
import signal
import threading
import time

import distributed
import numpy as np
import pytest

from covcon import sim

from .test_sweep import GRID, TINY

pytestmark = pytest.mark.slow  # Dask worker processes (not in scripts/test --quick)

LONGER = {**TINY, "t_final": 3.0}  # 30 steps a run: time to cancel mid-sweep


@pytest.fixture(scope="module")
def tiny():
    return sim.parse_scenario(TINY)


@pytest.fixture(scope="module")
def pool(tiny):
    """The 2 x 2 grid x 2 seeds on a process pool of 2."""
    return sim.grid_sweep(tiny, GRID, [0, 1], jobs=2)


def _same_runs(a: sim.GridSweepResult, b: sim.GridSweepResult) -> None:
    assert len(a.runs) == len(b.runs) and not a.failed and not b.failed
    for x, y in zip(a.runs, b.runs, strict=True):
        assert (x.point, x.values, x.seed, x.key) == (y.point, y.values, y.seed, y.key)
        assert x.summary == y.summary  # floats compared exactly
        assert x.t.tobytes() == y.t.tobytes() and x.H.tobytes() == y.H.tobytes()


def _covcon_tasks(client) -> list[str]:
    """The scheduler's covcon tasks (queued, running or held)."""
    return client.run_on_scheduler(
        lambda dask_scheduler: [str(k) for k in dask_scheduler.tasks
                                if str(k).startswith("covcon-run-")])


def test_a_grid_on_the_cluster_equals_the_process_pool_bit_for_bit(cluster, tiny, pool):
    address, client = cluster
    with distributed.get_task_stream(client=client) as stream:
        on_dask = sim.grid_sweep(tiny, GRID, [0, 1], cluster=address)
    _same_runs(on_dask, pool)
    ran = {t["key"] for t in stream.data if str(t["key"]).startswith("covcon-run-")}
    assert len(ran) == 8  # every run was a task of the cluster's workers
    assert {t["worker"] for t in stream.data} <= set(client.scheduler_info()["workers"])
    assert _covcon_tasks(client) == []  # nothing left behind on the scheduler


def test_a_failing_run_on_the_cluster_is_recorded_and_the_others_finish(cluster, tiny):
    address, _ = cluster
    res = sim.grid_sweep(tiny, {"agents.0.p": [[1.0, 1.0], [10.0, 10.0]]}, [0, 1],
                         cluster=address)
    assert [r.ok for r in res.runs] == [True, True, False, False]
    assert all(r.error.startswith("ScenarioError: ") and "outside the field" in r.error
               for r in res.failed)


def test_cancel_drops_the_sweeps_tasks_from_the_scheduler(cluster):
    address, client = cluster
    cancel = threading.Event()
    ran: list[sim.RunRecord] = []

    def first(rec: sim.RunRecord) -> None:
        ran.append(rec)
        cancel.set()

    with pytest.raises(sim.SweepCancelled):
        sim.grid_sweep(sim.parse_scenario(LONGER), GRID, range(6), cluster=address,
                       on_run=first, cancel=cancel)
    assert 1 <= len(ran) < 24
    end = time.monotonic() + 20
    while _covcon_tasks(client) and time.monotonic() < end:
        time.sleep(0.1)
    assert _covcon_tasks(client) == []


def test_the_seeds_only_sweep_runs_on_the_cluster_too(cluster, tiny):
    address, _ = cluster
    a = sim.sweep(tiny, [0, 1, 2], cluster=address)
    b = sim.sweep(tiny, [0, 1, 2], jobs=1)
    assert a.summaries == b.summaries and np.array_equal(a.H, b.H)


def test_a_worker_killed_mid_sweep_loses_no_run(cluster, tiny, pool):
    address, client = cluster
    killed: list[int] = []

    def kill_a_busy_worker(rec: sim.RunRecord) -> None:
        if killed:
            return
        pids = client.run(os.getpid)
        busy = [w for w, keys in client.processing().items() if keys and w in pids]
        assert busy, "no worker was running a task"
        killed.append(pids[busy[0]])
        os.kill(pids[busy[0]], signal.SIGKILL)

    res = sim.grid_sweep(tiny, GRID, [0, 1], cluster=address, on_run=kill_a_busy_worker)
    assert len(killed) == 1
    _same_runs(res, pool)  # its runs were run again elsewhere, to the same bits
    assert killed[0] not in client.run(os.getpid).values()  # (its nanny starts another)
