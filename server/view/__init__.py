"""The operator's 3D view: one Viser server drawing a live run, its edits sent as run
commands."""

from ._view import View

__all__ = ["View"]
