"""Live runs and sweeps: one engine worker thread per live run (commands served between its
steps), the manager of every run, and REST-started sweeps on process pools."""

from ._live import (
    COMMAND_TIMEOUT,
    Busy,
    Conflict,
    FieldError,
    LiveRun,
    NotFound,
    RunManager,
    new_id,
)
from ._sweeps import SweepManager

__all__ = ["COMMAND_TIMEOUT", "Busy", "Conflict", "FieldError", "LiveRun", "NotFound",
           "RunManager", "SweepManager", "new_id"]
