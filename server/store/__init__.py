"""The SQLite store: scenarios, runs, events, per-step metrics and trajectories, sweeps; the
one-server-per-database lock."""

from ._store import (
    MAX_PAGE_ROWS,
    PAGE_ROWS,
    SCHEMA_VERSION,
    DatabaseInUse,
    DbLock,
    Page,
    Store,
    dumps,
    trajectory_stride,
)

__all__ = ["MAX_PAGE_ROWS", "PAGE_ROWS", "SCHEMA_VERSION", "DatabaseInUse", "DbLock",
           "Page", "Store", "dumps", "trajectory_stride"]
