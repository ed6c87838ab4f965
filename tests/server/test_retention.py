"""The retention policy (server/store/_retention.py): what it thins and what it never does,
the kept rates it leaves, its caps, its lock holds; the database size in /api/health; a
full database pausing a run without losing what was stored."""

import threading
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from covcon.server.api import create_app
from covcon.server.store import DiskFull, Maintenance, Policy, Store, prune
from covcon.server.store._retention import stretches

from .conftest import settings, wait_for

DT = 0.05  # s: 20 Hz, the trajectory stored every step


@pytest.fixture
def store(tmp_path):
    s = Store(tmp_path / "r.sqlite")
    yield s
    s.close()


def fill(store: Store, rid: str, steps: int, status: str = "finished", agents: int = 5,
         stride: int = 1, batch: int = 500, epoch: int = 0) -> None:
    """A run of ``steps`` steps stored the way a live run stores them (in batches; the
    trajectory every ``stride`` steps and each batch's last step), with 4 events."""
    if store.run(rid) is None:
        store.add_run({"id": rid, "name": rid, "scenario": {}, "seed": 0, "fleet": rid,
                       "speed": 1.0, "status": status})
    ids = [f"a{i}" for i in range(agents)]
    for b in range(0, steps, batch):
        ks = range(b, min(b + batch, steps))
        store.append_steps(
            rid, epoch, [(k, DT * k, {"H": float(k), "pad": "x" * 100}) for k in ks],
            [(k, DT * k, ids, np.full((agents, 6), k, np.float32)) for k in ks
             if k % stride == 0 or k == ks[-1]], t=DT * steps, steps=steps)
    for k in range(4):
        store.add_event(rid, DT * k * steps / 4, "rest", "agent", {"k": k})


def steps_of(store: Store, rid: str, table: str, epoch: int = 0) -> list[int]:
    return [r["step"] for r in store.query(
        f"SELECT step FROM {table} WHERE run_id = ? AND epoch = ? ORDER BY step", (rid, epoch))]


def test_stretches_absorb_off_grid_batch_ends_and_the_last_step():
    assert stretches([]) == [] and stretches([7]) == [(7, 7, 1)]
    assert stretches(list(range(0, 101, 5))) == [(0, 100, 5)]
    # a batch's newest state between two strided steps, and an off-grid last step
    assert stretches([0, 5, 10, 12, 15, 20, 23]) == [(0, 23, 5)]
    # thinned, then a full-rate tail
    assert stretches([0, 20, 40, 60, 61, 62, 63]) == [(0, 60, 20), (60, 63, 1)]
    # a coarse stretch, then a tail at twice its rate: not mistaken for batch ends
    assert stretches([0, 4, 8, 10, 12, 14]) == [(0, 8, 4), (8, 14, 2)]


def test_thinning_keeps_the_newest_runs_tails_first_last_steps_and_events(store):
    fill(store, "old", 12_000)  # 600 s
    fill(store, "old5", 12_000, stride=5)
    fill(store, "new", 12_000)
    events = {r: store.events(r) for r in ("old", "old5", "new")}
    policy = Policy(full_runs=1, tail_s=100.0, rate_hz=1.0, run_cap_bytes=None,
                    file_cap_bytes=None)
    report = prune(store, policy)
    assert report.levels == {"old": 0, "old5": 0, "new": -1}
    # 1 Hz at dt 0.05: every 20 steps; the last 100 s (2,000 steps, from a multiple of
    # 20 on) as stored
    assert store.kept_rates("old", 0, "metrics") == [(0, 9980, 20), (9980, 11_999, 1)]
    assert store.kept_rates("old", 0) == [(0, 9980, 20), (9980, 11_999, 1)]
    assert store.kept_rates("old5", 0) == [(0, 9980, 20), (9980, 11_999, 5)]
    assert store.kept_rates("new", 0) == [(0, 11_999, 1)]  # the newest: untouched
    for rid in ("old", "old5", "new"):
        for table in ("metrics", "trajectory"):
            kept = steps_of(store, rid, table)
            assert kept[0] == 0 and kept[-1] == 11_999  # first and last step kept
        assert store.events(rid) == events[rid]  # events never go
    assert len(steps_of(store, "old", "metrics")) == 500 + 2019
    assert report.deleted["metrics"] == 2 * (12_000 - 2519)
    assert report.longest_hold_s > 0 and report.transactions >= 2
    again = prune(store, policy)  # a second pass finds nothing to do
    assert again.deleted == {"metrics": 0, "trajectory": 0, "commands": 0}


