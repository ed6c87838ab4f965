"""Resources end with their run: a real `covcon serve` stopped by SIGTERM / SIGINT during a
sweep leaves no process behind, a cancelled sweep's workers are ended, queued sweeps start
in turn, a second server on one database is refused, and `covcon sweep` stopped by Ctrl-C
leaves no worker."""

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from .conftest import ROOT, free_port, start_server, stop_server, wait_for

pytestmark = pytest.mark.slow  # real servers (not in scripts/test --quick)

LONG = {"preset": "ch3-s1", "count": 6, "jobs": 2, "t_final": 100_000}  # runs for hours


def _stat(pid: int) -> list[str] | None:
    """Fields of /proc/<pid>/stat after the command name (state first), None if gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text[text.rindex(")") + 2:].split()


def foreground() -> None:
    """``preexec_fn`` for a CLI the tests press Ctrl-C on: SIGINT at its default, as a
    shell starts a foreground job, whatever this test process inherited or was left with
    (an ignored SIGINT is inherited across exec, and Ctrl-C would then do nothing)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def descendants(root: int) -> dict[int, str]:
    """Every process below ``root`` (children, theirs, ...): pid -> start time."""
    children: dict[int, list[int]] = {}
    for name in os.listdir("/proc"):
        if name.isdigit() and (st := _stat(int(name))) is not None:
            children.setdefault(int(st[1]), []).append(int(name))
    out: dict[int, str] = {}
    todo = [root]
    while todo:
        for pid in children.get(todo.pop(), []):
            if (st := _stat(pid)) is not None:
                out[pid] = st[19]
                todo.append(pid)
    return out


def alive(procs: dict[int, str]) -> list[int]:
    """The processes of ``procs`` still running (a zombie has exited; a pid reused by a
    newer process does not count)."""
    return [pid for pid, start in procs.items()
            if (st := _stat(pid)) is not None and st[19] == start and st[0] != "Z"]


def workers(root: int) -> dict[int, str]:
    """``root``'s sweep worker processes (multiprocessing spawn, not its resource tracker)."""
    out = {}
    for pid, start in descendants(root).items():
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            continue
        if b"spawn_main" in cmd and b"resource_tracker" not in cmd:
            out[pid] = start
    return out


def serve(db: Path, *flags: str) -> tuple[subprocess.Popen, str]:
    return start_server(db, free_port(), "--no-viser", "--no-zenoh", *flags)


def _gone(proc: subprocess.Popen, below: dict[int, str] | None = None) -> None:
    """The server is gone (killed if it is not), and then, within 15 s, every process that
    was below it (``below``; unset: the test failed before it looked)."""
    if proc.poll() is None:
        proc.kill()
        proc.wait()
    if below is not None:
        wait_for(lambda: not alive(below), timeout=15)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_a_sweep_leaves_no_process_behind(tmp_path, sig):
    db = tmp_path / "covcon.sqlite"
    proc, base = serve(db)
    below = None
    try:
        sweep = httpx.post(base + "/api/sweeps", json=LONG).json()
        queued = httpx.post(base + "/api/sweeps", json={**LONG, "count": 2}).json()
        assert (sweep["status"], queued["status"]) == ("running", "queued")
        wait_for(lambda: len(workers(proc.pid)) == 2, timeout=60)
        below = descendants(proc.pid)  # the workers and multiprocessing's resource tracker
        proc.send_signal(sig)
        proc.communicate(timeout=60)
    finally:
        _gone(proc, below)
    with sqlite3.connect(db) as conn:
        sweeps = dict(conn.execute("SELECT id, status FROM sweeps").fetchall())
        runs = [s for (s,) in conn.execute("SELECT status FROM runs")]
    assert sweeps == {sweep["id"]: "cancelled", queued["id"]: "cancelled"}
    assert runs == ["stopped"]  # the default run: stopped by the shutdown, not interrupted


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_the_server_going_leaves_no_engine_process(tmp_path, sig):
    """Live runs' engines (forked from multiprocessing's fork server): a SIGTERM ends them
    with the runs (stopped); a SIGKILL, which gives the server no say, too (their pipes
    close, and the kernel kills them with their parent, the fork server)."""
    db = tmp_path / "covcon.sqlite"
    proc, base = serve(db, "--no-default-run")
    below = None
    try:
        rids = [httpx.post(base + "/api/runs", json={"preset": "ch3-s1", "start": True},
                           timeout=60).json()["id"] for _ in range(2)]
        for rid in rids:
            wait_for(lambda rid=rid: httpx.get(f"{base}/api/runs/{rid}").json()["steps"] > 5,
                     timeout=60)
        below = descendants(proc.pid)  # the fork server and the two engines (at least)
        assert len(below) >= 3, below
        proc.send_signal(sig)
        proc.communicate(timeout=60)
    finally:
        _gone(proc, below)
    with sqlite3.connect(db) as conn:
        statuses = sorted(s for (s,) in conn.execute("SELECT status FROM runs"))
    assert statuses == (["stopped"] * 2 if sig == signal.SIGTERM else ["running"] * 2)


