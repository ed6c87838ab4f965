"""The server's and the engines' heaps, kept out of the cyclic collector's full passes.

A full (generation 2) collection walks every tracked object. The server's imports alone
(numba, viser, zenoh, pydantic, FastAPI) are about 135,000 of them: 30 ms a pass on a quiet
machine and 100-130 ms with two CPU hogs beside it (``bench.server``), during which the
interpreter answers nothing; a command's p99 was that pass. What is alive once a process
has started (modules, compiled kernels, the run's scenario) lives as long as the process,
so it is moved to the permanent generation (:func:`gc.freeze`) and the full passes walk
only what came after.
"""

from __future__ import annotations

import gc

__all__ = ["settle"]


def settle() -> None:
    """Collect what is garbage now, then freeze the rest (call where the process has
    just built what it keeps: after startup, after the kernels have loaded)."""
    gc.collect()
    gc.freeze()
