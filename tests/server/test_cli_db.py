"""``covcon db stats | prune | vacuum``: sizes and kept rates, a dry run that changes
nothing, a vacuum that shrinks the file and refuses a file a server holds, one-line
errors."""

import json

import pytest

from covcon.server.cli import main
from covcon.server.store import DbLock, Store

from .test_retention import fill, steps_of


@pytest.fixture
def db(tmp_path):
    path = tmp_path / "c.sqlite"
    s = Store(path)
    fill(s, "old", 8000, agents=20)
    fill(s, "new", 4000, agents=20, status="running")
    s.close()
    return path


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_stats_say_sizes_rows_bytes_and_kept_rates(db, capsys):
    s = _json(capsys, ["db", "stats", "--db", str(db), "--json"])
    assert s["file_bytes"] == db.stat().st_size and s["used_bytes"] > 0
    assert s["tables"]["metrics"]["rows"] == 12_000
    assert s["tables"]["trajectory"]["bytes"] > s["tables"]["events"]["bytes"] > 0
    runs = {r["id"]: r for r in s["runs"]}
    assert runs["old"]["events"] == 4 and runs["old"]["status"] == "finished"
    assert runs["old"]["epochs"][0]["trajectory"]["kept"] == [[0, 7999, 1]]
    assert main(["db", "stats", "--db", str(db)]) == 0
    out = capsys.readouterr().out
    assert "MB on disk" in out and "kept 0-7999 every 1" in out and "trajectory" in out


def test_prune_dry_run_changes_nothing_then_prune_thins(db, capsys):
    flags = ["--db", str(db), "--keep-full-runs", "1", "--keep-tail", "50", "--json"]
    raw = db.read_bytes()
    dry = _json(capsys, ["db", "prune", "--dry-run", *flags])
    assert dry["dry_run"] and dry["deleted"]["metrics"] > 0
    assert db.read_bytes() == raw  # (the WAL aside: nothing written)
    s = Store(db)
    assert len(steps_of(s, "old", "metrics")) == 8000
    s.close()
    real = _json(capsys, ["db", "prune", *flags])
    assert real["deleted"] == dry["deleted"] and real["longest_hold_ms"] > 0
    s = Store(db)
    assert s.kept_rates("old", 0) == [(0, 6980, 20), (6980, 7999, 1)]
    assert len(steps_of(s, "new", "metrics")) == 4000  # the newest run: as stored
    s.close()
    assert main(["db", "prune", *flags[:-1]]) == 0
    assert "deleted 0 metrics rows" in capsys.readouterr().out


def test_vacuum_shrinks_the_file_and_refuses_one_a_server_holds(db, tmp_path, capsys):
    assert main(["db", "prune", "--db", str(db), "--keep-full-runs", "0",
                 "--keep-tail", "0"]) == 0
    before = db.stat().st_size
    lock = DbLock(db).acquire()  # as a running covcon serve holds it
    try:
        assert main(["db", "vacuum", "--db", str(db)]) == 2
        err = capsys.readouterr().err
        assert "in use by another covcon serve" in err and "--into" in err
        assert main(["db", "prune", "--db", str(db)]) == 2
        assert "applies the policy itself" in capsys.readouterr().err
        copy = tmp_path / "copy.sqlite"  # online: a compact copy
        assert main(["db", "vacuum", "--db", str(db), "--into", str(copy)]) == 0
        assert 0 < copy.stat().st_size < before / 3
    finally:
        lock.release()
    assert main(["db", "vacuum", "--db", str(db)]) == 0
    assert db.stat().st_size < before / 3
    s = Store(db)
    assert steps_of(s, "old", "metrics")[0] == 0 and len(s.events("old")) == 4
    s.close()


@pytest.mark.parametrize("argv, message", [
    (["db", "stats", "--db", "{tmp}/none.sqlite"], "no database at"),
    (["db", "prune", "--db", "{db}", "--thin-to", "0"], "--thin-to: expected a finite"),
    (["db", "prune", "--db", "{db}", "--db-cap", "-1"], "--db-cap: expected a finite"),
    (["db", "prune", "--db", "{db}", "--keep-full-runs", "x"], "--keep-full-runs"),
    (["db", "vacuum", "--db", "{db}", "--into", "{db}"], "exists"),
    (["db", "stats", "--db", "{tmp}/junk.sqlite"], "is it a CovCon database"),
    (["db"], "required"),
])
def test_bad_input_is_one_line_and_exit_code_2(argv, message, db, tmp_path, capsys):
    (tmp_path / "junk.sqlite").write_bytes(b"not a database" * 100)
    argv = [a.replace("{db}", str(db)).replace("{tmp}", str(tmp_path)) for a in argv]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err
    assert err.startswith("covcon: error: ") and "Traceback" not in err
    assert message in err and len(err.strip().splitlines()) == 1


def test_a_bad_retention_variable_is_one_line(db, capsys, monkeypatch):
    monkeypatch.setenv("COVCON_RETENTION_RATE_HZ", "fast")
    assert main(["db", "prune", "--db", str(db), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert "COVCON_RETENTION_RATE_HZ" in err and len(err.strip().splitlines()) == 1
