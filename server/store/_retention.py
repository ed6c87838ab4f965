"""The retention policy: what of the per-step tables (``metrics``, ``trajectory``,
``commands``) a long session keeps, so that a console left running for a day does not fill
its disk.

- The newest ``full_runs`` runs are kept at the rate they were stored at.
- Every other run keeps its last ``tail_s`` s of run time (per epoch) as stored, and the
  rest thinned to ``rate_hz`` (metrics and trajectory alike: the steps kept are the
  multiples of one stride, a multiple of the trajectory's own stride; the commands, stored
  at the steps the bridge sent at, keep the first stored step of each stride).
- A run over ``run_cap_bytes`` is thinned further, level by level (:data:`LEVELS`): its
  early part 4, 16, 64, 256 times coarser, then its tail kept as stored shortened (a half,
  a quarter, a tenth, none of ``tail_s``), then down to its first and last step. The
  level is chosen afresh at each pass (what went stays gone).
- A file over ``file_cap_bytes`` (the bytes its data fills) is thinned in rounds, each
  taking every run one level further, oldest ended runs first, live runs last, until it is
  under 80 % of the cap (pruning starts at 90 %: the file stays under the cap between
  passes).
- Never thinned: an epoch's first and last stored step, the events, the runs' records.

Nothing is recorded of what was thinned: the kept stride of each stretch follows from the
stored steps' gaps (:func:`stretches`, ``Store.kept_rates``). Deletes go in short
transactions (at most ``batch`` steps, fewer when one takes longer than ``max_hold_s``),
so a live run's commit waits for one of them at most. The server applies the policy in a
background thread (:class:`Maintenance`) every ``interval_s``; ``covcon db prune`` applies
it at once. The same thread takes the WAL's checkpoints off the writer's commits (a commit
that crossed 1,000 WAL pages copied them into the file, holding the lock 30-70 ms on a
busy machine): a second thread checkpoints every second beside the writer.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from .._vocab import LIVE_STATUSES

if TYPE_CHECKING:
    from ._store import Store

__all__ = ["LEVELS", "Maintenance", "Policy", "PruneReport", "prune", "stretches"]

MB = 1_000_000

#: the thinning levels beyond the newest runs' (level -1: as stored): (the early part's
#: stride as a multiple of the policy's, or None: first and last step only; the share of
#: ``tail_s`` kept as stored)
LEVELS: tuple[tuple[int | None, float], ...] = (
    (1, 1.0), (4, 1.0), (16, 1.0), (64, 1.0), (256, 1.0), (256, 0.5), (256, 0.25),
    (256, 0.1), (256, 0.0), (None, 0.0))
_TABLES = ("metrics", "trajectory", "commands")
_ROW_OVERHEAD = 40  #: bytes a row takes beside its body / blob (key, record header, cell)
_START, _TARGET = 0.9, 0.8  #: of a cap: pruning starts over the first, stops under the second
CHECKPOINT_S = 1.0  #: s between two WAL checkpoints of the server's maintenance


@dataclass(frozen=True)
class Policy:
    """The retention policy (``Settings.retention_*``; docs/storage.md)."""

    enabled: bool = True
    full_runs: int = 3  #: the newest runs kept as stored (caps aside)
    tail_s: float = 300.0  #: s of run time at the end of each epoch kept as stored
    rate_hz: float = 1.0  #: Hz of run time the rest is thinned to
    run_cap_bytes: int | None = 500 * MB  #: bytes one run's steps may take (None: no cap)
    file_cap_bytes: int | None = 2000 * MB  #: bytes the file's data may take (None: no cap)
    interval_s: float = 60.0  #: s between two passes of the server's maintenance thread
    max_hold_s: float = 0.02  #: s a delete transaction aims to hold the writer's lock
    batch: int = 2000  #: the most steps one delete transaction removes

    @classmethod
    def from_settings(cls, settings: Any) -> Policy:
        def cap(mb: float | None) -> int | None:
            return None if mb is None or mb <= 0 else int(mb * MB)

        return cls(enabled=settings.retention, full_runs=settings.retention_full_runs,
                   tail_s=settings.retention_tail_s, rate_hz=settings.retention_rate_hz,
                   run_cap_bytes=cap(settings.retention_run_cap_mb),
                   file_cap_bytes=cap(settings.retention_file_cap_mb),
                   interval_s=settings.retention_interval_s)

    def describe(self) -> str:
        def mb(b: int | None) -> str:
            return "none" if b is None else f"{b / MB:g} MB"

        return (f"newest {self.full_runs} runs and the last {self.tail_s:g} s of each as "
                f"stored, the rest at {self.rate_hz:g} Hz; caps: {mb(self.run_cap_bytes)} "
                f"a run, {mb(self.file_cap_bytes)} the file")


def stretches(steps: Sequence[int]) -> list[tuple[int, int, int]]:
    """``(first, last, every)`` stretches of sorted stored steps: runs of equal gaps. A
    row off a stretch's grid whose two gaps add up to its stride (a live run stores each
    batch's newest state, which may fall between two strided steps) and an epoch's last
    step are absorbed into the stretch around them."""
    n = len(steps)
    if n == 0:
        return []
    if n == 1:
        return [(steps[0], steps[0], 1)]
    out: list[tuple[int, int, int]] = []
    start, every, i = steps[0], steps[1] - steps[0], 1
    while i < n - 1:
        g = steps[i + 1] - steps[i]
        if g == every:
            i += 1
            continue
        if g < every:
            if i + 1 == n - 1:  # the epoch's last step, off the grid
                break
            g2 = steps[i + 2] - steps[i + 1]
            if g + g2 == every and (i + 2 == n - 1 or steps[i + 3] - steps[i + 2] == every):
                i += 2
                continue
        out.append((start, steps[i], every))
        start, every = steps[i], g
        i += 1
    out.append((start, steps[-1], every))
    return out


@dataclass
class _Epoch:
    rid: str
    epoch: int
    first: int
    last: int
    dt: float
    rows: dict[str, int]
    row_bytes: dict[str, float]
    scale: float = 1.0  #: the file's pages per byte of rows (indexes, page slack)

    @property
    def bytes(self) -> float:
        return self.scale * sum(self.rows[t] * self.row_bytes[t] for t in _TABLES)


@dataclass
class PruneReport:
    """What a pass did (or, dry, would do)."""

    dry_run: bool
    used_before: int = 0
    used_after: int = 0  #: measured (dry: estimated)
    deleted: dict[str, int] = field(default_factory=lambda: dict.fromkeys(_TABLES, 0))
    levels: dict[str, int] = field(default_factory=dict)  #: per run: its level (-1: as stored)
    transactions: int = 0
    longest_hold_s: float = 0.0
    slow_holds: int = 0  #: transactions that held the lock over ``max_hold_s``
    over_cap: bool = False  #: the file is still over its cap at the strongest level
    seconds: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return {"dry_run": self.dry_run, "used_before": self.used_before,
                "used_after": self.used_after, "deleted": dict(self.deleted),
                "transactions": self.transactions,
                "longest_hold_ms": round(self.longest_hold_s * 1e3, 3),
                "slow_holds": self.slow_holds,
                "over_cap": self.over_cap, "seconds": round(self.seconds, 3)}


class _State:
    """What a maintenance thread remembers between passes: how far each epoch was thinned
    at which level (so a pass at the same level scans only the new rows)."""

    def __init__(self) -> None:
        self.done: dict[tuple[str, int, str], tuple[int, int]] = {}  # -> (level, up to step)


def _epochs(store: Store) -> dict[str, list[_Epoch]]:
    """Per run: its epochs' stored steps, from the primary keys (no row is read whole)."""
    out: dict[str, list[_Epoch]] = {}
    counts: dict[tuple[str, int], dict[str, Any]] = {}
    for table in _TABLES:
        for r in store.query(f"SELECT run_id, epoch, COUNT(*) AS n, MIN(step) AS first, "
                             f"MAX(step) AS last FROM {table} GROUP BY run_id, epoch"):
            c = counts.setdefault((r["run_id"], r["epoch"]), {})
            c[table] = r
    for (rid, epoch), c in counts.items():
        m = c.get("metrics") or c["trajectory"]
        first, last = int(m["first"]), int(m["last"])
        dt = 0.0
        if last > first:
            ts = store.query("SELECT (SELECT t FROM metrics WHERE run_id = ?1 AND epoch = ?2 "
                             "AND step = ?3) AS t0, (SELECT t FROM metrics WHERE run_id = ?1 "
                             "AND epoch = ?2 AND step = ?4) AS t1", (rid, epoch, first, last))
            if ts and ts[0]["t0"] is not None and ts[0]["t1"] is not None:
                dt = (ts[0]["t1"] - ts[0]["t0"]) / (last - first)
        rows = {t: int(c[t]["n"]) if t in c else 0 for t in _TABLES}
        row_bytes = {}
        for t, col in (("metrics", "LENGTH(body)"), ("trajectory", "LENGTH(data) + "
                                                                   "LENGTH(ids)"),
                       ("commands", "LENGTH(body)")):
            avg = store.query(f"SELECT AVG(b) AS b FROM (SELECT {col} AS b FROM {t} WHERE "
                              f"run_id = ? AND epoch = ? ORDER BY step DESC LIMIT 16)",
                              (rid, epoch))
            row_bytes[t] = float(avg[0]["b"] or 0.0) + _ROW_OVERHEAD
        out.setdefault(rid, []).append(_Epoch(rid, epoch, first, last, dt, rows, row_bytes))
    return out


