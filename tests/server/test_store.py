"""The store's exports: pages that add up to the whole table, readers a writer never holds
up, bounded query integers, and one server per database file (the lock)."""

import csv
import io
import os
import threading

import numpy as np
import pytest
from fastapi.testclient import TestClient

from covcon.server.api import create_app
from covcon.server.store import DatabaseInUse, DbLock, Store

from .conftest import settings


def _fill(store: Store, rid: str = "r", steps: int = 50, agents: int = 3, events: int = 12
          ) -> None:
    store.add_run({"id": rid, "name": "n", "scenario": {}, "seed": 0, "fleet": rid,
                   "speed": 1.0, "status": "running"})
    ids = [f"a{i}" for i in range(agents)]
    metrics = [(k, 0.1 * k, {"H": float(k)}) for k in range(steps)]
    traj = [(k, 0.1 * k, ids, np.full((agents, 6), k, dtype=np.float32))
            for k in range(steps)]
    store.append_steps(rid, 0, metrics, traj, t=0.1 * steps, steps=steps)
    for k in range(events):
        store.add_event(rid, 0.1 * k, "rest", "agent", {"k": k})


@pytest.fixture
def store(tmp_path):
    s = Store(tmp_path / "s.sqlite")
    yield s
    s.close()


def test_pages_concatenate_to_the_whole_table(store):
    _fill(store)
    rows, since = [], None
    while True:
        page = store.metrics_page("r", 0, since, limit=7)
        assert len(page.rows) <= 7
        rows += page.rows
        if page.next is None:
            break
        assert page.next == page.rows[-1]["step"]  # since_step is exclusive
        since = page.next
    assert rows == store.metrics("r", 0) and [r["step"] for r in rows] == list(range(50))

    # trajectory: limit counts rows (3 per step) and a page never splits a step
    traj, since = [], None
    while True:
        page = store.trajectory_page("r", 0, since, limit=10)
        assert len(page.rows) == 9 or page.next is None
        steps = [r["step"] for r in page.rows]
        assert all(steps.count(s) == 3 for s in steps)
        traj += page.rows
        if page.next is None:
            break
        since = page.next
    assert traj == store.trajectory("r", 0) and len(traj) == 150
    # a step with more agents than the limit still comes, alone
    assert len(store.trajectory_page("r", 0, None, limit=1).rows) == 3

    events, since = [], None
    while (page := store.events_page("r", since, limit=5)).next is not None:
        events += page.rows
        since = page.next
    events += page.rows
    assert [e["seq"] for e in events] == list(range(1, 13)) and events == store.events("r")
    assert store.metrics_page("r", 0, 49, limit=7) == ([], None)


def test_a_reader_is_not_held_up_by_an_open_write_transaction(store):
    _fill(store, steps=5)
    holding, release = threading.Event(), threading.Event()

    def writer():  # the writer's lock and an open write transaction, as a long commit has
        with store._lock:
            store._db.execute("BEGIN IMMEDIATE")
            store._db.execute("INSERT INTO metrics VALUES ('r', 0, 99, 9.9, '{}')")
            holding.set()
            release.wait(30)
            store._db.execute("COMMIT")

    th = threading.Thread(target=writer)
    th.start()
    try:
        assert holding.wait(10)
        got: list = []
        reader = threading.Thread(target=lambda: got.append(store.metrics("r", 0)))
        reader.start()
        reader.join(10)  # generous: blocked, it would wait for the writer's 30 s
        assert not reader.is_alive() and release.is_set() is False
        assert [m["step"] for m in got[0]] == [0, 1, 2, 3, 4]  # the last commit, not step 99
    finally:
        release.set()
        th.join()
    assert store.metrics("r", 0)[-1]["step"] == 99


def test_the_api_reads_while_the_writer_is_held(tmp_path, small):
    with TestClient(create_app(settings(tmp_path))) as c:
        rid = c.post("/api/runs", json={"scenario": small, "speed": "max"}).json()["id"]
        c.post(f"/api/runs/{rid}/step", json={"steps": 3})
        store = c.app.state.covcon.store
        holding, release = threading.Event(), threading.Event()

        def writer():
            with store._lock:
                holding.set()
                release.wait(30)

        th = threading.Thread(target=writer)
        th.start()
        try:
            assert holding.wait(10)
            got: list = []
            reader = threading.Thread(target=lambda: got.extend(
                c.get(f"/api/runs/{rid}/{what}") for what in ("metrics", "trajectory",
                                                               "events")))
            reader.start()
            reader.join(20)
            assert not reader.is_alive() and not release.is_set()
            assert [r.status_code for r in got] == [200, 200, 200]
            assert len(got[0].json()) == 4 and len(got[1].json()) == 16
        finally:
            release.set()
            th.join()