def test_dry_run_changes_nothing_and_says_what_the_real_pass_does(store):
    fill(store, "a", 6000)
    fill(store, "b", 6000, status="running")
    policy = Policy(full_runs=0, tail_s=50.0, run_cap_bytes=None, file_cap_bytes=None)
    before = {r: (steps_of(store, r, "metrics"), steps_of(store, r, "trajectory"))
              for r in ("a", "b")}
    size = store.size()["used"]
    dry = prune(store, policy, dry_run=True)
    assert dry.deleted["metrics"] > 0 and dry.transactions == 0
    assert {r: (steps_of(store, r, "metrics"), steps_of(store, r, "trajectory"))
            for r in ("a", "b")} == before
    assert store.size()["used"] == size
    real = prune(store, policy)
    assert real.deleted == dry.deleted


def test_the_run_cap_and_the_file_cap_are_held(store):
    for k in range(4):
        fill(store, f"r{k}", 8000, agents=20)
    fill(store, "live", 8000, agents=20, status="running")
    used = store.size()["used"]
    run_bytes = used / 5
    # a run cap: each run thinned until its steps fit, its tail thinned last
    policy = Policy(full_runs=5, tail_s=20.0, run_cap_bytes=int(run_bytes / 10),
                    file_cap_bytes=None)
    report = prune(store, policy)
    assert all(level >= 1 for level in report.levels.values())
    for rid in report.levels:
        nbytes = sum(len(r["body"]) + 40 for r in store.query(
            "SELECT body FROM metrics WHERE run_id = ?", (rid,))) + sum(
            len(r["data"]) + len(r["ids"]) + 40 for r in store.query(
                "SELECT data, ids FROM trajectory WHERE run_id = ?", (rid,)))
        assert nbytes <= policy.run_cap_bytes
    # a file cap: oldest ended runs first, live runs last, to under 80 % of the cap
    fill(store, "r0", 8000, agents=20, epoch=1)  # (more data: a reset of r0)
    cap = int(store.size()["used"] * 0.5)
    report = prune(store, Policy(full_runs=5, tail_s=20.0, run_cap_bytes=None,
                                 file_cap_bytes=cap))
    assert store.size()["used"] <= cap and not report.over_cap
    assert report.levels["r0"] >= report.levels["live"]
    for rid in report.levels:  # first and last steps and events still there
        assert steps_of(store, rid, "metrics")[::len(steps_of(store, rid, "metrics")) - 1] \
            == [0, 7999]
        assert len(store.events(rid)) == 4 * (2 if rid == "r0" else 1)
    # and the rates it kept are said
    for a, b, every in store.kept_rates("r1", 0):
        assert every >= 1 and a < b


def test_background_pass_holds_the_lock_briefly_while_a_run_writes(store):
    """A maintenance pass thinning 100k rows beside a writer committing a step every few
    ms: the writer's longest wait stays within a few of the policy's 20 ms holds."""
    fill(store, "old", 100_000, agents=10, batch=2000)
    store.add_run({"id": "live", "name": "live", "scenario": {}, "seed": 0, "fleet": "l",
                   "speed": 1.0, "status": "running"})
    ids = [f"a{i}" for i in range(10)]
    waits: list[float] = []
    stop = threading.Event()

    def writer():
        k = 0
        while not stop.is_set():
            t0 = time.perf_counter()
            store.append_steps("live", 0, [(k, DT * k, {"H": 1.0})],
                               [(k, DT * k, ids, np.zeros((10, 6), np.float32))],
                               t=DT * k, steps=k)
            waits.append(time.perf_counter() - t0)
            k += 1
            time.sleep(0.002)

    th = threading.Thread(target=writer)
    th.start()
    m = Maintenance(store, Policy(full_runs=1, tail_s=10.0, run_cap_bytes=None,
                                  file_cap_bytes=None))
    try:
        m.start()  # (its first pass at once; the checkpoints on a thread of their own)
        wait_for(lambda: m.passes >= 1, timeout=60)
    finally:
        stop.set()
        th.join()
        m.close()
    report = m.last
    assert report is not None and report.deleted["metrics"] > 90_000
    assert m.longest_hold_s < 0.1, m.longest_hold_s  # aims at 20 ms; slack for a busy CI
    assert max(waits) < 0.25, max(waits)
    assert steps_of(store, "live", "metrics") == list(range(len(waits)))  # none lost


