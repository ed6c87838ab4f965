"""``covcon db stats | prune | vacuum``: what the database holds, the retention policy
applied now, the file compacted (docs/storage.md)."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sqlite3
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ._common import add_retention_args, retention_overrides

_TABLES = ("runs", "events", "metrics", "trajectory", "commands", "scenarios", "sweeps")


def _db_path(args: argparse.Namespace) -> Path:
    """``--db``, else ``COVCON_DB``, else ``./covcon.sqlite`` (as ``covcon serve``)."""
    return Path(args.db or os.environ.get("COVCON_DB") or "covcon.sqlite")


def _existing(args: argparse.Namespace) -> Path:
    db = _db_path(args)
    if not db.is_file():
        raise ValueError(f"no database at {db} (--db PATH, or COVCON_DB)")
    return db


@contextlib.contextmanager
def _reader(db: Path) -> Iterator[sqlite3.Connection]:
    """A read-only connection (a running server's writes go on; this sees its last
    commit); sqlite's errors as one line."""
    try:
        conn = sqlite3.connect(db.resolve().as_uri() + "?mode=ro", uri=True, timeout=10.0)
    except sqlite3.Error as exc:
        raise ValueError(f"{db}: {exc}") from None
    try:
        yield conn
    except sqlite3.DatabaseError as exc:
        raise ValueError(f"{db}: {exc} (is it a CovCon database?)") from None
    finally:
        conn.close()


def _size(path: Path) -> int:
    try:
        return path.stat().st_size
    except FileNotFoundError:
        return 0


def _mb(n: float) -> str:
    return f"{n / 1e6:.2f} MB"


def stats(db: Path) -> dict[str, Any]:
    """Size on disk, per table rows and bytes, per run rows and kept rates."""
    from ..store._retention import stretches

    out: dict[str, Any] = {"db": str(db), "file_bytes": _size(db),
                           "wal_bytes": _size(Path(str(db) + "-wal"))}
    with _reader(db) as conn:
        page = conn.execute("PRAGMA page_size").fetchone()[0]
        pages = conn.execute("PRAGMA page_count").fetchone()[0]
        free = conn.execute("PRAGMA freelist_count").fetchone()[0]
        out.update(page_size=page, used_bytes=(pages - free) * page, free_bytes=free * page)
        names = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = "
                                            "'table'")}
        owner = dict(conn.execute("SELECT name, tbl_name FROM sqlite_master"))
        tables: dict[str, dict[str, Any]] = {}
        for t in _TABLES:
            if t in names:
                tables[t] = {"rows": conn.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0],
                             "bytes": None}
        try:  # dbstat: the pages of each table with its indexes
            for name, nbytes in conn.execute("SELECT name, SUM(pgsize) FROM dbstat GROUP BY "
                                             "name"):
                t = owner.get(name, name)
                if t in tables:
                    tables[t]["bytes"] = (tables[t]["bytes"] or 0) + int(nbytes)
            out["bytes_from"] = "dbstat"
        except sqlite3.OperationalError:  # a build without dbstat: the rows' own bytes
            for t, col in (("metrics", "LENGTH(body)"), ("trajectory",
                                                         "LENGTH(data) + LENGTH(ids)"),
                           ("events", "LENGTH(body)"), ("runs", "LENGTH(scenario) + "
                                                        "COALESCE(LENGTH(snapshot), 0)")):
                if t in tables:
                    tables[t]["bytes"] = int(conn.execute(
                        f"SELECT COALESCE(SUM({col}), 0) + 40 * COUNT(*) FROM {t}"
                    ).fetchone()[0])
            out["bytes_from"] = "estimate"
        out["tables"] = tables
        runs = []
        if {"runs", "metrics", "trajectory", "events"} <= names:
            for rid, name, status, steps in conn.execute(
                    "SELECT id, name, status, steps FROM runs ORDER BY created"):
                run: dict[str, Any] = {
                    "id": rid, "name": name, "status": status, "steps": steps,
                    "events": conn.execute("SELECT COUNT(*) FROM events WHERE run_id = ?",
                                           (rid,)).fetchone()[0], "epochs": []}
                epochs = sorted({e for (e,) in conn.execute(
                    "SELECT DISTINCT epoch FROM metrics WHERE run_id = ? UNION SELECT "
                    "DISTINCT epoch FROM trajectory WHERE run_id = ?", (rid, rid))})
                for e in epochs:
                    ep: dict[str, Any] = {"epoch": e}
                    for t in ("metrics", "trajectory"):
                        steps_ = [k for (k,) in conn.execute(
                            f"SELECT step FROM {t} WHERE run_id = ? AND epoch = ? ORDER BY "
                            f"step", (rid, e))]
                        ep[t] = {"rows": len(steps_), "kept": [list(s) for s in
                                                               stretches(steps_)]}
                    run["epochs"].append(ep)
                runs.append(run)
        out["runs"] = runs
    return out


def _print_stats(s: dict[str, Any]) -> None:
    print(f"{s['db']}: {_mb(s['file_bytes'] + s['wal_bytes'])} on disk (file "
          f"{_mb(s['file_bytes'])}, WAL {_mb(s['wal_bytes'])}); data {_mb(s['used_bytes'])}, "
          f"free pages {_mb(s['free_bytes'])} (covcon db vacuum returns them)")
    print(f"{'table':<12}{'rows':>12}{'bytes':>16}   ({s['bytes_from']})")
    for t, v in s["tables"].items():
        b = "?" if v["bytes"] is None else _mb(v["bytes"])
        print(f"{t:<12}{v['rows']:>12}{b:>16}")
    for r in s["runs"]:
        print(f"run {r['id']} {r['name']!r} {r['status']}: {r['steps']} steps, "
              f"{r['events']} events")
        for ep in r["epochs"]:
            for t in ("metrics", "trajectory"):
                kept = ", ".join(f"{a}-{b} every {e}" for a, b, e in ep[t]["kept"]) or "none"
                print(f"  epoch {ep['epoch']} {t}: {ep[t]['rows']} rows; kept {kept}")


