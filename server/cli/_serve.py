"""``covcon serve``: the mission console server (REST, WebSocket, console, Zenoh, Viser)."""

from __future__ import annotations

import argparse

from covcon import sim

from ._common import add_retention_args, cluster, positive_float, positive_int, retention_overrides


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from .._settings import Settings
    from ..api import create_app
    from ..store import DbLock

    overrides = {k: v for k, v in {
        "host": args.host, "port": args.port, "db": args.db, "viser_port": args.viser_port,
        "zenoh_listen": args.zenoh_listen, "zenoh_config": args.zenoh_config,
        "hold_timeout": args.hold_timeout, "default_preset": args.preset,
        "max_sweeps": args.max_sweeps, "sweep_cluster": args.sweep_cluster,
        "foxglove_port": args.foxglove, **retention_overrides(args)}.items()
        if v is not None}
    if args.no_viser:
        overrides["viser"] = False
    if args.no_zenoh:
        overrides["zenoh"] = False
    if args.no_retention:
        overrides["retention"] = False
    if args.no_default_run:
        overrides["default_preset"] = None
    try:
        settings = Settings(**overrides)
    except Exception as exc:  # pydantic's message names the setting
        raise ValueError(str(exc).replace("\n", " ")) from None
    if settings.default_preset and settings.default_preset not in sim.list_presets():
        raise ValueError(f"--preset {settings.default_preset}: unknown preset")
    if settings.zenoh:  # the bridge checks it too; here it is one line, not a traceback
        from ..bridge import require_secure, session_config

        require_secure(session_config(listen=[settings.zenoh_listen],
                                      config_file=settings.zenoh_config))
    app = create_app(settings)
    # Taken here, not only in the app's lifespan, so a second server on the database gets
    # one line and exit code 2 (DatabaseInUse is an OSError) instead of uvicorn's traceback.
    lock = DbLock(settings.db).acquire()
    app.state.db_lock = lock  # the lifespan uses it instead of taking its own
    try:
        print(f"CovCon console: http://{settings.host}:{settings.port}/   (API docs at "
              f"/docs, database {settings.db})", flush=True)
        uvicorn.run(app, host=settings.host, port=settings.port, workers=1,
                    log_level="warning")
    finally:
        lock.release()
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    srv = sub.add_parser("serve", help="start the mission console server")
    srv.add_argument("--host", default=None, help="default 127.0.0.1 (others need "
                     "COVCON_TOKEN)")
    srv.add_argument("--port", type=int, default=None, help="default 8000")
    srv.add_argument("--db", default=None, help="SQLite file (default ./covcon.sqlite)")
    srv.add_argument("--preset", default=None, help="run created at start (default demo)")
    srv.add_argument("--no-default-run", action="store_true")
    srv.add_argument("--no-viser", action="store_true", help="no 3D view")
    srv.add_argument("--no-zenoh", action="store_true", help="no Zenoh bridge")
    srv.add_argument("--zenoh-listen", default=None, metavar="ENDPOINT",
                     help="default tcp/127.0.0.1:7447 (beyond loopback: --zenoh-config with "
                          "authentication and access control)")
    srv.add_argument("--zenoh-config", default=None, metavar="FILE",
                     help="Zenoh JSON5 config, e.g. docs/zenoh-lab.json5")
    srv.add_argument("--foxglove", type=int, nargs="?", const=8765, default=None,
                     metavar="PORT", help="serve the live runs to Foxglove over WebSocket "
                     "(default port 8765; beyond loopback clients need COVCON_TOKEN; "
                     "COVCON_FOXGLOVE_PORT)")
    srv.add_argument("--viser-port", type=int, default=None, metavar="N", help="default 8080")
    srv.add_argument("--hold-timeout", type=positive_float, default=None, metavar="S",
                     help="hold an external agent after this long without a fresh pose "
                          "(default 2 s, COVCON_HOLD_TIMEOUT)")
    srv.add_argument("--max-sweeps", type=positive_int, default=None, metavar="N",
                     help="sweeps run at once, more are queued (default 1, "
                          "COVCON_MAX_SWEEPS)")
    srv.add_argument("--sweep-cluster", type=cluster, default=None,
                     metavar="local|tcp://HOST:8786",
                     help="run REST sweeps on a Dask cluster (default: a process pool, "
                          "COVCON_SWEEP_CLUSTER)")
    srv.add_argument("--no-retention", action="store_true",
                     help="keep every stored step (no background pruning; COVCON_RETENTION)")
    add_retention_args(srv)
    srv.set_defaults(func=_serve)