def test_cancel_ends_the_workers_and_the_queue_moves_on(tmp_path):
    proc, base = serve(tmp_path / "covcon.sqlite", "--no-default-run")
    try:
        long = httpx.post(base + "/api/sweeps", json=LONG).json()["id"]
        short = {"preset": "ch3-s1", "count": 2, "jobs": 1, "t_final": 0.5}
        second, third = (httpx.post(base + "/api/sweeps", json=short).json() for _ in "ab")
        assert second["status"] == third["status"] == "queued"
        # a queued sweep can be cancelled too: it never starts
        r = httpx.post(f"{base}/api/sweeps/{third['id']}/cancel")
        assert r.status_code == 200 and r.json()["status"] == "cancelled"
        assert httpx.get(f"{base}/api/sweeps/{second['id']}").json()["status"] == "queued"
        wait_for(lambda: len(workers(proc.pid)) == 2, timeout=60)
        pool = workers(proc.pid)
        r = httpx.post(f"{base}/api/sweeps/{long}/cancel", timeout=60)
        assert r.status_code == 200 and r.json()["status"] == "cancelled"
        assert not alive(pool)  # ended before the reply, not left to finish
        done = wait_for(lambda: (s := httpx.get(f"{base}/api/sweeps/{second['id']}").json())
                        ["status"] == "finished" and s, timeout=60)
        assert done["done"] == 2 and len(done["results"]) == 2
        assert httpx.get(f"{base}/api/sweeps/{third['id']}").json()["done"] == 0
        for sid in (long, second["id"]):  # ended: nothing to cancel
            assert httpx.post(f"{base}/api/sweeps/{sid}/cancel").status_code == 409
        assert httpx.post(f"{base}/api/sweeps/nope/cancel").status_code == 404
    finally:
        stop_server(proc)


def test_a_second_server_on_one_database_is_refused(tmp_path):
    db = tmp_path / "covcon.sqlite"
    proc, base = serve(db)
    try:
        rid = httpx.get(base + "/api/runs").json()[0]["id"]
        httpx.post(f"{base}/api/runs/{rid}/start")
        second = subprocess.run(
            [sys.executable, "-m", "covcon", "serve", "--port", str(free_port()), "--db",
             str(db), "--no-viser", "--no-zenoh"], capture_output=True, text=True, cwd=ROOT,
            timeout=120)
        assert second.returncode == 2
        assert second.stderr.startswith("covcon: error: database")
        assert f"pid {proc.pid}" in second.stderr and "Traceback" not in second.stderr
        assert len(second.stderr.strip().splitlines()) == 1
        # the first server's runs were not touched (not marked interrupted)
        assert httpx.get(f"{base}/api/runs/{rid}").json()["status"] == "running"
        with sqlite3.connect(db) as conn:
            assert conn.execute("SELECT status FROM runs").fetchall() == [("running",)]
    finally:
        stop_server(proc)
    # the first one has gone: the file is free again
    proc, base = serve(db, "--no-default-run")
    stop_server(proc)


def test_ctrl_c_on_covcon_sweep_leaves_no_worker(tmp_path):
    proc = subprocess.Popen(
        [sys.executable, "-m", "covcon", "sweep", "ch3-s1", "--seeds", "6", "--jobs", "2",
         "--t-final", "100000", "--out", str(tmp_path / "out")], cwd=ROOT,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        preexec_fn=foreground)
    try:
        wait_for(lambda: len(workers(proc.pid)) == 2, timeout=60)
        time.sleep(1.0)  # into the seeds (a worker still starting is ended all the same)
        below = descendants(proc.pid)
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130 and "covcon: interrupted" in err
    wait_for(lambda: not alive(below), timeout=15)


@pytest.mark.parametrize("jobs", [1, 2])
def test_sim_sweep_cancel_ends_its_workers(jobs):
    import multiprocessing as mp
    import threading

    from covcon import sim
    from covcon.sim._sweep import SweepCancelled, sweep

    cancel = threading.Event()
    done: list[int] = []
    # jobs=1 runs in this process: cancel is seen within 50 steps of the current seed;
    # jobs=2: the pool's processes are terminated once both are running
    timer = threading.Timer(0.5 if jobs == 1 else 0.0, cancel.set)
    started = threading.Event()

    def go():
        if jobs == 2:
            wait_for(lambda: len(mp.active_children()) >= 2, timeout=60)
        started.set()
        timer.start()

    threading.Thread(target=go, daemon=True).start()
    with pytest.raises(SweepCancelled):
        sweep(sim.load_preset("ch3-s1"), range(4), jobs=jobs, t_final=100_000,
              progress=lambda d, n: done.append(d), cancel=cancel)
    assert started.is_set() and done == []  # stopped inside the first seeds
    assert mp.active_children() == []  # terminated and joined
