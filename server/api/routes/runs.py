"""Runs (``/api/runs``): create and list them, their controls (start, pause, stop, reset,
step, speed), their state, cells, priority density and probability maps (for drawing), the
operator's edits (agents, hold / resume, links, density, partition, controller law), the
paged metrics / trajectory / events exports and the WebSocket state stream."""

from __future__ import annotations

import asyncio
import csv
import io
import weakref
from typing import Annotated, Any, Literal

from fastapi import APIRouter, HTTPException, Query, WebSocket
from fastapi.responses import JSONResponse, PlainTextResponse, Response
from starlette.websockets import WebSocketDisconnect

from covcon import sim

from ... import _schemas as S
from ..._grids import grid_json, sample_density
from ...runs import Conflict, NotFound
from ...store import MAX_PAGE_ROWS, PAGE_ROWS, Page
from .._deps import WS_PROTOCOL, AppState, Auth, Ctx, OffLoop, live_run, load_preset, submit
from .._errors import invalid
from .._vet import vet

__all__ = ["router"]

router = APIRouter(route_class=OffLoop)  # inline scenarios: large bodies


@router.post("/runs", status_code=201, response_model=S.RunOut, operation_id="create_run",
             dependencies=[Auth])
async def create_run(body: S.RunCreate, ctx: Ctx) -> dict[str, Any]:
    if body.preset is not None:
        sc = load_preset(body.preset)
    else:  # built once in the worker under the time budget (placement depends on the seed)
        if body.scenario_id is not None:
            row = ctx.store.scenario(body.scenario_id)
            if row is None:
                raise HTTPException(404, f"unknown scenario {body.scenario_id!r}")
            data, loc = row["body"], ("body", "scenario_id")
        else:
            assert body.scenario is not None  # RunCreate._one_source: exactly one source
            data, loc = body.scenario.model_dump(mode="json", by_alias=True), ("body", "scenario")
        sc = sim.parse_scenario(await vet(ctx.settings.scenario_budget_s, loc, data=data,
                                          seed=body.seed))
    try:
        run = await asyncio.to_thread(
            ctx.runs.create, sc, seed=body.seed, fleet=body.fleet, speed=body.speed,
            preset=body.preset, scenario_id=body.scenario_id,
            max_live=ctx.settings.max_live_runs)
    except Conflict as exc:
        raise HTTPException(409, str(exc)) from None
    except (sim.ScenarioError, ValueError) as exc:
        raise invalid(("body", "scenario"), str(exc)) from None
    if body.start:
        await submit(run, run.cmd_start)
    return ctx.runs.record(run.id)


@router.get("/runs", response_model=list[S.RunOut], operation_id="list_runs")
async def runs(ctx: Ctx) -> list[dict[str, Any]]:
    return [ctx.runs.overlay(row) for row in ctx.store.runs()]


@router.get("/runs/{run_id}", response_model=S.RunOut, operation_id="get_run")
async def get_run(run_id: str, ctx: Ctx) -> dict[str, Any]:
    try:
        return ctx.runs.record(run_id)
    except NotFound as exc:
        raise HTTPException(404, str(exc)) from None


def _json(text: str) -> Response:
    """An edit's reply: the state right after it, as the worker encoded it."""
    return Response(text, media_type="application/json")


def _control(name: str) -> None:
    """Register ``POST /runs/{run_id}/<name>`` (operation ``<name>_run``): the run's
    ``cmd_<name>``, answered with its record."""
    async def control(run_id: str, ctx: Ctx) -> dict[str, Any]:
        run = live_run(ctx, run_id)
        # start, pause and stop need no engine: answered even while it computes
        await submit(run, getattr(run, f"cmd_{name}"), quick=name != "reset")
        return ctx.runs.record(run_id)

    control.__name__ = f"{name}_run"
    router.add_api_route(f"/runs/{{run_id}}/{name}", control, methods=["POST"],
                         response_model=S.RunOut, operation_id=f"{name}_run",
                         dependencies=[Auth])


for _name in ("start", "pause", "stop", "reset"):
    _control(_name)


@router.post("/runs/{run_id}/step", response_model=S.RunOut, operation_id="step_run",
             dependencies=[Auth])
