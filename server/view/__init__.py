"""The operator's 3D view: one Viser server drawing a live run, its edits sent as run
commands. Where things live:

- ``_view``: :class:`View`, the Viser server's lifecycle, which run is drawn, the redraw
  thread; it composes the rest.
- ``_scene``: a run's snapshot drawn into the Viser scene (node handles, per-layer updates).
- ``_gui``: the control panel (its controls, their edits, their values synced from the run).
- ``_edits``: the one edit path (operator edits applied in order as run commands).
- ``_geometry``: pure functions (no Viser) from field, cells and snapshot values to
  colours, segments, meshes and textures.
"""

from ._view import View

__all__ = ["View"]