def test_the_wal_is_checkpointed_off_the_writers_commits(store):
    m = Maintenance(store, Policy(interval_s=3600)).start()
    try:
        with store._lock:
            assert store._db.execute("PRAGMA wal_autocheckpoint").fetchone()[0] == 0
        file0 = store.size()["file"]
        fill(store, "a", 4000, agents=20)  # ~3.5 MB of WAL: the writer copies none of it
        wait_for(lambda: store.size()["file"] > file0 + 2_000_000, timeout=30)
    finally:
        m.close()


def test_health_has_the_database_size_and_the_cap(tmp_path):
    with TestClient(create_app(settings(tmp_path, retention_file_cap_mb=123.0))) as c:
        body = c.get("/api/health").json()
        assert body["status"] == "ok" and "version" in body
        db = body["db"]
        path = tmp_path / "covcon.sqlite"
        assert db["file_bytes"] == path.stat().st_size > 0
        assert db["bytes"] == db["file_bytes"] + db["wal_bytes"]
        assert db["cap_bytes"] == 123_000_000 and db["run_cap_bytes"] == 500_000_000
        assert db["retention"] is True
        wait_for(lambda: c.get("/api/health").json()["db"]["passes"] >= 1)
        assert c.get("/api/health").json()["db"]["used_bytes"] > 0


@pytest.mark.parametrize("field, value", [
    ("retention_rate_hz", 0), ("retention_tail_s", -1), ("retention_file_cap_mb", -5),
    ("retention_interval_s", 0.1), ("retention_full_runs", -1)])
def test_a_bad_retention_setting_is_refused_naming_it(field, value, monkeypatch):
    from pydantic import ValidationError

    from covcon.server._settings import Settings

    monkeypatch.setenv(f"COVCON_{field.upper()}", str(value))
    with pytest.raises(ValidationError, match=field):
        Settings()


def _cap(c: TestClient, extra_pages: int) -> None:
    """Cap the server's database file a few pages above what it holds now (SQLite's
    max_page_count: a full disk, for real, for this connection)."""
    store = c.app.state.covcon.store
    with store._lock:
        pages = store._db.execute("PRAGMA page_count").fetchone()[0]
        store._db.execute(f"PRAGMA max_page_count = {pages + extra_pages}")


def test_a_full_database_pauses_the_run_keeps_what_was_stored_and_resumes(tmp_path, small):
    small["t_final"] = 10_000
    with TestClient(create_app(settings(tmp_path, retention=False))) as c:
        rid = c.post("/api/runs", json={"scenario": small, "speed": "max",
                                        "start": True}).json()["id"]
        wait_for(lambda: c.get(f"/api/runs/{rid}").json()["steps"] >= 50)
        _cap(c, 3)
        wait_for(lambda: c.get(f"/api/runs/{rid}").json()["status"] == "paused", timeout=60)
        stored = c.get(f"/api/runs/{rid}/metrics").json()
        assert [m["step"] for m in stored] == list(range(len(stored)))
        state = c.get(f"/api/runs/{rid}/state").json()
        assert state["status"] == "paused" and state["step"] <= stored[-1]["step"]
        # still full: the command that needs the store is 507, and says why
        r = c.post(f"/api/runs/{rid}/start")
        assert r.status_code == 507, r.text
        assert "full" in r.json()["detail"] and "SQLITE_FULL" in r.json()["cause"]
        assert c.get(f"/api/runs/{rid}").json()["status"] == "paused"
        # space freed: the run resumes; what waited in memory is stored, in order
        _cap(c, 1_000_000)
        assert c.post(f"/api/runs/{rid}/start").status_code == 200
        wait_for(lambda: c.get(f"/api/runs/{rid}").json()["steps"] > stored[-1]["step"] + 50)
        c.post(f"/api/runs/{rid}/pause")
        after = c.get(f"/api/runs/{rid}/metrics").json()
        assert after[:len(stored)] == stored  # nothing stored was lost
        assert [m["step"] for m in after] == list(range(len(after)))  # and no gap
        kinds = [e["kind"] for e in c.get(f"/api/runs/{rid}/events").json()]
        full = [e for e in c.get(f"/api/runs/{rid}/events").json()
                if e["kind"] == "disk_full"]
        assert kinds.count("start") == 2 and len(full) == 1
        assert "SQLITE_FULL" in full[0]["body"]["cause"]