def _strides(ep: _Epoch, policy: Policy, level: int) -> tuple[int, int, int] | None:
    """``(lo, hi, every)`` of an epoch at a level: the steps ``lo < k < hi`` that are not
    multiples of ``every`` go (None: nothing does)."""
    from ._store import trajectory_stride

    if level < 0 or ep.dt <= 0 or ep.last - ep.first < 2:
        return None
    mult, tail_share = LEVELS[min(level, len(LEVELS) - 1)]
    stride = trajectory_stride(ep.dt)
    base = max(1, round(1.0 / (ep.dt * policy.rate_hz)))
    every = math.ceil(base / stride) * stride * (mult or 1)
    if mult is None:
        every = ep.last - ep.first + 1  # none between the first and the last
    hi = ep.last
    if tail_share > 0:
        tail = math.ceil(policy.tail_s * tail_share / ep.dt - 1e-6)
        hi = (ep.last - tail) // every * every
    if hi <= ep.first + 1:
        return None
    return ep.first, hi, every


def _thin(store: Store, ep: _Epoch, policy: Policy, level: int, state: _State,
          report: PruneReport, gone: dict[tuple[str, int, str], set[int]]) -> int:
    """Thin one epoch to ``level``; returns the bytes that went (dry: would go)."""
    plan = _strides(ep, policy, level)
    if plan is None:
        return 0
    lo, hi, every = plan
    freed = 0.0
    for table in _TABLES:
        key = (ep.rid, ep.epoch, table)
        done_level, done_hi = state.done.get(key, (-1, lo))
        since = done_hi if done_level >= level else lo
        if since >= hi - 1:
            continue
        if table == "commands":  # (at any step: the first of each stride stays)
            steps = [r["step"] for r in store.query(
                "SELECT step FROM commands WHERE run_id = ?1 AND epoch = ?2 AND step > ?3 AND "
                "step < ?4 AND step NOT IN (SELECT MIN(step) FROM commands WHERE run_id = ?1 "
                "AND epoch = ?2 AND step > ?3 AND step < ?4 GROUP BY step / ?5) ORDER BY step",
                (ep.rid, ep.epoch, since, hi, every))]
        else:
            steps = [r["step"] for r in store.query(
                f"SELECT step FROM {table} WHERE run_id = ? AND epoch = ? AND step > ? AND "
                f"step < ? AND step % ? != 0 ORDER BY step",
                (ep.rid, ep.epoch, since, hi, every))]
        if report.dry_run:
            seen = gone.setdefault(key, set())
            steps = [k for k in steps if k not in seen]
            seen.update(steps)
        else:
            batch = min(200, policy.batch)  # grown while the holds stay short
            i = 0
            while i < len(steps):
                chunk = steps[i:i + batch]
                held = store.delete_steps(table, ep.rid, ep.epoch, chunk)
                report.transactions += 1
                report.longest_hold_s = max(report.longest_hold_s, held)
                i += len(chunk)
                if held > policy.max_hold_s:  # a shorter one next time
                    batch = max(50, batch // 2)
                    report.slow_holds += 1
                elif held < policy.max_hold_s / 4:
                    batch = min(policy.batch, batch * 2)
                time.sleep(0.002)  # (a waiting commit takes the lock meanwhile)
                if report.transactions % 10 == 0:  # what went so far, into the file: the
                    store.checkpoint()  # WAL starts over instead of growing by the pass
            state.done[key] = (level, max(hi - 1, done_hi if done_level >= level else 0))
        report.deleted[table] += len(steps)
        ep.rows[table] -= len(steps)
        freed += len(steps) * ep.row_bytes[table] * ep.scale
    return int(freed)


def prune(store: Store, policy: Policy, dry_run: bool = False,
          state: _State | None = None) -> PruneReport:
    """Apply the policy now (dry: say what would go, change nothing)."""
    t0 = time.monotonic()
    state = state or _State()
    report = PruneReport(dry_run=dry_run)
    used = report.used_before = store.size()["used"]
    gone: dict[tuple[str, int, str], set[int]] = {}
    runs = store.query("SELECT id, status, created FROM runs ORDER BY created")
    epochs = _epochs(store)
    rows = sum(ep.bytes for eps in epochs.values() for ep in eps)
    scale = min(3.0, max(1.0, used / rows)) if rows else 1.0  # what the rows take in pages
    for eps in epochs.values():
        for ep in eps:
            ep.scale = scale
    newest = {r["id"] for r in runs[-policy.full_runs:]} if policy.full_runs > 0 else set()
    levels = {r["id"]: -1 if r["id"] in newest else 0 for r in runs}
    top = len(LEVELS) - 1

    def thin(rid: str) -> int:
        return sum(_thin(store, ep, policy, levels[rid], state, report, gone)
                   for ep in epochs.get(rid, ()))

    def measured(freed: int) -> int:
        return used - freed if dry_run else store.size()["used"]

    freed = 0
    for r in runs:  # the base levels, then the per-run cap
        rid = r["id"]
        freed += thin(rid)
        cap = policy.run_cap_bytes
        while (cap is not None and levels[rid] < top
               and sum(ep.bytes for ep in epochs.get(rid, ())) > _START * cap):
            levels[rid] += 1
            freed += thin(rid)
    used = measured(freed)
    cap = policy.file_cap_bytes
    if cap is not None and used > _START * cap:  # rounds: oldest ended runs first
        order = ([r["id"] for r in runs if r["status"] not in LIVE_STATUSES]
                 + [r["id"] for r in runs if r["status"] in LIVE_STATUSES])
        for level in range(top + 1):
            for rid in order:
                if used <= _TARGET * cap:
                    break
                if levels[rid] < level:
                    levels[rid] = level
                    freed += (f := thin(rid))
                    if f:
                        used = measured(freed)
        report.over_cap = used > cap
    report.used_after = used
    report.levels = levels
    report.seconds = time.monotonic() - t0
    return report


class Maintenance:
    """The server's retention thread: a pass every ``policy.interval_s`` (or at once when
    :meth:`wake` is called, e.g. when a write found the disk full)."""

    def __init__(self, store: Store, policy: Policy) -> None:
        self.store = store
        self.policy = policy
        self._state = _State()
        self._stop = threading.Event()
        self._wake = threading.Event()
        self.last: PruneReport | None = None
        self.longest_hold_s = 0.0  #: over every pass of this server
        self.passes = 0
        self.transactions = 0  #: delete transactions over every pass
        self.slow_holds = 0  #: those that held the lock over ``policy.max_hold_s``
        self._thread = threading.Thread(target=self._loop, name="covcon-retention",
                                        daemon=True)
        self._checkpoints = threading.Thread(target=self._checkpoint_loop,
                                             name="covcon-checkpoint", daemon=True)

    def start(self) -> Maintenance:
        """The passes, and the WAL's checkpoints taken off the writer's commits onto a
        thread of their own (every ``CHECKPOINT_S``; with the policy off, neither)."""
        if self.policy.enabled:
            self.store.offload_checkpoints()
            self._checkpoints.start()
            self._thread.start()
        return self

    def _checkpoint_loop(self) -> None:
        while not self._stop.wait(CHECKPOINT_S):
            try:
                self.store.checkpoint()
            except Exception as exc:  # (busy, closing): the next one
                if self._stop.is_set():
                    return
                print(f"CovCon: checkpoint failed: {type(exc).__name__}: {exc}",
                      file=sys.stderr, flush=True)

    def wake(self) -> None:
        self._wake.set()

    def run_once(self) -> PruneReport:
        report = prune(self.store, self.policy, state=self._state)
        self.last = report
        self.passes += 1
        self.longest_hold_s = max(self.longest_hold_s, report.longest_hold_s)
        self.transactions += report.transactions
        self.slow_holds += report.slow_holds
        return report

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self.run_once()
            except Exception as exc:  # (a closing store, a locked file): next pass
                if self._stop.is_set():
                    return
                print(f"CovCon: retention pass failed: {type(exc).__name__}: {exc}",
                      file=sys.stderr, flush=True)
            self._wake.wait(self.policy.interval_s)
            self._wake.clear()

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        for th in (self._thread, self._checkpoints):
            if th.is_alive():
                th.join(timeout=30.0)

    def info(self) -> dict[str, Any]:
        last = self.last
        return {"enabled": self.policy.enabled, "passes": self.passes,
                "longest_hold_ms": round(self.longest_hold_s * 1e3, 3),
                "last": None if last is None else last.as_dict()}
