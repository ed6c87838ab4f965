"""Live runs and sweeps: per live run a worker thread (commands, pace, store) and an engine
process (``_engine``), the manager of every run, and REST-started sweeps on process
pools."""

from ._engine import EngineDied
from ._errors import Busy, Conflict, FieldError, NotFound
from ._live import LiveRun, new_id
from ._manager import RunManager
from ._queue import COMMAND_TIMEOUT
from ._sweeps import SweepManager

__all__ = ["COMMAND_TIMEOUT", "Busy", "Conflict", "EngineDied", "FieldError", "LiveRun", "NotFound",
           "RunManager", "SweepManager", "new_id"]
