"""Replay of stored runs (issue 30): a run epoch re-simulated by the deterministic engine
from its stored scenario, seed and edits (:class:`Replay`, its :class:`ReplayFrame` s), the
server's frame service that keeps that work off the event loop (:class:`ReplayService`),
and what a fork re-simulates to reach its step (:func:`fork_plan`)."""

from ._data import ReplayError, UnknownRun, UnknownStep
from ._replay import CELL_PIXELS, Replay, ReplayFrame, sample_density
from ._resim import Checkpoint, Edit, PoseFeed, Resim

__all__ = ["CELL_PIXELS", "Checkpoint", "Edit", "PoseFeed", "Replay", "ReplayError",
           "ReplayFrame", "Resim", "UnknownRun", "UnknownStep", "sample_density"]