async def step_run(run_id: str, body: S.StepRequest, ctx: Ctx) -> dict[str, Any]:
    run = live_run(ctx, run_id)
    taken = await submit(run, lambda: run.cmd_step(body.steps))
    await asyncio.wrap_future(taken)  # steps go in chunks: commands are served between
    return ctx.runs.record(run_id)


@router.put("/runs/{run_id}/speed", response_model=S.RunOut, operation_id="put_speed",
            dependencies=[Auth])
async def put_speed(run_id: str, body: S.SpeedPut, ctx: Ctx) -> dict[str, Any]:
    """The run's pace from now on (its lag is measured from here)."""
    run = live_run(ctx, run_id)
    await submit(run, lambda: run.cmd_speed(body.speed), quick=True)
    return ctx.runs.record(run_id)


@router.get("/runs/{run_id}/state", response_model=S.StateOut, operation_id="get_run_state")
async def state(run_id: str, ctx: Ctx) -> Response:
    run = ctx.runs.live.get(run_id)
    if run is not None:
        return Response(run.snapshot_text()[1], media_type="application/json")
    row = ctx.store.run(run_id)
    if row is None:
        raise HTTPException(404, f"unknown run {run_id!r}")
    if row.get("snapshot") is None:
        raise HTTPException(409, f"run {run_id!r} left no stored state")
    return JSONResponse({**row["snapshot"], "status": row["status"]})


