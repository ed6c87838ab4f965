"""CovCon, the cooperative coverage mission console: the one import namespace it installs.

- :mod:`covcon.sim`: the deterministic coverage engine (imports nothing server-side);
- :mod:`covcon.server`: the ``covcon`` command, the FastAPI server, the Zenoh bridge and the
  Viser 3D view;
- ``covcon.web_assets``: the browser console, package data served by ``covcon serve``.

In the source tree these are the top-level folders ``sim/``, ``server/`` and ``web_assets/``;
``covcon/`` holds links to them, so a checkout and an installed wheel import the same names.
"""
