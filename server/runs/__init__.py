"""Live runs and sweeps: one engine worker thread per live run (commands served between its
steps), the manager of every run, and REST-started sweeps on process pools."""

from ._errors import Busy, Conflict, FieldError, NotFound
from ._live import LiveRun, new_id
from ._manager import RunManager
from ._queue import COMMAND_TIMEOUT
from ._sweeps import SweepManager

__all__ = ["COMMAND_TIMEOUT", "Busy", "Conflict", "FieldError", "LiveRun", "NotFound",
           "RunManager", "SweepManager", "new_id"]