@router.get("/runs/{run_id}/cells", operation_id="get_run_cells")
async def cells(run_id: str, ctx: Ctx,
                max_pixels: Annotated[int, Query(ge=16, le=1024)] = 160) -> dict[str, Any]:
    """The team's cells for drawing: exact polygons, or the label raster (each pixel: the
    owning agent's index, -1 neutral, -2 outside), down-sampled to ``max_pixels``; and
    ``boundaries``, the exact outlines of every cell and neutral region for every kind
    (``sim.Boundaries``: bisectors, Apollonius circles, hyperbola branches, in metres), each
    ring ``{"agent": id or null (neutral), "points": [[x, y], ...]}`` (outer rings
    counter-clockwise, holes clockwise), its vertices exact and within a quarter of a
    ``max_pixels`` pixel of the curve between them."""
    run = live_run(ctx, run_id)
    c = run.obs.cells
    if c is None:
        return {"kind": None, "polygons": None, "labels": None, "boundaries": None}
    ids = list(run.state.ids)
    active = [ids[i] for i, a in enumerate(run.params.agents) if a.active]
    out: dict[str, Any] = {"kind": c.kind, "method": c.method, "agents": active}
    if c.polygons is not None:
        out["polygons"] = [p.tolist() for p in c.polygons]
    g = c.grid
    if c.labels is not None and g is not None:  # the raster method sets both
        step = max(1, -(-max(g.nx, g.ny) // max_pixels))
        lab = c.labels[step // 2::step, step // 2::step]
        out["labels"] = lab.tolist()
        out["extent"] = list(g.extent)
    out["boundaries"] = (await asyncio.to_thread(_boundaries, c, c.field, active, max_pixels)
                         if c.n == len(active) and c.field is not None else None)
    return out


# each drawn cells' outlines once per resolution, however many consoles ask
_OUTLINES: weakref.WeakKeyDictionary[sim.Cells, dict[int, list[dict[str, Any]]]] = (
    weakref.WeakKeyDictionary())


def _boundaries(c: sim.Cells, field: sim.Field, agents: list[str], max_pixels: int
                ) -> list[dict[str, Any]]:
    done = _OUTLINES.setdefault(c, {})
    if max_pixels not in done:
        x0, y0, x1, y1 = field.bounds
        b = c.boundaries(None if c.grid is None else max(128, max_pixels))
        b = b.simplified(0.25 * max(x1 - x0, y1 - y0) / max_pixels)
        done[max_pixels] = [{"agent": agents[o] if o >= 0 else None, "points": r.tolist()}
                            for r, o in zip(b.rings, b.owner.tolist(), strict=True)]
    return done[max_pixels]


@router.get("/runs/{run_id}/frame", response_model=S.FrameOut, operation_id="get_run_frame",
            responses={404: {"description": "unknown run, epoch or step"},
                       409: {"description": "the run cannot be replayed"},
                       503: {"description": "the replay worker died (ask again)"}})
async def frame(run_id: str, ctx: Ctx,
                step: Annotated[int, Query(ge=0, le=2**62, description="a stored step")],
                epoch: Annotated[int | None, Query(ge=0, le=2**62, description=(
                    "default: the run's newest epoch"))] = None,
                density: Annotated[bool, Query(description="add the priority grid")] = False,
                maps: Annotated[bool, Query(description="add a mission's maps")] = False
                ) -> Response:
    """A stored step of a run (live, ended or known only from the store) replayed by the
    deterministic engine from its scenario, seed and edits (docs/rest.md, "Replay"): the
    state as ``GET /state`` gave it then, the cells, the events of that step. Never
    changes the run; computed in a worker process of its own."""
    service = ctx.replay
    if service is None:
        raise HTTPException(503, "the replay service is not running")
    status, body = await service.frame(run_id, epoch, step, density, maps)
    return Response(body, status_code=status, media_type="application/json")


@router.post("/runs/{run_id}/fork", status_code=201, response_model=S.RunOut,
             operation_id="fork_run", dependencies=[Auth],
             responses={404: {"description": "unknown run, epoch or step"},
                        409: {"description": "too many live runs, or the engine cannot "
                                             "re-simulate the parent"}})
async def fork(run_id: str, body: S.ForkRequest, ctx: Ctx) -> dict[str, Any]:
    """A new paused run whose state is the parent's at that stored step (positions,
    velocities, maps, every edit in force), re-simulated in its own engine process;
    linked to its parent (``parent``, ``parent_epoch``, ``parent_step``)."""
    from ...replay import ReplayError, fork_run

    try:
        run = await asyncio.to_thread(fork_run, ctx.runs, run_id, body.step, body.epoch,
                                      max_live=ctx.settings.max_live_runs)
    except ReplayError as exc:
        raise HTTPException(404, str(exc)) from None
    except Conflict as exc:
        raise HTTPException(409, str(exc)) from None
    except Exception as exc:  # an engine that cannot re-simulate it: not the server's 500
        raise HTTPException(409, f"the run cannot be forked: {type(exc).__name__}: {exc}"
                            ) from None
    return ctx.runs.record(run.id)


MAX_DENSITY_PIXELS = 512  #: the longest side of GET /density's grid


@router.get("/runs/{run_id}/density", response_model=S.DensityOut,
            operation_id="get_run_density")
async def density(run_id: str, ctx: Ctx,
                  pixels: Annotated[int, Query(ge=8, le=MAX_DENSITY_PIXELS, description=(
                      "pixels along the bounding box's longer side (square pixels)"))] = 128
                  ) -> dict[str, Any]:
    """The run's priority phi (a coverage run's density of any kind, edited peaks
    included; a mission's priority from its newest maps [6.7]) sampled at the pixel
    centres of a grid over the field's bounding box, for a heat map. ``version`` is the
    state's ``density_version``: the same version is the same density, so a client fetches
    again only when the state's changes."""
    run = live_run(ctx, run_id)
    version, dens = run.priority_density()
    done = _DENSITY.setdefault(run, {})
    key = (version, pixels)
    if key not in done:
        field = run.params.field
        out = await asyncio.to_thread(lambda: grid_json(*sample_density(dens, field, pixels), 12))
        done.clear()  # only the newest version is asked for again
        done[key] = {"run_id": run_id, "version": version, "kind": type(dens).__name__, **out}
    return done[key]


# each version's grid once per resolution, however many consoles ask
_DENSITY: weakref.WeakKeyDictionary[Any, dict[tuple[int, int], dict[str, Any]]] = (
    weakref.WeakKeyDictionary())


@router.get("/runs/{run_id}/maps", response_model=S.MapsOut, operation_id="get_run_maps",
            responses={404: {"description": "unknown run, or not a search mission"}})
async def maps(run_id: str, ctx: Ctx) -> dict[str, Any]:
    """A chapter 6 mission's probability maps summed over the real targets (what Zenoh's
    ``covcon/<fleet>/maps`` carries); ``version`` is the state's ``search.version``. 404
    for a run that is not a mission."""
    run = live_run(ctx, run_id)
    search = run.state_out.search  # read first: the maps are at least as new
    layer = run.map_layer()
    if layer is None or search is None:
        raise HTTPException(404, f"run {run_id!r} is not a search mission; it has no "
                                 f"probability maps")
    values, extent = layer
    return {"run_id": run_id, "version": search.version,
            "extent": [float(x) for x in extent], "shape": list(values.shape),
            "values": await asyncio.to_thread(lambda: values.round(9).tolist())}


@router.patch("/runs/{run_id}/agents/{agent_id}", response_model=S.StateOut,
              operation_id="patch_agent", dependencies=[Auth])
async def patch_agent(run_id: str, agent_id: str, body: S.AgentPatch, ctx: Ctx
                      ) -> Response:
    run = live_run(ctx, run_id)
    patch = body.model_dump(exclude_none=True)
    return _json(await submit(run, lambda: run.cmd_agent(agent_id, patch)))


@router.post("/runs/{run_id}/agents/{agent_id}/hold", response_model=S.StateOut,
             operation_id="hold_agent", dependencies=[Auth])
async def hold_agent(run_id: str, agent_id: str, ctx: Ctx) -> Response:
    return await _set_mode(ctx, run_id, agent_id, "hold")


@router.post("/runs/{run_id}/agents/{agent_id}/resume", response_model=S.StateOut,
             operation_id="resume_agent", dependencies=[Auth])
async def resume_agent(run_id: str, agent_id: str, ctx: Ctx) -> Response:
    return await _set_mode(ctx, run_id, agent_id, "track")


async def _set_mode(ctx: AppState, run_id: str, agent_id: str, mode: str) -> Response:
    run = live_run(ctx, run_id)
    # quick: answered (a hold also sent to the vehicle) even while the engine computes
    return _json(await submit(run, lambda: run.cmd_mode(agent_id, mode), quick=True))


@router.put("/runs/{run_id}/links/{source}/{target}", response_model=S.StateOut,
            operation_id="put_link", dependencies=[Auth])
async def put_link(run_id: str, source: str, target: str, body: S.LinkPut, ctx: Ctx
                   ) -> Response:
    run = live_run(ctx, run_id)
    return _json(await submit(run, lambda: run.cmd_link(source, target, body.delay)))


@router.put("/runs/{run_id}/density", response_model=S.StateOut, operation_id="put_density",
            dependencies=[Auth])
async def put_density(run_id: str, body: S.DensityPut, ctx: Ctx) -> Response:
    run = live_run(ctx, run_id)
    peaks = [p.model_dump() for p in body.peaks]
    return _json(await submit(run, lambda: run.cmd_density(peaks)))


@router.put("/runs/{run_id}/partition", response_model=S.StateOut,
            operation_id="put_partition", dependencies=[Auth])
async def put_partition(run_id: str, body: S.PartitionPut, ctx: Ctx) -> Response:
    run = live_run(ctx, run_id)
    data = body.model_dump(exclude_none=True)
    return _json(await submit(run, lambda: run.cmd_partition(data)))


@router.put("/runs/{run_id}/controller", response_model=S.StateOut,
            operation_id="put_controller", dependencies=[Auth])
async def put_controller(run_id: str, body: S.ControllerPut, ctx: Ctx) -> Response:
    """The coverage law from the next step on: the source's or the mass-normalised one."""
    run = live_run(ctx, run_id)
    return _json(await submit(run, lambda: run.cmd_controller(body.law)))


@router.put("/runs/{run_id}/frame", response_model=S.StateOut, operation_id="put_frame",
            dependencies=[Auth])
async def put_frame(run_id: str, body: S.FramePut, ctx: Ctx) -> Response:
    """Where the field sits in the lab's map frame: the transform of every ROS 2 link of
    the run, both ways (docs/ros2.md, "Frames")."""
    run = live_run(ctx, run_id)
    frame = body.model_dump()
    return _json(await submit(run, lambda: run.cmd_frame(frame)))


# Exports come in pages: rows after ``since_*`` (exclusive), at most ``limit``; a page cut
# short says where the rest starts (X-Next-Since-Step / X-Next-Since-Seq, in CSV too).
# Integers are bounded so SQLite (64-bit) never overflows: 422, not 500.
def _since(name: str, header: str) -> Any:
    return Query(ge=0, le=2**62, description=(
        f"only rows with {name} > since_{name} (exclusive: pass the last {name} "
        f"received, the {header} header); default: from the first"))


def _limit(what: str = "rows") -> Any:
    return Query(ge=1, le=MAX_PAGE_ROWS, description=(
        f"{what} per page (default {PAGE_ROWS:,}, at most {MAX_PAGE_ROWS:,}); when more "
        f"are left the reply names the next since_* value in a header"))


Epoch = Annotated[int | None, Query(ge=0, le=2**62,
                                    description="default: the run's current epoch")]
SinceStep = Annotated[int | None, _since("step", "X-Next-Since-Step")]
SinceSeq = Annotated[int | None, _since("seq", "X-Next-Since-Seq")]


def _epoch(ctx: AppState, run_id: str, epoch: int | None) -> int:
    """The epoch to export (read without the writer's lock); 404 for an unknown run."""
    current = ctx.store.run_epoch(run_id)
    if current is None:
        raise HTTPException(404, f"unknown run {run_id!r}")
    return current if epoch is None else epoch


def _table(rows: list[dict[str, Any]], fmt: str, filename: str) -> Response:
    if fmt == "json":
        return JSONResponse(rows)
    buf = io.StringIO()
    if rows:
        w = csv.DictWriter(buf, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return PlainTextResponse(buf.getvalue(), media_type="text/csv", headers={
        "Content-Disposition": f'attachment; filename="{filename}"'})


def _paged(page: Page, fmt: str, filename: str) -> Response:
    resp = _table(page.rows, fmt, filename)
    if page.next is not None:
        resp.headers["X-Next-Since-Step"] = str(page.next)
    return resp


@router.get("/runs/{run_id}/metrics", operation_id="get_run_metrics")
async def metrics(run_id: str, ctx: Ctx, format: Literal["json", "csv"] = "json",
                  epoch: Epoch = None, since_step: SinceStep = None,
                  limit: Annotated[int, _limit()] = PAGE_ROWS) -> Response:
    """Per-step metrics of one epoch, in step order (a page: see ``limit``)."""
    page = await asyncio.to_thread(
        lambda: ctx.store.metrics_page(run_id, _epoch(ctx, run_id, epoch), since_step,
                                       limit))
    return _paged(page, format, f"{run_id}-metrics.csv")


@router.get("/runs/{run_id}/trajectory", operation_id="get_run_trajectory")
async def trajectory(run_id: str, ctx: Ctx, format: Literal["json", "csv"] = "json",
                     epoch: Epoch = None, since_step: SinceStep = None,
                     limit: Annotated[int, _limit("rows (one per agent per stored step; a "
                                                  "page holds whole steps, at least one)")
                                      ] = PAGE_ROWS) -> Response:
    """Stored poses (every step up to 20 Hz), one row per agent per step."""
    page = await asyncio.to_thread(
        lambda: ctx.store.trajectory_page(run_id, _epoch(ctx, run_id, epoch), since_step,
                                          limit))
    return _paged(page, format, f"{run_id}-trajectory.csv")


@router.get("/runs/{run_id}/events", response_model=list[S.EventOut],
            operation_id="get_run_events")
async def events(run_id: str, ctx: Ctx, response: Response, since_seq: SinceSeq = None,
                 limit: Annotated[int, _limit("events")] = PAGE_ROWS) -> list[dict[str, Any]]:
    """The run's events (operator edits, commands, errors) in order."""
    def read() -> Page:
        if ctx.store.run_epoch(run_id) is None:
            raise HTTPException(404, f"unknown run {run_id!r}")
        return ctx.store.events_page(run_id, since_seq, limit)

    page = await asyncio.to_thread(read)
    if page.next is not None:
        response.headers["X-Next-Since-Seq"] = str(page.next)
    return page.rows


@router.websocket("/runs/{run_id}/stream")
async def stream(ws: WebSocket, run_id: str, ctx: Ctx) -> None:
    """The run's state as JSON text frames, latest value wins for each client."""
    run = ctx.runs.live.get(run_id) if ctx.started else None
    if run is None:
        await ws.close(code=4404, reason="unknown or stored-only run")
        return
    # a browser that sent its token as a subprotocol needs one of its offers echoed back
    await ws.accept(subprotocol=WS_PROTOCOL if WS_PROTOCOL in ws.scope.get("subprotocols", ())
                    else None)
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