def _stats(args: argparse.Namespace) -> int:
    s = stats(_existing(args))
    if args.json:
        print(json.dumps(s, indent=1))
    else:
        _print_stats(s)
    return 0


def _policy(args: argparse.Namespace, db: Path) -> Any:
    from .._settings import Settings
    from ..store import Policy

    overrides = {k: v for k, v in retention_overrides(args).items() if v is not None}
    try:
        settings = Settings(db=db, **overrides)
    except Exception as exc:  # pydantic's message names the setting
        errors = getattr(exc, "errors", None)
        if errors is None:
            raise ValueError(str(exc)) from None
        raise ValueError("; ".join(
            f"COVCON_{'_'.join(map(str, e['loc'])).upper()}: {e['msg']}"
            + (f" (got {e['input']!r})" if isinstance(e.get("input"), str | int | float)
               else "") for e in errors())) from None
    return Policy.from_settings(settings)


def _prune(args: argparse.Namespace) -> int:
    from ..store import DbLock, Store, prune

    db = _existing(args)
    policy = _policy(args, db)
    lock = DbLock(db)
    if not args.dry_run:  # the server prunes by itself; two pruners would only collide
        try:
            lock.acquire()
        except OSError as exc:
            raise OSError(f"{exc}; a running server applies the policy itself every "
                          f"{policy.interval_s:g} s (covcon db prune --dry-run says what "
                          f"it would do)") from None
    try:
        store = Store(db)
        try:
            report = prune(store, policy, dry_run=args.dry_run)
        finally:
            store.close()
    except sqlite3.DatabaseError as exc:
        raise ValueError(f"{db}: {exc}") from None
    finally:
        lock.release()
    if args.json:
        print(json.dumps(report.as_dict(), indent=1))
        return 0
    verb = "would delete" if args.dry_run else "deleted"
    print(f"policy: {policy.describe()}")
    print(f"{verb} {report.deleted['metrics']} metrics rows, "
          f"{report.deleted['trajectory']} trajectory rows and {report.deleted['commands']} "
          f"command rows (events and each epoch's first "
          f"and last step are kept); data {_mb(report.used_before)} -> "
          f"{'about ' if args.dry_run else ''}{_mb(report.used_after)}")
    if not args.dry_run:
        print(f"{report.transactions} transactions, the longest held the lock "
              f"{report.longest_hold_s * 1e3:.1f} ms; covcon db vacuum returns the freed "
              f"pages to the disk")
    if report.over_cap:
        print("the data is still over the file cap: what is left is events, runs and each "
              "epoch's first and last step")
    return 0


def _vacuum(args: argparse.Namespace) -> int:
    from ..store import DbLock

    db = _existing(args)
    before = _size(db) + _size(Path(str(db) + "-wal"))
    if args.into:  # online: a compact copy from a read transaction; the server goes on
        target = Path(args.into)
        if target.exists():
            raise ValueError(f"--into {target}: exists (VACUUM INTO writes a new file)")
        with _reader(db) as conn:
            try:
                conn.execute("VACUUM INTO ?", (str(target),))
            except sqlite3.OperationalError as exc:
                raise ValueError(f"VACUUM INTO {target}: {exc}") from None
        print(f"{db} ({_mb(before)}) copied compact into {target} ({_mb(_size(target))}); "
              f"swap it in once the server is stopped")
        return 0
    try:
        lock = DbLock(db).acquire()
    except OSError as exc:
        raise OSError(f"{exc}: VACUUM rewrites the whole file under an exclusive lock, "
                      f"holding up every live run's writes until it is done; stop the "
                      f"server first, or copy it online with --into FILE") from None
    try:
        conn = sqlite3.connect(db, isolation_level=None, timeout=10.0)
        try:
            conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
            conn.execute("VACUUM")
            conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        except sqlite3.Error as exc:
            raise ValueError(f"VACUUM {db}: {exc} (it needs about the file's size free "
                             f"on disk)") from None
        finally:
            conn.close()
    finally:
        lock.release()
    after = _size(db) + _size(Path(str(db) + "-wal"))
    print(f"{db}: {_mb(before)} -> {_mb(after)}")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    db = sub.add_parser("db", help="the database: stats, prune (the retention policy now), "
                                   "vacuum")
    cmds = db.add_subparsers(dest="db_command", required=True, parser_class=type(db))

    def with_db(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
        p.add_argument("--db", default=None, help="SQLite file (default COVCON_DB, else "
                       "./covcon.sqlite)")
        return p

    st = with_db(cmds.add_parser("stats", help="size on disk, rows and bytes per table, "
                                 "rows and kept rates per run"))
    st.add_argument("--json", action="store_true", help="as JSON")
    st.set_defaults(func=_stats)
    pr = with_db(cmds.add_parser("prune", help="apply the retention policy now (not while "
                                 "a server holds the database: it does so itself)"))
    pr.add_argument("--dry-run", action="store_true", help="say what would go, change "
                    "nothing")
    pr.add_argument("--json", action="store_true", help="the report as JSON")
    add_retention_args(pr)
    pr.set_defaults(func=_prune)
    va = with_db(cmds.add_parser("vacuum", help="compact the file (not while a server "
                                 "holds it; --into FILE: a compact copy, online)"))
    va.add_argument("--into", default=None, metavar="FILE",
                    help="write a compact copy instead (works while the server runs)")
    va.set_defaults(func=_vacuum)
