"""The SQLite store: scenarios, runs, events, per-step metrics and trajectories, sweeps; the
one-server-per-database lock; the retention policy."""

from ._retention import Maintenance, Policy, PruneReport, prune
from ._store import (
    MAX_PAGE_ROWS,
    PAGE_ROWS,
    SCHEMA_VERSION,
    DatabaseInUse,
    DbLock,
    DiskFull,
    Json,
    Page,
    Store,
    dumps,
    trajectory_stride,
)

__all__ = ["MAX_PAGE_ROWS", "PAGE_ROWS", "SCHEMA_VERSION", "DatabaseInUse", "DbLock",
           "DiskFull", "Json", "Maintenance", "Page", "Policy", "PruneReport", "Store", "dumps",
           "prune", "trajectory_stride"]
