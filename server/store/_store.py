"""The SQLite store: scenarios, runs, events, per-step metrics, trajectories, sweeps.

One file, WAL journal, one writing connection shared by the server's threads behind a lock
(SQLite serialises writers anyway). The exports (metrics, trajectory, events) read through
read-only connections of their own, so a long write never holds up a download (WAL
readers see the last commit and take no lock the writer holds); a ``:memory:`` database
has a single connection, so it reads through the writer's. Exports come in pages
(:class:`Page`) of at most ``MAX_PAGE_ROWS`` rows. One server per file: :class:`DbLock`
holds ``<db>.lock``. The schema is versioned in ``schema_version``;
``_MIGRATIONS[k]`` upgrades version k to k + 1, so an old file opens on a new server.

Each event keeps the run's epoch and the engine's step when it happened (schema 2), so
that a replay (``server.replay``) re-applies an edit where it was applied live; a forked
run keeps its ``parent``, ``parent_epoch`` and ``parent_step``.

Trajectories are stored at most every ``trajectory_every`` steps (decimation, default
every step up to 20 Hz, see :func:`trajectory_stride`); metrics are stored every step.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import math
import os
import queue
import sqlite3
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from .._vocab import LIVE_STATUSES

__all__ = ["MAX_PAGE_ROWS", "PAGE_ROWS", "SCHEMA_VERSION", "DatabaseInUse", "DbLock", "DiskFull",
           "Json", "Page", "Store", "trajectory_stride"]

PAGE_ROWS = 100_000  #: rows of an export page unless the client asks (``?limit=``)
MAX_PAGE_ROWS = 1_000_000  #: the most rows one page may have

SCHEMA_VERSION = 3
WAL_LIMIT_BYTES = 16_000_000  #: the WAL is cut back to this when it starts over

_MIGRATIONS: dict[int, str] = {
    0: """
    CREATE TABLE scenarios (
        id TEXT PRIMARY KEY, name TEXT NOT NULL, created REAL NOT NULL, body TEXT NOT NULL);
    CREATE TABLE runs (
        id TEXT PRIMARY KEY, name TEXT NOT NULL, preset TEXT, scenario_id TEXT,
        scenario TEXT NOT NULL, seed INTEGER NOT NULL, fleet TEXT NOT NULL,
        speed TEXT NOT NULL, status TEXT NOT NULL, epoch INTEGER NOT NULL DEFAULT 0,
        t REAL NOT NULL DEFAULT 0, steps INTEGER NOT NULL DEFAULT 0,
        created REAL NOT NULL, updated REAL NOT NULL, snapshot TEXT, summary TEXT);
    CREATE TABLE events (
        run_id TEXT NOT NULL, seq INTEGER NOT NULL, wall REAL NOT NULL, t REAL NOT NULL,
        source TEXT NOT NULL, kind TEXT NOT NULL, body TEXT NOT NULL,
        PRIMARY KEY (run_id, seq));
    CREATE TABLE metrics (
        run_id TEXT NOT NULL, epoch INTEGER NOT NULL, step INTEGER NOT NULL, t REAL NOT NULL,
        body TEXT NOT NULL, PRIMARY KEY (run_id, epoch, step));
    CREATE TABLE trajectory (
        run_id TEXT NOT NULL, epoch INTEGER NOT NULL, step INTEGER NOT NULL, t REAL NOT NULL,
        ids TEXT NOT NULL, data BLOB NOT NULL, PRIMARY KEY (run_id, epoch, step));
    CREATE TABLE sweeps (
        id TEXT PRIMARY KEY, preset TEXT NOT NULL, created REAL NOT NULL,
        status TEXT NOT NULL, request TEXT NOT NULL, total INTEGER NOT NULL,
        done INTEGER NOT NULL DEFAULT 0, results TEXT NOT NULL DEFAULT '[]',
        mean TEXT, error TEXT);
    """,
    # replay and fork (issue 30): each event's (epoch, step) of the engine when it was
    # recorded (null in older files: replay infers them from t and the resets), and a
    # forked run's parent run, epoch and step
    1: """
    ALTER TABLE events ADD COLUMN epoch INTEGER;
    ALTER TABLE events ADD COLUMN step INTEGER;
    ALTER TABLE runs ADD COLUMN parent TEXT;
    ALTER TABLE runs ADD COLUMN parent_epoch INTEGER;
    ALTER TABLE runs ADD COLUMN parent_step INTEGER;
    """,
    # the commands sent to external agents (issue 30): per run epoch and engine step (the
    # step a command was computed from), what the bridge sent its vehicles then, by agent
    2: """
    CREATE TABLE commands (
        run_id TEXT NOT NULL, epoch INTEGER NOT NULL, step INTEGER NOT NULL, t REAL NOT NULL,
        wall REAL NOT NULL, body TEXT NOT NULL, PRIMARY KEY (run_id, epoch, step));
    """,
}

_RUN_SUMMARY = ("id, name, preset, scenario_id, seed, fleet, speed, status, epoch, t, steps, "
                "created, updated, parent, parent_epoch, parent_step")
TRAJ_FIELDS = ("x", "y", "z", "yaw", "vx", "vy")


def trajectory_stride(dt: float, max_rate_hz: float = 20.0) -> int:
    """Store every k-th step so stored trajectories are at most ``max_rate_hz``."""
    return max(1, math.ceil(1.0 / (dt * max_rate_hz) - 1e-9))


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


class Json(str):
    """JSON text encoded already, NaN and infinity as null (a wire model's
    ``model_dump_json()``): stored as it is (a 100-agent state walked by :func:`_clean`
    took 2 ms, a third of a pause's own time)."""


def dumps(value: Any) -> str:
    """JSON without NaN / infinity (written as null); :class:`Json` as it is."""
    if isinstance(value, Json):
        return value
    return json.dumps(_clean(value), separators=(",", ":"))


class Page(NamedTuple):
    """One page of an export: ``rows``, and ``next``, the ``since_*`` value that fetches
    the rest (the last step / seq in ``rows``), or None when nothing is left."""

    rows: list[dict]
    next: int | None


def _page(rows: list[dict], limit: int | None, key: str) -> Page:
    """``rows`` (fetched with ``LIMIT limit + 1``) as a page of at most ``limit``, whose
    ``next`` is the last row's ``key`` when more are left."""
    if limit is not None and len(rows) > limit:
        del rows[limit:]
        return Page(rows, rows[-1][key])
    return Page(rows, None)


def _dicts(cur: sqlite3.Cursor) -> list[dict]:
    cols = [c[0] for c in cur.description]
    return [dict(zip(cols, r, strict=True)) for r in cur.fetchall()]


class DatabaseInUse(OSError):
    """Another process holds the database's lock file (another ``covcon serve``)."""


class DiskFull(OSError):
    """A write the database could not take: the disk is full (``SQLITE_FULL``, ``ENOSPC``)
    or the file reached its size cap (``max_page_count``). The transaction was rolled back;
    everything committed before it is kept. HTTP 507."""

    def __init__(self, cause: str) -> None:
        super().__init__(errno.ENOSPC, f"the database is full ({cause}); nothing stored was "
                                       f"lost: free disk space (or prune: covcon db prune) "
                                       f"and resume")
        self.cause = cause


_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


def _full_cause(exc: BaseException) -> str | None:
    """What made a write fail for want of space (None: something else)."""
    if isinstance(exc, DiskFull):
        return exc.cause
    if isinstance(exc, sqlite3.OperationalError) and (
            getattr(exc, "sqlite_errorcode", None) == sqlite3.SQLITE_FULL
            or "database or disk is full" in str(exc)):
        return f"SQLITE_FULL: {exc}"
    if isinstance(exc, OSError) and exc.errno in _FULL_ERRNOS:
        return f"{errno.errorcode.get(exc.errno or 0, 'OSError')}: {exc.strerror}"
    return None


class DbLock:
    """An exclusive ``flock`` on ``<db>.lock`` (e.g. ``covcon.sqlite.lock``) holding the
    owner's pid: one server per database file. The kernel drops the lock when its holder
    exits, however it exits, so a file left by a dead process blocks nothing. ``flock``
    locks belong to an open file, so a second lock in the same process is refused too.
    The file is left in place (emptied) on release: unlinking it would let two processes
    each lock a different file of the same name."""

    def __init__(self, db: str | Path) -> None:
        self.db = str(db)
        self.path = None if self.db == ":memory:" else Path(self.db + ".lock")
        self._fd: int | None = None

    def acquire(self) -> DbLock:
        """Take the lock (a ``:memory:`` database needs none); :class:`DatabaseInUse`
        naming the holder's pid when another holds it. Returns self."""
        if self.path is None or self._fd is not None:
            return self
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise DatabaseInUse(f"database {self.db} is in use by another covcon serve (pid "
                                f"{holder}, lock {self.path}); stop it or pass another --db"
                                ) from None
        except BaseException:
            os.close(fd)
            raise
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        fd, self._fd = self._fd, None
        if fd is not None:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
            os.close(fd)  # closing the file drops the flock


class Store:
    """Thread-safe access to the CovCon database file."""

    def __init__(self, path: str | Path) -> None:
        self.path = str(path)
        if self.path != ":memory:":
            Path(self.path).parent.mkdir(parents=True, exist_ok=True)
        self._lock = threading.RLock()
        self._db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=NORMAL")
        self._db.execute("PRAGMA foreign_keys=ON")
        self._migrate()
        # idle read-only connections: one per concurrent reader, made on demand
        self._readers: queue.SimpleQueue[sqlite3.Connection] = queue.SimpleQueue()
        self._all_readers: list[sqlite3.Connection] = []
        self._readers_lock = threading.Lock()
        self._closed = False
        #: called (on the writer's thread) when a write finds the database full
        self.on_full: Callable[[], None] | None = None
        self._checkpointer: sqlite3.Connection | None = None

    # --- schema ----------------------------------------------------------------------------
    def _migrate(self) -> None:
        with self._lock:
            self._db.execute("CREATE TABLE IF NOT EXISTS schema_version (version INTEGER)")
            row = self._db.execute("SELECT version FROM schema_version").fetchone()
            version = row[0] if row else 0
            if version > SCHEMA_VERSION:
                raise RuntimeError(f"{self.path}: schema version {version} is newer than this "
                                   f"server's {SCHEMA_VERSION}")
            while version < SCHEMA_VERSION:
                self._db.execute("BEGIN")
                for stmt in _MIGRATIONS[version].split(";"):
                    if stmt.strip():
                        self._db.execute(stmt)
                version += 1
                self._db.execute("DELETE FROM schema_version")
                self._db.execute("INSERT INTO schema_version VALUES (?)", (version,))
                self._db.execute("COMMIT")

    def schema_version(self) -> int:
        with self._lock:
            return int(self._db.execute("SELECT version FROM schema_version").fetchone()[0])

    def close(self) -> None:
        with self._readers_lock:
            self._closed = True
            for conn in self._all_readers:
                conn.close()
            if self._checkpointer is not None:
                self._checkpointer.close()
        with self._lock:
            self._db.close()

    def _tx(self, statements: Iterable[tuple[str, Sequence[Any]]]) -> None:
        """One transaction; :class:`DiskFull` (rolled back) when the file cannot grow."""
        with self._lock:
            self._db.execute("BEGIN")
            try:
                for sql, args in statements:
                    self._db.execute(sql, args)
                self._db.execute("COMMIT")
            except BaseException as exc:
                if self._db.in_transaction:
                    self._db.execute("ROLLBACK")
                cause = _full_cause(exc)
                if cause is not None and self.on_full is not None:
                    self.on_full()
                if cause is not None and not isinstance(exc, DiskFull):
                    raise DiskFull(cause) from exc
                raise

    def _rows(self, sql: str, args: Sequence[Any] = ()) -> list[dict]:
        with self._lock:
            return _dicts(self._db.execute(sql, args))

    @contextlib.contextmanager
    def _reading(self) -> Iterator[sqlite3.Connection]:
        """A read-only connection for this thread's query, never the writer's lock (a
        ``:memory:`` database has only the writer's connection: it is used under the
        lock)."""
        if self.path == ":memory:":
            with self._lock:
                yield self._db
            return
        try:
            conn = self._readers.get_nowait()
        except queue.Empty:
            uri = Path(self.path).resolve().as_uri() + "?mode=ro"
            conn = sqlite3.connect(uri, uri=True, check_same_thread=False,
                                   isolation_level=None, timeout=10.0)
            with self._readers_lock:  # not the writer's lock: a reader never waits for it
                if self._closed:
                    conn.close()
                    raise sqlite3.ProgrammingError("the store is closed") from None
                self._all_readers.append(conn)
        try:
            yield conn
        finally:
            self._readers.put(conn)

    def _read_rows(self, sql: str, args: Sequence[Any] = ()) -> list[dict]:
        with self._reading() as conn:
            return _dicts(conn.execute(sql, args))

    def _one(self, table: str, key: str, json_cols: tuple[str, ...]) -> dict | None:
        """The row of ``table`` with id ``key``, its JSON columns decoded; None if absent."""
        rows = self._rows(f"SELECT * FROM {table} WHERE id = ?", (key,))
        if not rows:
            return None
        row = rows[0]
        for k in json_cols:
            if row.get(k) is not None:
                row[k] = json.loads(row[k])
        return row

    def _update(self, table: str, key: str, fields: dict[str, Any],
                json_cols: tuple[str, ...]) -> None:
        """Set ``fields`` of the row of ``table`` with id ``key`` (JSON columns encoded)."""
        cols = ", ".join(f"{k} = ?" for k in fields)
        args = [dumps(v) if k in json_cols else v for k, v in fields.items()]
        self._tx([(f"UPDATE {table} SET {cols} WHERE id = ?", (*args, key))])

    # --- scenarios -------------------------------------------------------------------------
    def add_scenario(self, sid: str, name: str, body: dict) -> None:
        self._tx([("INSERT INTO scenarios VALUES (?, ?, ?, ?)",
                   (sid, name, time.time(), dumps(body)))])

    def scenarios(self) -> list[dict]:
        return self._rows("SELECT id, name, created FROM scenarios ORDER BY created")

    def scenario(self, sid: str) -> dict | None:
        rows = self._rows("SELECT * FROM scenarios WHERE id = ?", (sid,))
        if not rows:
            return None
        row = rows[0]
        row["body"] = json.loads(row["body"])
        return row

    # --- runs ------------------------------------------------------------------------------
    def add_run(self, run: dict) -> None:
        now = time.time()
        self._tx([("INSERT INTO runs (id, name, preset, scenario_id, scenario, seed, fleet, "
                   "speed, status, created, updated, parent, parent_epoch, parent_step) "
                   "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                   (run["id"], run["name"], run.get("preset"), run.get("scenario_id"),
                    dumps(run["scenario"]), run["seed"], run["fleet"], str(run["speed"]),
                    run["status"], now, now, run.get("parent"), run.get("parent_epoch"),
                    run.get("parent_step")))])

    def update_run(self, rid: str, **fields: Any) -> None:
        self._update("runs", rid, {**fields, "updated": time.time()}, ("snapshot", "summary"))

    def runs(self) -> list[dict]:
        """Every run's summary (no scenario or snapshot), oldest first."""
        return self._read_rows(f"SELECT {_RUN_SUMMARY} FROM runs ORDER BY created")

    def run_summary(self, rid: str) -> dict | None:
        """One run's summary row (as in :meth:`runs`); read without the writer's lock, so
        a command's reply does not wait for the engine's writes."""
        rows = self._read_rows(f"SELECT {_RUN_SUMMARY} FROM runs WHERE id = ?", (rid,))
        return rows[0] if rows else None

    def run(self, rid: str) -> dict | None:
        return self._one("runs", rid, ("scenario", "snapshot", "summary"))

    def run_epoch(self, rid: str) -> int | None:
        """The run's current epoch (None: no such run), read without the writer's lock."""
        rows = self._read_rows("SELECT epoch FROM runs WHERE id = ?", (rid,))
        return int(rows[0]["epoch"]) if rows else None

    def mark_interrupted(self) -> int:
        """Runs left live by a server that died: ``interrupted``. Returns how many."""
        with self._lock:
            cur = self._db.execute(
                f"UPDATE runs SET status = 'interrupted', updated = ? WHERE status IN "
                f"({', '.join('?' * len(LIVE_STATUSES))})", (time.time(), *LIVE_STATUSES))
            return cur.rowcount

    # --- per-step data ---------------------------------------------------------------------
    def append_steps(self, rid: str, epoch: int, metrics: Sequence[tuple[int, float, dict]],
                     trajectory: Sequence[tuple[int, float, Sequence[str], np.ndarray]],
                     t: float, steps: int, snapshot: dict | Json | None = None) -> None:
        """One transaction: metrics rows, trajectory rows and the run's progress."""
        stmts: list[tuple[str, Sequence[Any]]] = [
            ("INSERT OR REPLACE INTO metrics VALUES (?, ?, ?, ?, ?)",
             (rid, epoch, k, tk, dumps(m))) for k, tk, m in metrics]
        stmts += [("INSERT OR REPLACE INTO trajectory VALUES (?, ?, ?, ?, ?, ?)",
                   (rid, epoch, k, tk, dumps(list(ids)),
                    np.ascontiguousarray(arr, dtype=np.float32).tobytes()))
                  for k, tk, ids, arr in trajectory]
        upd = "UPDATE runs SET t = ?, steps = ?, updated = ?"
        args: list[Any] = [t, steps, time.time()]
        if snapshot is not None:
            upd += ", snapshot = ?"
            args.append(dumps(snapshot))
        stmts.append((upd + " WHERE id = ?", (*args, rid)))
        self._tx(stmts)

    def add_commands(self, rid: str, rows: Sequence[tuple[int, int, float, float, dict]]
                     ) -> None:
        """The commands sent to external agents, one transaction: rows ``(epoch, step, t,
        wall, body)``, ``body`` the commands of that step by agent id (the wire model
        ``ZCmd``'s JSON). A step already stored takes in the agents sent again (the
        newest command of an agent wins)."""
        if not rows:
            return
        merged: dict[tuple[int, int], tuple[float, float, dict]] = {}
        for epoch, k, tk, wall, body in rows:
            old = merged.get((epoch, k))
            merged[(epoch, k)] = (tk, wall, body if old is None else {**old[2], **body})
        with self._lock:
            have = {}
            for (epoch, k) in merged:
                row = self._db.execute("SELECT body FROM commands WHERE run_id = ? AND "
                                       "epoch = ? AND step = ?", (rid, epoch, k)).fetchone()
                if row is not None:
                    have[(epoch, k)] = json.loads(row[0])
            self._tx([("INSERT OR REPLACE INTO commands VALUES (?, ?, ?, ?, ?, ?)",
                       (rid, epoch, k, tk, wall, dumps({**have.get((epoch, k), {}), **body})))
                      for (epoch, k), (tk, wall, body) in merged.items()])

    def commands(self, rid: str, epoch: int, since_step: int | None = None,
                 limit: int | None = None) -> list[dict]:
        """The stored commands of the epoch with ``step > since_step``, in step order:
        ``{"step", "t", "wall", "agents": {id: cmd}}``."""
        rows = self._read_rows(
            "SELECT step, t, wall, body FROM commands WHERE run_id = ? AND epoch = ? AND "
            "step > ? ORDER BY step LIMIT ?",
            (rid, epoch, -1 if since_step is None else since_step, -1 if limit is None
             else limit))
        return [{"step": r["step"], "t": r["t"], "wall": r["wall"],
                 "agents": json.loads(r["body"])} for r in rows]

    def metrics(self, rid: str, epoch: int) -> list[dict]:
        """Every metrics row of the epoch (see :meth:`metrics_page` for pages)."""
        return self.metrics_page(rid, epoch, limit=None).rows

    def metrics_page(self, rid: str, epoch: int, since_step: int | None = None,
                     limit: int | None = PAGE_ROWS) -> Page:
        """Metrics rows with ``step > since_step`` (all: None), at most ``limit`` (None: no
        limit), in step order."""
        rows = self._read_rows(
            "SELECT step, t, body FROM metrics WHERE run_id = ? AND epoch = ? AND step > ? "
            "ORDER BY step LIMIT ?", (rid, epoch, -1 if since_step is None else since_step,
                                      -1 if limit is None else limit + 1))
        return _page([{"step": r["step"], "t": r["t"], **json.loads(r["body"])} for r in rows],
                     limit, "step")

    def trajectory(self, rid: str, epoch: int) -> list[dict]:
        """Every trajectory row (one per agent per stored step) of the epoch."""
        return self.trajectory_page(rid, epoch, limit=None).rows

    def trajectory_page(self, rid: str, epoch: int, since_step: int | None = None,
                        limit: int | None = PAGE_ROWS) -> Page:
        """Trajectory rows (one per agent per stored step) of the stored steps with ``step >
        since_step``, in step order. ``limit`` counts rows, but a page holds whole steps:
        at most ``limit`` rows, or the one step when a step alone has more."""
        out: list[dict] = []
        nxt = None
        with self._reading() as conn:
            cur = conn.execute("SELECT step, t, ids, data FROM trajectory WHERE run_id = ? AND "
                               "epoch = ? AND step > ? ORDER BY step",
                               (rid, epoch, -1 if since_step is None else since_step))
            try:
                for step, t, ids_text, data in cur:
                    ids = json.loads(ids_text)
                    if limit is not None and out and len(out) + len(ids) > limit:
                        nxt = out[-1]["step"]
                        break
                    arr = np.frombuffer(data, dtype=np.float32).reshape(len(ids),
                                                                       len(TRAJ_FIELDS))
                    for agent, vals in zip(ids, arr.tolist(), strict=True):
                        out.append({"step": step, "t": t, "agent": agent,
                                    **dict(zip(TRAJ_FIELDS, vals, strict=True))})
            finally:
                cur.close()  # ends the read transaction of a page cut short
        return Page(out, nxt)

    def trajectory_steps(self, rid: str, epoch: int, since_step: int | None = None,
                         limit: int = 4096) -> list[tuple[int, float, list[str], np.ndarray]]:
        """Stored steps with ``step > since_step`` as ``(step, t, ids, rows)``, ``rows``
        ``(N, 6)`` float32 in :data:`TRAJ_FIELDS` order; at most ``limit`` steps, in step
        order (the MCAP export reads them without making a dict per agent)."""
        with self._reading() as conn:
            rows = conn.execute(
                "SELECT step, t, ids, data FROM trajectory WHERE run_id = ? AND epoch = ? AND "
                "step > ? ORDER BY step LIMIT ?",
                (rid, epoch, -1 if since_step is None else since_step, limit)).fetchall()
        out = []
        for step, t, ids_text, data in rows:
            ids = json.loads(ids_text)
            out.append((int(step), float(t), ids, np.frombuffer(data, dtype=np.float32)
                        .reshape(len(ids), len(TRAJ_FIELDS))))
        return out

    # --- events ----------------------------------------------------------------------------
    def add_event(self, rid: str, t: float, source: str, kind: str, body: dict,
                  epoch: int | None = None, step: int | None = None) -> int:
        """Record an event at run time ``t`` s; ``epoch`` and ``step``: the engine's when it
        happened (replay re-applies an edit there)."""
        with self._lock:
            seq = self._db.execute("SELECT COALESCE(MAX(seq), 0) + 1 FROM events WHERE "
                                   "run_id = ?", (rid,)).fetchone()[0]
            self._tx([("INSERT INTO events (run_id, seq, wall, t, source, kind, body, epoch, "
                       "step) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                       (rid, seq, time.time(), t, source, kind, dumps(body), epoch, step))])
            return int(seq)

    def events(self, rid: str) -> list[dict]:
        """Every event of the run, in order."""
        return self.events_page(rid, limit=None).rows

    def events_page(self, rid: str, since_seq: int | None = None,
                    limit: int | None = PAGE_ROWS) -> Page:
        """Events with ``seq > since_seq`` (all: None), at most ``limit``, in order."""
        rows = self._read_rows(
            "SELECT seq, wall, t, source, kind, body, epoch, step FROM events WHERE run_id = ? "
            "AND seq > ? "
            "ORDER BY seq LIMIT ?", (rid, -1 if since_seq is None else since_seq,
                                     -1 if limit is None else limit + 1))
        for r in rows:
            r["body"] = json.loads(r["body"])
        return _page(rows, limit, "seq")

    # --- sweeps ----------------------------------------------------------------------------
    def add_sweep(self, sid: str, preset: str, request: dict, total: int,
                  status: str = "running") -> None:
        self._tx([("INSERT INTO sweeps (id, preset, created, status, request, total) VALUES "
                   "(?, ?, ?, ?, ?, ?)", (sid, preset, time.time(), status, dumps(request),
                                          total))])

    def update_sweep(self, sid: str, **fields: Any) -> None:
        self._update("sweeps", sid, fields, ("results", "mean"))

    def sweep(self, sid: str) -> dict | None:
        return self._one("sweeps", sid, ("request", "results", "mean"))

    def sweeps(self) -> list[dict]:
        return self._rows("SELECT id, preset, created, status, total, done FROM sweeps "
                          "ORDER BY created")

    def mark_sweeps_interrupted(self) -> None:
        """Sweeps left running or queued by a server that died: ``interrupted``."""
        self._tx([("UPDATE sweeps SET status = 'interrupted' WHERE status IN ('running', "
                   "'queued')", ())])

    # --- retention (server/store/_retention.py decides; these read and delete) --------------
    def query(self, sql: str, args: Sequence[Any] = ()) -> list[dict]:
        """Rows of a read-only query, through a reader connection (never the writer's
        lock, except on a ``:memory:`` database)."""
        return self._read_rows(sql, args)

    def delete_steps(self, table: str, rid: str, epoch: int, steps: Sequence[int]) -> float:
        """Delete the rows of ``steps`` of one run epoch from ``metrics``, ``trajectory``
        or ``commands`` in one short transaction; returns how long the writer's lock was
        held, s."""
        if table not in ("metrics", "trajectory", "commands"):
            raise ValueError(f"not a per-step table: {table}")
        marks = ", ".join("?" * len(steps))
        with self._lock:
            t0 = time.perf_counter()
            self._tx([(f"DELETE FROM {table} WHERE run_id = ? AND epoch = ? AND step IN "
                       f"({marks})", (rid, epoch, *steps))])
            return time.perf_counter() - t0

    def kept_rates(self, rid: str, epoch: int, table: str = "trajectory"
                   ) -> list[tuple[int, int, int]]:
        """Which stretches of a run epoch are stored at which stride: ``(first_step,
        last_step, every)``, in step order, derived from the stored steps' gaps (``every``
        1: every step; a trajectory stored every ``trajectory_stride`` steps says so; a
        stretch the retention policy thinned says its coarser stride). Empty: nothing
        stored."""
        from ._retention import stretches

        if table not in ("metrics", "trajectory"):
            raise ValueError(f"not a per-step table: {table}")
        rows = self._read_rows(f"SELECT step FROM {table} WHERE run_id = ? AND epoch = ? "
                               f"ORDER BY step", (rid, epoch))
        return stretches([r["step"] for r in rows])

    def offload_checkpoints(self) -> None:
        """The writer's commits stop copying the WAL into the file (``wal_autocheckpoint``
        off: a commit that crossed 1,000 pages did it, holding the writer's lock for tens
        of ms); whoever calls this calls :meth:`checkpoint` every second or so."""
        if self.path != ":memory:":
            with self._lock:
                self._db.execute("PRAGMA wal_autocheckpoint = 0")
                # a WAL that a burst of writes grew is cut back to this when it starts over
                self._db.execute(f"PRAGMA journal_size_limit = {WAL_LIMIT_BYTES}")

    def checkpoint(self) -> None:
        """A PASSIVE checkpoint on a connection of its own: copies what readers allow of
        the WAL into the file, never taking the writer's lock (SQLite lets it run beside
        a writer); the writer starts the WAL over once all of it is copied."""
        if self.path == ":memory:":
            return
        with self._readers_lock:
            if self._closed:
                return
            if self._checkpointer is None:
                self._checkpointer = sqlite3.connect(self.path, check_same_thread=False,
                                                     isolation_level=None, timeout=10.0)
            self._checkpointer.execute("PRAGMA wal_checkpoint(PASSIVE)").fetchall()

    def size(self) -> dict[str, int]:
        """Bytes on disk: ``file``, ``wal`` and their ``total``; ``used``, the pages that
        hold data (the rest are free pages that later writes reuse, or VACUUM returns)."""
        if self.path == ":memory:":
            file = wal = 0
        else:
            file = _file_size(self.path)
            wal = _file_size(self.path + "-wal")
        with self._reading() as conn:
            page = conn.execute("PRAGMA page_size").fetchone()[0]
            pages = conn.execute("PRAGMA page_count").fetchone()[0]
            free = conn.execute("PRAGMA freelist_count").fetchone()[0]
        return {"file": file, "wal": wal, "total": file + wal, "used": (pages - free) * page}


def _file_size(path: str) -> int:
    try:
        return os.stat(path).st_size
    except FileNotFoundError:
        return 0
