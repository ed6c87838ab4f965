"""CovCon's server side. Its rooms:

- ``server.cli``: the ``covcon`` command (serve, run, sweep, presets, agent, swarm, ...).
- ``server.api``: the FastAPI application (REST, WebSocket stream, console assets).
- ``server.runs``: live runs (one engine worker each), the run manager, REST sweeps.
- ``server.store``: the SQLite store and the one-server-per-database lock.
- ``server.view``: the Viser 3D view.
- ``server.bridge``: the Zenoh bridge of the live runs, its key-space doc, ROS 2 (experimental).
- ``server.vehicle``: the vehicle side, ``covcon agent`` (a client of the console).
- ``server._schemas``: the one wire schema (REST, WebSocket and Zenoh payloads);
  ``server._vocab``: run statuses; ``server._settings``: what ``covcon serve`` can be told.
"""
