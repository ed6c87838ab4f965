"""Replay of stored runs (issue 30): a run epoch re-simulated by the deterministic engine
from its stored scenario, seed and edits (:class:`Replay`, its :class:`ReplayFrame` s), the
server's frame service that keeps that work off the event loop (:class:`ReplayService`),
and what a fork re-simulates to reach its step (:func:`fork_plan`)."""

from ._data import ReplayError, UnknownRun, UnknownStep
from ._fork import fork_plan, fork_run
from ._replay import CELL_PIXELS, Replay, ReplayFrame, sample_density, trace_cells
from ._resim import Checkpoint, Edit, PoseFeed, Resim
from ._service import ReplayService, frame_json

__all__ = ["CELL_PIXELS", "Checkpoint", "Edit", "PoseFeed", "Replay", "ReplayError",
           "ReplayFrame", "ReplayService", "Resim", "UnknownRun", "UnknownStep", "fork_plan",
           "fork_run", "frame_json", "sample_density", "trace_cells"]
