"""The FastAPI application: ``create_app(settings)``, its lifespan and the REST routes."""

from __future__ import annotations

import asyncio
import csv
import hmac
import io
import math
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from importlib import metadata
from pathlib import Path
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, FastAPI, HTTPException, Query, Request, WebSocket
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import HTMLResponse, JSONResponse, PlainTextResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.websockets import WebSocketDisconnect

import sim

from .. import _schemas as S
from .._settings import Settings
from ..runs import Busy, Conflict, FieldError, LiveRun, NotFound, RunManager, SweepManager, new_id
from ..store import MAX_PAGE_ROWS, PAGE_ROWS, DbLock, Page, Store

__all__ = ["create_app"]

WEB = Path(__file__).resolve().parents[2] / "web_assets"


def _version() -> str:
    try:
        return metadata.version("covcon")
    except metadata.PackageNotFoundError:
        return "0+unknown"


class _State:
    """What the routes share; one per app."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.store: Store | None = None
        self.runs: RunManager | None = None
        self.sweeps: SweepManager | None = None
        self.api_url = f"http://{settings.host}:{settings.port}"
        self.viser_url: str | None = None
        self.view: Any = None  # server._view.View while the 3D view runs
        self.zenoh_info: dict[str, Any] = {"enabled": False}
        self.zenoh: Any = None  # the ZenohBridge when enabled


def _ctx(request: Request) -> _State:
    return request.app.state.covcon


Ctx = Annotated[_State, Depends(_ctx)]


def _auth(request: Request) -> None:
    """Mutating routes need ``Authorization: Bearer <COVCON_TOKEN>`` when a token is set."""
    token = request.app.state.covcon.settings.token
    if not token:
        return
    header = request.headers.get("authorization", "")
    scheme, _, given = header.partition(" ")
    if scheme.lower() != "bearer" or not hmac.compare_digest(given.encode(), token.encode()):
        raise HTTPException(401, "missing or wrong bearer token",
                            headers={"WWW-Authenticate": "Bearer"})


Auth = Depends(_auth)


def _run(ctx: _State, run_id: str) -> LiveRun:
    try:
        return ctx.runs.get(run_id)
    except NotFound:
        if ctx.store.run(run_id) is None:
            raise HTTPException(404, f"unknown run {run_id!r}") from None
        raise HTTPException(409, f"run {run_id!r} is stored only (ended, or from an earlier "
                                 f"server); it can be read, not changed") from None


async def _submit(run: LiveRun, fn) -> Any:
    """Apply a command on the run's worker thread and map engine errors to HTTP (503: the
    worker did not take it in time, and it was cancelled)."""
    try:
        return await run.submit_async(fn)
    except Busy as exc:
        raise HTTPException(503, str(exc), headers={"Retry-After": "1"}) from None
    except NotFound as exc:
        raise HTTPException(404, str(exc)) from None
    except Conflict as exc:
        raise HTTPException(409, str(exc)) from None
    except FieldError as exc:
        raise RequestValidationError([{"loc": tuple(exc.loc), "msg": exc.msg,
                                       "type": "value_error"}]) from None


def _lifespan(ctx: _State):
    @asynccontextmanager
    async def serving() -> AsyncIterator[None]:
        """Open the store, the managers, Zenoh and the view; on the way out (uvicorn turns
        SIGTERM and SIGINT into this) cancel every sweep, its worker processes ended, and
        stop every live run (``stopped``; a server that dies instead leaves them to
        ``mark_interrupted`` at the next start)."""
        ctx.store = Store(ctx.settings.db)
        ctx.store.mark_interrupted()
        ctx.store.mark_sweeps_interrupted()
        ctx.runs = RunManager(ctx.store, ctx.settings.engine_threads)
        ctx.sweeps = SweepManager(ctx.store, ctx.settings.max_sweeps)
        if ctx.settings.zenoh:
            from ..bridge import ZenohBridge

            bridge = ZenohBridge(ctx.runs, listen=ctx.settings.zenoh_listen,
                                 config_file=ctx.settings.zenoh_config,
                                 hold_timeout=ctx.settings.hold_timeout)
            try:
                ctx.zenoh = bridge.start()
            except Exception as exc:  # zenoh.ZError: port taken, bad config file
                ctx.runs.close()
                ctx.store.close()
                raise RuntimeError(f"Zenoh could not start on {bridge.endpoints()}: {exc} "
                                   f"(see --zenoh-listen, --zenoh-config, --no-zenoh)"
                                   ) from None
        if ctx.settings.default_preset:
            sc = sim.load_preset(ctx.settings.default_preset)
            ctx.runs.create(sc, seed=None, fleet=None, speed=1.0,
                            preset=ctx.settings.default_preset)
        if ctx.settings.viser:
            from ..view import View

            ctx.view = await asyncio.to_thread(
                lambda: View(ctx.runs, port=ctx.settings.viser_port).start())
            ctx.viser_url = ctx.view.url  # the port Viser really took
            print(f"CovCon 3D view: {ctx.viser_url}/", flush=True)
        try:
            yield
        finally:
            # sweeps first: their worker processes hold the cores the rest needs to close
            await asyncio.to_thread(ctx.sweeps.close)
            if ctx.view is not None:
                await asyncio.to_thread(ctx.view.close)
                ctx.view, ctx.viser_url = None, None
            if ctx.zenoh is not None:
                await asyncio.to_thread(ctx.zenoh.close)
            await asyncio.to_thread(ctx.runs.close, status="stopped")
            ctx.store.close()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # One server per database file, checked before anything is marked interrupted
        # (DatabaseInUse). `covcon serve` takes the lock before uvicorn starts and hands it
        # over as app.state.db_lock; an app started otherwise (TestClient) takes its own.
        lock = getattr(app.state, "db_lock", None)
        own_lock = lock is None
        if own_lock:
            lock = DbLock(ctx.settings.db).acquire()
        try:
            async with serving():
                yield
        finally:
            if own_lock:
                lock.release()
    return lifespan


def create_app(settings: Settings | None = None) -> FastAPI:
    """The CovCon server application (start it with uvicorn, one process, one worker)."""
    settings = settings or Settings()
    settings.check()
    ctx = _State(settings)
    app = FastAPI(title="CovCon", version=_version(), lifespan=_lifespan(ctx),
                  description="Cooperative coverage mission console: scenarios, live runs, "
                              "operator edits, metrics and sweeps.")
    app.state.covcon = ctx
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins,
                           allow_methods=["*"], allow_headers=["*"],
                           expose_headers=["X-Next-Since-Step", "X-Next-Since-Seq"])

    app.add_middleware(_BodyLimit, limit=settings.max_body_bytes)

    @app.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        # 422 naming each field; the offending input is echoed only when JSON can hold it
        detail = []
        for err in exc.errors():
            item = {"type": err.get("type", "value_error"), "loc": list(err.get("loc", ())),
                    "msg": err.get("msg", "")}
            value = err.get("input")
            if isinstance(value, str | int | bool) or (
                    isinstance(value, float) and math.isfinite(value)):
                item["input"] = value
            detail.append(item)
        return JSONResponse({"detail": detail}, status_code=422)

    app.include_router(_api_router())

    @app.get("/", include_in_schema=False)
    async def console() -> Response:
        return HTMLResponse((WEB / "index.html").read_text())

    app.mount("/assets", StaticFiles(directory=WEB), name="assets")
    return app


class _BodyLimit:
    """413 for request bodies over ``limit`` bytes, declared or streamed (chunked)."""

    def __init__(self, app, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for name, value in scope.get("headers", ()):
            if name == b"content-length" and value.isdigit() and int(value) > self.limit:
                await self._too_large(send)
                return
        seen = 0
        started = False
        over = False

        async def counted():
            nonlocal seen, over
            if over:
                return {"type": "http.disconnect"}
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.limit:  # stop reading: the app sees a gone client
                    over = True
                    return {"type": "http.disconnect"}
            return message

        async def tracked_send(message):
            nonlocal started
            if over and not started:  # the app's reply to a cut body: 413 replaces it
                return
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, counted, tracked_send)
        except Exception:
            if not over:
                raise
        if over and not started:
            await self._too_large(send)

    async def _too_large(self, send) -> None:
        body = f'{{"detail":"request body over {self.limit} bytes"}}'.encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", b"application/json"),
                                (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})


def _api_router() -> APIRouter:
    r = APIRouter(prefix="/api")

    @r.get("/health", response_model=S.HealthOut, operation_id="health")
    async def health() -> dict:
        return {"status": "ok", "version": _version()}

    @r.get("/config", response_model=S.ConfigOut, operation_id="config")
    async def config(ctx: Ctx) -> dict:
        vers = {}
        for p in ("covcon", "numpy", "scipy", "numba", "fastapi", "viser", "eclipse-zenoh"):
            try:
                vers[p] = metadata.version(p)
            except metadata.PackageNotFoundError:
                continue
        return {"version": _version(), "versions": vers, "api_url": ctx.api_url,
                "console_url": ctx.api_url + "/", "viser_url": ctx.viser_url,
                "zenoh": ctx.zenoh.info() if ctx.zenoh is not None else ctx.zenoh_info,
                "db": str(ctx.settings.db),
                "auth": bool(ctx.settings.token)}

    # --- the 3D view ----------------------------------------------------------------------
    def _view_out(ctx: _State) -> dict:
        v = ctx.view
        return {"enabled": v is not None, "viser_url": ctx.viser_url,
                "following": None if v is None else v.following,
                "run_id": None if v is None else v.run_id}

    @r.get("/view", response_model=S.ViewOut, operation_id="get_view")
    async def get_view(ctx: Ctx) -> dict:
        return _view_out(ctx)

    @r.put("/view", response_model=S.ViewOut, operation_id="put_view", dependencies=[Auth])
    async def put_view(body: S.ViewFollow, ctx: Ctx) -> dict:
        """Make the 3D view draw this live run (null: the newest live run)."""
        if ctx.view is None:
            raise HTTPException(409, "the 3D view is off (--no-viser)")
        if body.run_id is not None:
            _run(ctx, body.run_id)  # 404 unknown, 409 stored-only
        ctx.view.follow(body.run_id)
        return _view_out(ctx)

    # --- presets and scenarios ----------------------------------------------------------
    @r.get("/presets", response_model=list[S.PresetOut], operation_id="list_presets")
    async def presets() -> list[dict]:
        out = []
        for name in sim.list_presets():
            sc = sim.load_preset(name)
            out.append({"id": name, "name": sc.name, "description": sc.description,
                        "agents": len(sc.agents), "kind": sc.partition.kind,
                        "t_final": sc.t_final})
        return out

    @r.get("/presets/{preset_id}", operation_id="get_preset")
    async def preset(preset_id: str) -> dict:
        if preset_id not in sim.list_presets():
            raise HTTPException(404, f"unknown preset {preset_id!r}")
        return sim.load_preset(preset_id).model_dump(mode="json", by_alias=True)

    @r.post("/scenarios", status_code=201, response_model=S.ScenarioOut,
            operation_id="create_scenario", dependencies=[Auth])
    async def create_scenario(body: S.ScenarioUpload, ctx: Ctx) -> dict:
        if body.scenario is not None:
            sc = body.scenario
        else:
            try:
                data = sim._scenario._parse_text(body.content, f"upload.{body.format}")
                sc = sim.parse_scenario(data)
            except sim.ScenarioError as exc:
                raise RequestValidationError([{"loc": ("body", "content"), "msg": str(exc),
                                               "type": "value_error"}]) from None
        try:
            sim.build(sc)  # catches what only a built scenario can tell (placement, field)
        except (sim.ScenarioError, ValueError) as exc:
            raise RequestValidationError([{"loc": ("body", "scenario"), "msg": str(exc),
                                           "type": "value_error"}]) from None
        sid = new_id()
        data = sc.model_dump(mode="json", by_alias=True)
        name = body.name or sc.name
        ctx.store.add_scenario(sid, name, data)
        row = ctx.store.scenario(sid)
        return {"id": sid, "name": name, "created": row["created"], "scenario": data}

    @r.get("/scenarios", response_model=list[S.ScenarioOut], operation_id="list_scenarios")
    async def scenarios(ctx: Ctx) -> list[dict]:
        return ctx.store.scenarios()

    @r.get("/scenarios/{scenario_id}", response_model=S.ScenarioOut,
           operation_id="get_scenario")
    async def scenario(scenario_id: str, ctx: Ctx) -> dict:
        row = ctx.store.scenario(scenario_id)
        if row is None:
            raise HTTPException(404, f"unknown scenario {scenario_id!r}")
        return {"id": row["id"], "name": row["name"], "created": row["created"],
                "scenario": row["body"]}

    # --- runs ---------------------------------------------------------------------------
    @r.post("/runs", status_code=201, response_model=S.RunOut, operation_id="create_run",
            dependencies=[Auth])
    async def create_run(body: S.RunCreate, ctx: Ctx) -> dict:
        if body.preset is not None:
            if body.preset not in sim.list_presets():
                raise HTTPException(404, f"unknown preset {body.preset!r}")
            sc = sim.load_preset(body.preset)
        elif body.scenario_id is not None:
            row = ctx.store.scenario(body.scenario_id)
            if row is None:
                raise HTTPException(404, f"unknown scenario {body.scenario_id!r}")
            sc = sim.parse_scenario(row["body"])
        else:
            sc = body.scenario
        try:
            run = await asyncio.to_thread(
                ctx.runs.create, sc, seed=body.seed, fleet=body.fleet, speed=body.speed,
                preset=body.preset, scenario_id=body.scenario_id,
                max_live=ctx.settings.max_live_runs)
        except Conflict as exc:
            raise HTTPException(409, str(exc)) from None
        except (sim.ScenarioError, ValueError) as exc:
            raise RequestValidationError([{"loc": ("body", "scenario"), "msg": str(exc),
                                           "type": "value_error"}]) from None
        if body.start:
            await _submit(run, run.cmd_start)
        return ctx.runs.record(run.id)

    @r.get("/runs", response_model=list[S.RunOut], operation_id="list_runs")
    async def runs(ctx: Ctx) -> list[dict]:
        out = []
        for row in ctx.store.runs():
            live = ctx.runs.live.get(row["id"])
            if live is not None:
                row["status"] = live.status
                row["t"], row["steps"] = live.snapshot["t"], live.snapshot["step"]
            out.append(row)
        return out

    @r.get("/runs/{run_id}", response_model=S.RunOut, operation_id="get_run")
    async def get_run(run_id: str, ctx: Ctx) -> dict:
        try:
            return ctx.runs.record(run_id)
        except NotFound as exc:
            raise HTTPException(404, str(exc)) from None

    def _control(name: str, method: str):
        async def control(run_id: str, ctx: Ctx) -> dict:
            run = _run(ctx, run_id)
            await _submit(run, getattr(run, method))
            return ctx.runs.record(run_id)
        control.__name__ = f"{name}_run"
        r.add_api_route(f"/runs/{{run_id}}/{name}", control, methods=["POST"],
                        response_model=S.RunOut, operation_id=f"{name}_run",
                        dependencies=[Auth])

    for name in ("start", "pause", "stop", "reset"):
        _control(name, f"cmd_{name}")

    @r.post("/runs/{run_id}/step", response_model=S.RunOut, operation_id="step_run",
            dependencies=[Auth])
    async def step_run(run_id: str, body: S.StepRequest, ctx: Ctx) -> dict:
        run = _run(ctx, run_id)
        taken = await _submit(run, lambda: run.cmd_step(body.steps))
        await asyncio.wrap_future(taken)  # steps go in chunks: commands are served between
        return ctx.runs.record(run_id)

    @r.put("/runs/{run_id}/speed", response_model=S.RunOut, operation_id="put_speed",
           dependencies=[Auth])
    async def put_speed(run_id: str, body: S.SpeedPut, ctx: Ctx) -> dict:
        """The run's pace from now on (its lag is measured from here)."""
        run = _run(ctx, run_id)
        await _submit(run, lambda: run.cmd_speed(body.speed))
        return ctx.runs.record(run_id)

    @r.get("/runs/{run_id}/state", response_model=S.StateOut, operation_id="get_run_state")
    async def state(run_id: str, ctx: Ctx) -> Any:
        run = ctx.runs.live.get(run_id)
        if run is not None:
            return Response(run.snapshot_text()[1], media_type="application/json")
        row = ctx.store.run(run_id)
        if row is None:
            raise HTTPException(404, f"unknown run {run_id!r}")
        if row.get("snapshot") is None:
            raise HTTPException(409, f"run {run_id!r} left no stored state")
        return JSONResponse({**row["snapshot"], "status": row["status"]})

    @r.get("/runs/{run_id}/cells", operation_id="get_run_cells")
    async def cells(run_id: str, ctx: Ctx,
                    max_pixels: Annotated[int, Query(ge=16, le=1024)] = 160) -> dict:
        """The team's cells for drawing: exact polygons, or the label raster (each pixel: the
        owning agent's index, -1 neutral, -2 outside), down-sampled to ``max_pixels``."""
        run = _run(ctx, run_id)
        obs = run.obs
        c = obs.cells
        if c is None:
            return {"kind": None, "polygons": None, "labels": None}
        ids = list(run.state.ids)
        active = [ids[i] for i, a in enumerate(run.params.agents) if a.active]
        out: dict[str, Any] = {"kind": c.kind, "method": c.method, "agents": active}
        if c.polygons is not None:
            out["polygons"] = [p.tolist() for p in c.polygons]
        if c.labels is not None:
            g = c.grid
            step = max(1, -(-max(g.nx, g.ny) // max_pixels))
            lab = c.labels[step // 2::step, step // 2::step]
            out["labels"] = lab.tolist()
            out["extent"] = list(g.extent)
        return out

    @r.patch("/runs/{run_id}/agents/{agent_id}", response_model=S.StateOut,
             operation_id="patch_agent", dependencies=[Auth])
    async def patch_agent(run_id: str, agent_id: str, body: S.AgentPatch, ctx: Ctx) -> Any:
        run = _run(ctx, run_id)
        patch = body.model_dump(exclude_none=True)
        return JSONResponse(await _submit(run, lambda: run.cmd_agent(agent_id, patch)))

    for mode, path in (("hold", "hold"), ("track", "resume")):
        def _mode(mode=mode, path=path):
            async def set_mode(run_id: str, agent_id: str, ctx: Ctx) -> Any:
                run = _run(ctx, run_id)
                return JSONResponse(await _submit(run, lambda: run.cmd_mode(agent_id, mode)))
            r.add_api_route(f"/runs/{{run_id}}/agents/{{agent_id}}/{path}", set_mode,
                            methods=["POST"], response_model=S.StateOut,
                            operation_id=f"{path}_agent", dependencies=[Auth])
        _mode()

    @r.put("/runs/{run_id}/links/{source}/{target}", response_model=S.StateOut,
           operation_id="put_link", dependencies=[Auth])
    async def put_link(run_id: str, source: str, target: str, body: S.LinkPut,
                       ctx: Ctx) -> Any:
        run = _run(ctx, run_id)
        return JSONResponse(await _submit(run, lambda: run.cmd_link(source, target,
                                                                    body.delay)))

    @r.put("/runs/{run_id}/density", response_model=S.StateOut, operation_id="put_density",
           dependencies=[Auth])
    async def put_density(run_id: str, body: S.DensityPut, ctx: Ctx) -> Any:
        run = _run(ctx, run_id)
        peaks = [p.model_dump() for p in body.peaks]
        return JSONResponse(await _submit(run, lambda: run.cmd_density(peaks)))

    @r.put("/runs/{run_id}/partition", response_model=S.StateOut,
           operation_id="put_partition", dependencies=[Auth])
    async def put_partition(run_id: str, body: S.PartitionPut, ctx: Ctx) -> Any:
        run = _run(ctx, run_id)
        data = body.model_dump(exclude_none=True)
        return JSONResponse(await _submit(run, lambda: run.cmd_partition(data)))

    # Exports come in pages: rows after ``since_*`` (exclusive), at most ``limit``; a page
    # cut short says where the rest starts (X-Next-Since-Step / X-Next-Since-Seq, in CSV
    # too). Integers are bounded so SQLite (64-bit) never overflows: 422, not 500. (Query
    # defaults, not Annotated aliases: these annotations are strings FastAPI resolves in
    # the module's globals.)
    def _epoch_q() -> Any:
        return Query(None, ge=0, le=2**62, description="default: the run's current epoch")

    def _since_q(name: str, header: str) -> Any:
        return Query(None, ge=0, le=2**62, description=(
            f"only rows with {name} > since_{name} (exclusive: pass the last {name} "
            f"received, the {header} header); default: from the first"))

    def _limit_q(what: str = "rows") -> Any:
        return Query(PAGE_ROWS, ge=1, le=MAX_PAGE_ROWS, description=(
            f"{what} per page (default {PAGE_ROWS:,}, at most {MAX_PAGE_ROWS:,}); when more "
            f"are left the reply names the next since_* value in a header"))

    def _epoch(ctx: _State, run_id: str, epoch: int | None) -> int:
        """The epoch to export (read without the writer's lock); 404 for an unknown run."""
        current = ctx.store.run_epoch(run_id)
        if current is None:
            raise HTTPException(404, f"unknown run {run_id!r}")
        return current if epoch is None else epoch

    def _paged(page: Page, fmt: str, filename: str) -> Response:
        resp = _table(page.rows, fmt, filename)
        if page.next is not None:
            resp.headers["X-Next-Since-Step"] = str(page.next)
        return resp

    @r.get("/runs/{run_id}/metrics", operation_id="get_run_metrics")
    async def metrics(run_id: str, ctx: Ctx, format: Literal["json", "csv"] = "json",
                      epoch: int | None = _epoch_q(),
                      since_step: int | None = _since_q("step", "X-Next-Since-Step"),
                      limit: int = _limit_q()) -> Response:
        """Per-step metrics of one epoch, in step order (a page: see ``limit``)."""
        page = await asyncio.to_thread(
            lambda: ctx.store.metrics_page(run_id, _epoch(ctx, run_id, epoch), since_step,
                                           limit))
        return _paged(page, format, f"{run_id}-metrics.csv")

    @r.get("/runs/{run_id}/trajectory", operation_id="get_run_trajectory")
    async def trajectory(run_id: str, ctx: Ctx, format: Literal["json", "csv"] = "json",
                         epoch: int | None = _epoch_q(),
                         since_step: int | None = _since_q("step", "X-Next-Since-Step"),
                         limit: int = _limit_q("rows (one per agent per stored step; a "
                                               "page holds whole steps, at least one)")
                         ) -> Response:
        """Stored poses (every step up to 20 Hz), one row per agent per step."""
        page = await asyncio.to_thread(
            lambda: ctx.store.trajectory_page(run_id, _epoch(ctx, run_id, epoch),
                                              since_step, limit))
        return _paged(page, format, f"{run_id}-trajectory.csv")

    @r.get("/runs/{run_id}/events", response_model=list[S.EventOut],
           operation_id="get_run_events")
    async def events(run_id: str, ctx: Ctx, response: Response,
                     since_seq: int | None = _since_q("seq", "X-Next-Since-Seq"),
                     limit: int = _limit_q("events")) -> list[dict]:
        """The run's events (operator edits, commands, errors) in order."""
        def read() -> Page:
            if ctx.store.run_epoch(run_id) is None:
                raise HTTPException(404, f"unknown run {run_id!r}")
            return ctx.store.events_page(run_id, since_seq, limit)

        page = await asyncio.to_thread(read)
        if page.next is not None:
            response.headers["X-Next-Since-Seq"] = str(page.next)
        return page.rows

    @r.websocket("/runs/{run_id}/stream")
    async def stream(ws: WebSocket, run_id: str) -> None:
        """The run's state as JSON text frames, latest value wins for each client."""
        ctx: _State = ws.app.state.covcon
        run = ctx.runs.live.get(run_id) if ctx.runs else None
        if run is None:
            await ws.close(code=4404, reason="unknown or stored-only run")
            return
        await ws.accept()
        # Reading runs beside the sending loop so a client's close is noticed at once.
        closed = asyncio.create_task(ws.receive())
        seen = -1
        try:
            while not closed.done():
                if run.version != seen:
                    seen, text = run.snapshot_text()
                    await ws.send_text(text)
                await asyncio.sleep(0.01)
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            closed.cancel()

    # --- sweeps -------------------------------------------------------------------------
    @r.post("/sweeps", status_code=201, response_model=S.SweepOut,
            operation_id="create_sweep", dependencies=[Auth])
    async def create_sweep(body: S.SweepCreate, ctx: Ctx) -> dict:
        """Run a preset over many seeds in a process pool; queued while ``max_sweeps``
        others run."""
        if body.preset not in sim.list_presets():
            raise HTTPException(404, f"unknown preset {body.preset!r}")
        sc = sim.load_preset(body.preset)
        try:
            sc = sc.with_overrides(body.overrides) if body.overrides else sc
        except sim.ScenarioError as exc:
            raise RequestValidationError([{"loc": ("body", "overrides"), "msg": str(exc),
                                           "type": "value_error"}]) from None
        seeds = body.seeds if body.seeds is not None else list(range(body.count))
        try:
            sid = ctx.sweeps.start(body.preset, sc, seeds, body.t_final, body.jobs,
                                   body.model_dump(mode="json"))
        except Conflict as exc:  # the server is shutting down
            raise HTTPException(409, str(exc)) from None
        return ctx.sweeps.get(sid)

    @r.get("/sweeps/{sweep_id}", response_model=S.SweepOut, operation_id="get_sweep")
    async def get_sweep(sweep_id: str, ctx: Ctx) -> dict:
        out = ctx.sweeps.get(sweep_id)
        if out is None:
            raise HTTPException(404, f"unknown sweep {sweep_id!r}")
        return out

    @r.post("/sweeps/{sweep_id}/cancel", response_model=S.SweepOut,
            operation_id="cancel_sweep", dependencies=[Auth])
    async def cancel_sweep(sweep_id: str, ctx: Ctx) -> dict:
        """Cancel a queued or running sweep (``cancelled``); a running one's worker
        processes are terminated before the reply. 409 for a sweep that has ended."""
        try:
            out = await asyncio.to_thread(ctx.sweeps.cancel, sweep_id)
        except Conflict as exc:
            raise HTTPException(409, str(exc)) from None
        if out is None:
            raise HTTPException(404, f"unknown sweep {sweep_id!r}")
        return out

    @r.get("/sweeps", response_model=list[S.SweepOut], operation_id="list_sweeps")
    async def list_sweeps(ctx: Ctx) -> list[dict]:
        return [ctx.sweeps.get(s["id"]) for s in ctx.store.sweeps()]

    return r


def _table(rows: list[dict], fmt: str, filename: str) -> Response:
    if fmt == "json":
        return JSONResponse(rows)
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return PlainTextResponse(buf.getvalue(), media_type="text/csv", headers={
        "Content-Disposition": f'attachment; filename="{filename}"'})

