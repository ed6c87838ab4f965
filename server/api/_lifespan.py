"""Start-up and shutdown (``lifespan``): the database lock, the engine's kernels, the store,
the run manager, the Zenoh bridge, the default run, the 3D view and the sweep manager; on the
way out sweeps first, then the view, the bridge (its hold burst), the live runs
(``stopped``), the store, the lock."""

from __future__ import annotations

import asyncio
import sys
import threading
import time
from collections.abc import AsyncIterator
from contextlib import AsyncExitStack, asynccontextmanager
from functools import partial
from typing import TYPE_CHECKING

from fastapi import FastAPI

from covcon import sim

from .._heap import settle
from ..replay import ReplayService
from ..runs import RunManager, SweepManager
from ..store import DbLock, Maintenance, Policy, Store
from ._deps import AppState
from ._vet import close as close_vet

if TYPE_CHECKING:
    from ..view import View

__all__ = ["lifespan"]


@asynccontextmanager
async def _serving(ctx: AppState) -> AsyncIterator[None]:
    """Open the store, the run manager, Zenoh, the default run, the view and the sweep
    manager, each closed on the way out in reverse (also when a later one fails to start):
    sweeps first (their worker processes hold the cores the rest needs to close; uvicorn
    turns SIGTERM and SIGINT into this), the view, the bridge (its hold burst), every live
    run (``stopped``; a server that dies instead leaves them to ``mark_interrupted`` at the
    next start), the store."""
    # the event loop and the runs' worker threads hand the interpreter to each other
    # within 1 ms instead of 5 (the engines compute in processes of their own: what is left
    # here is short work that waits on each other)
    sys.setswitchinterval(0.001)
    async with AsyncExitStack() as stack:
        # every kernel a step can reach, compiled (or loaded from numba's cache) in the
        # background: a cold cache (the first start after an install) takes a minute or
        # two, and the console answers meanwhile; a run's engine started before it is done
        # compiles what it needs itself (its first steps slow, its quick commands still
        # answered). Warm, this takes well under a second (sim.warm_up; once per process)
        threading.Thread(target=_warm_up, name="covcon-warm-up", daemon=True).start()
        ctx.store = Store(ctx.settings.db)
        stack.callback(ctx.store.close)
        ctx.store.mark_interrupted()
        ctx.store.mark_sweeps_interrupted()
        # the retention policy, applied in the background (server/store/_retention.py)
        ctx.retention = Maintenance(ctx.store, Policy.from_settings(ctx.settings)).start()
        stack.callback(ctx.retention.close)
        ctx.store.on_full = ctx.retention.wake  # a full disk: a pass at once
        sim.env_threads()  # a bad COVCON_THREADS fails here, not in a run's engine
        # engine_threads None: each run's engine process fits its threads to the cores the
        # other processes (the other runs' engines among them) leave it (sim.ThreadFit)
        ctx.runs = RunManager(ctx.store, ctx.settings.engine_threads)
        # GET /frame's replays: a worker process of their own, started on the first frame
        ctx.replay = ReplayService(str(ctx.settings.db), ctx.store)
        stack.callback(ctx.replay.close)
        # the scenario checker's worker process (started on the first upload) ends with us
        stack.push_async_callback(asyncio.to_thread, close_vet)
        stack.push_async_callback(asyncio.to_thread, partial(ctx.runs.close, status="stopped"))
        if ctx.settings.zenoh:
            from ..bridge import ZenohBridge

            try:
                ctx.zenoh = ZenohBridge(ctx.runs, listen=ctx.settings.zenoh_listen,
                                        config_file=ctx.settings.zenoh_config,
                                        hold_timeout=ctx.settings.hold_timeout).start()
            except Exception as exc:  # zenoh.ZError: port taken, bad config file
                where = ctx.settings.zenoh_config or ctx.settings.zenoh_listen
                raise RuntimeError(f"Zenoh could not start ({where}): {exc} (see "
                                   f"--zenoh-listen, --zenoh-config, --no-zenoh)") from None
            stack.push_async_callback(asyncio.to_thread, ctx.zenoh.close)
        if ctx.settings.default_preset:
            sc = sim.load_preset(ctx.settings.default_preset)
            ctx.runs.create(sc, seed=None, fleet=None, speed=1.0,
                            preset=ctx.settings.default_preset)
        if ctx.settings.viser:
            from ..view import View

            view = await asyncio.to_thread(
                lambda: View(ctx.runs, port=ctx.settings.viser_port,
                             read_only=ctx.settings.view_read_only).start())
            ctx.view = view
            stack.push_async_callback(_close_view, ctx, view)
            ctx.viser_url = view.url  # the port Viser really took
            print(f"CovCon 3D view: {ctx.viser_url}/", flush=True)
        if (fox_port := ctx.settings.foxglove_port) is not None:
            from ..export import FoxgloveLive

            try:
                live = await asyncio.to_thread(lambda: FoxgloveLive(
                    ctx.runs, host=ctx.settings.host, port=fox_port,
                    token=ctx.settings.token, read_token=ctx.settings.read_token).start())
            except Exception as exc:  # the port taken (the SDK raises its own errors)
                raise RuntimeError(f"the Foxglove channel could not start on port "
                                   f"{fox_port}: {exc} (see --foxglove)"
                                   ) from None
            ctx.foxglove = live
            stack.push_async_callback(asyncio.to_thread, live.close)
            print(f"CovCon Foxglove channel: {live.url}", flush=True)
        ctx.sweeps = SweepManager(ctx.store, ctx.settings.max_sweeps)
        stack.push_async_callback(asyncio.to_thread, ctx.sweeps.close)
        settle()  # (again after the warm-up, which loads the kernels)
        yield


async def _close_view(ctx: AppState, view: View) -> None:
    await asyncio.to_thread(view.close)
    ctx.view, ctx.viser_url = None, None


@asynccontextmanager
async def lifespan(app: FastAPI) -> AsyncIterator[None]:
    """The app's lifespan, on its ``app.state.covcon``."""
    # One server per database file, checked before anything is marked interrupted
    # (DatabaseInUse). `covcon serve` takes the lock before uvicorn starts and hands it
    # over as app.state.db_lock; an app started otherwise (TestClient) takes its own.
    ctx: AppState = app.state.covcon
    lock: DbLock | None = getattr(app.state, "db_lock", None)
    own_lock = lock is None
    if lock is None:
        lock = DbLock(ctx.settings.db).acquire()
    try:
        async with _serving(ctx):
            yield
    finally:
        if own_lock:
            lock.release()


def _warm_up() -> None:
    t0 = time.monotonic()
    _start_fork_server()
    sim.warm_up()
    settle()
    if time.monotonic() - t0 > 5.0:  # a cold cache: say where the first minute went
        print(f"CovCon: compiled the engine's kernels in {time.monotonic() - t0:.0f} s "
              f"(cached for later starts)", flush=True)


def _start_fork_server() -> None:
    """The engines' fork server, started now: it imports the engine once (seconds beside
    other busy processes), so the first run's engine starts as fast as the next (a first
    ``POST /runs`` under two CPU hogs waited over 5 s for it)."""
    import multiprocessing.forkserver as forkserver

    from ..runs._engine import _context

    _context()  # (sets what the fork server imports)
    try:
        forkserver.ensure_running()
    except OSError:  # (the first run's engine starts it then)
        pass