def test_paging_over_http_json_and_csv(tmp_path, small):
    with TestClient(create_app(settings(tmp_path))) as c:
        rid = c.post("/api/runs", json={"scenario": small, "speed": "max"}).json()["id"]
        c.post(f"/api/runs/{rid}/step", json={"steps": 20})
        full = c.get(f"/api/runs/{rid}/metrics")
        assert "x-next-since-step" not in full.headers and len(full.json()) == 21
        rows, url = [], f"/api/runs/{rid}/metrics?limit=6"
        while True:
            r = c.get(url)
            rows += r.json()
            if "x-next-since-step" not in r.headers:
                break
            url = f"/api/runs/{rid}/metrics?limit=6&since_step={r.headers['x-next-since-step']}"
        assert rows == full.json()

        r = c.get(f"/api/runs/{rid}/metrics?format=csv&limit=5&since_step=2")
        got = list(csv.DictReader(io.StringIO(r.text)))
        assert [int(g["step"]) for g in got] == [3, 4, 5, 6, 7]
        assert r.headers["x-next-since-step"] == "7"

        r = c.get(f"/api/runs/{rid}/trajectory?limit=9")  # 4 agents: two whole steps
        assert len(r.json()) == 8 and r.headers["x-next-since-step"] == "1"
        c.patch(f"/api/runs/{rid}/agents/a0", json={"health": 0.5})
        c.patch(f"/api/runs/{rid}/agents/a1", json={"health": 0.5})
        ev = c.get(f"/api/runs/{rid}/events?limit=1")
        nxt = ev.headers["x-next-since-seq"]
        rest = c.get(f"/api/runs/{rid}/events?since_seq={nxt}")
        assert ev.json() + rest.json() == c.get(f"/api/runs/{rid}/events").json()
        assert "x-next-since-seq" not in rest.headers


@pytest.mark.parametrize("query", ["epoch=99999999999999999999", f"epoch={2**63}",
                                   f"since_step={2**63}", "since_step=-1", "limit=0",
                                   "limit=1000001"])
def test_huge_query_integers_get_422(client, query, small):
    rid = client.post("/api/runs", json={"scenario": small}).json()["id"]
    for what in ("metrics", "trajectory"):
        assert client.get(f"/api/runs/{rid}/{what}?{query}").status_code == 422
    ev_query = query.replace("since_step", "since_seq").replace("epoch", "since_seq")
    assert client.get(f"/api/runs/{rid}/events?{ev_query}").status_code == 422
    # the largest accepted value is still a plain empty page
    assert client.get(f"/api/runs/{rid}/metrics?epoch={2**62}").json() == []


def test_one_lock_per_database_file(tmp_path):
    db = tmp_path / "x.sqlite"
    lock = DbLock(db).acquire()
    try:
        assert (tmp_path / "x.sqlite.lock").read_text().strip() == str(os.getpid())
        with pytest.raises(DatabaseInUse, match=f"pid {os.getpid()}"):
            DbLock(db).acquire()  # flock: refused in the same process too
    finally:
        lock.release()
    DbLock(db).acquire().release()  # released: free again
    (tmp_path / "x.sqlite.lock").write_text("999999999\n")  # left by a dead process
    DbLock(db).acquire().release()
    DbLock(":memory:").acquire().release()


def test_a_second_app_on_one_database_fails_and_changes_nothing(tmp_path, small):
    with TestClient(create_app(settings(tmp_path))) as first:
        rid = first.post("/api/runs", json={"scenario": small}).json()["id"]
        first.post(f"/api/runs/{rid}/start")
        with pytest.raises(DatabaseInUse, match=f"in use by another covcon serve \\(pid "
                                                f"{os.getpid()}"):
            with TestClient(create_app(settings(tmp_path))):
                pass
        assert first.get(f"/api/runs/{rid}").json()["status"] == "running"
        assert first.post(f"/api/runs/{rid}/pause").status_code == 200
    # the first one shut down: stopped (not interrupted), and the file is free again
    with TestClient(create_app(settings(tmp_path))) as again:
        assert again.get(f"/api/runs/{rid}").json()["status"] == "stopped"