def test_a_full_database_refuses_a_new_run_with_507(tmp_path, small):
    with TestClient(create_app(settings(tmp_path, retention=False))) as c:
        c.post("/api/runs", json={"scenario": small})
        _cap(c, 0)
        big = {**small, "agents": [{"id": f"b{i}", "model": "double", "p": [0.05 * i, 1]}
                                   for i in range(150)]}  # (a row that needs new pages)
        r = c.post("/api/runs", json={"scenario": big})
        assert r.status_code == 507 and "full" in r.json()["detail"]
        assert len(c.get("/api/runs").json()) == 1


def test_store_maps_sqlite_full_to_disk_full(store):
    fill(store, "a", 100)
    with store._lock:
        pages = store._db.execute("PRAGMA page_count").fetchone()[0]
        store._db.execute(f"PRAGMA max_page_count = {pages}")
    before = store.metrics("a", 0)
    with pytest.raises(DiskFull) as exc:
        fill(store, "a", 5000)
    assert exc.value.errno == 28 and "SQLITE_FULL" in exc.value.cause
    assert store.metrics("a", 0)[:100] == before


def test_enospc_quota_and_file_size_limits_read_as_a_full_disk():
    import errno
    import sqlite3

    from covcon.server.store._store import _full_cause

    assert _full_cause(OSError(errno.ENOSPC, "No space left on device")).startswith("ENOSPC")
    assert _full_cause(OSError(errno.EDQUOT, "Disk quota exceeded")).startswith("EDQUOT")
    assert _full_cause(OSError(errno.EFBIG, "File too large")).startswith("EFBIG")
    assert _full_cause(sqlite3.OperationalError("database or disk is full"))
    assert _full_cause(OSError(errno.EACCES, "Permission denied")) is None
    assert _full_cause(sqlite3.OperationalError("no such table: x")) is None


def test_commands_are_thinned_to_the_first_of_each_stride(store):
    """Commands sit at the steps the bridge sent at (not multiples of anything): thinned,
    the first stored step of each stride stays, the tail stays as stored; a step stored
    twice keeps both agents (the newest command of each)."""
    fill(store, "c", 12_000)
    sent = [(0, k, DT * k, 1000.0 + k, {"a0": {"seq": k, "mode": "track"}})
            for k in range(3, 12_000, 7)]
    store.add_commands("c", sent)
    store.add_commands("c", [(0, 10, DT * 10, 1010.5, {"a1": {"seq": 1, "mode": "hold"}}),
                             (0, 10, DT * 10, 1010.6, {"a0": {"seq": 99, "mode": "hold"}})])
    row = store.commands("c", 0, since_step=9, limit=1)[0]
    assert row["step"] == 10 and row["agents"] == {"a0": {"seq": 99, "mode": "hold"},
                                                    "a1": {"seq": 1, "mode": "hold"}}
    fill(store, "newer", 100)
    policy = Policy(full_runs=1, tail_s=100.0, rate_hz=1.0, run_cap_bytes=None,
                    file_cap_bytes=None)
    report = prune(store, policy)
    kept = steps_of(store, "c", "commands")
    early = [k for k in kept if k < 9980]
    assert early == [min(k for k in range(3, 9980, 7) if k // 20 == w)
                     for w in sorted({k // 20 for k in range(3, 9980, 7)})]
    assert [k for k in kept if k >= 9980] == [k for k in range(3, 12_000, 7) if k >= 9980]
    assert report.deleted["commands"] == len(sent) - len(kept)  # (step 10 is one of them)
