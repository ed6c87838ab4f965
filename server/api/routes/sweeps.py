"""Sweeps (``/api/sweeps``): a preset run over a grid of values x many seeds in a process
pool, or on the Dask cluster of the server's settings (``--sweep-cluster``, never the
request's), queued while ``max_sweeps`` others run; read (progress, per-run and per grid
point results so far), listed and cancelled here."""

from __future__ import annotations

import asyncio
from typing import Any

from fastapi import APIRouter, HTTPException

from covcon import sim

from ... import _schemas as S
from ...runs import Conflict
from .._deps import Auth, Ctx, load_preset
from .._errors import invalid

__all__ = ["router"]

router = APIRouter()


@router.post("/sweeps", status_code=201, response_model=S.SweepOut,
             operation_id="create_sweep", dependencies=[Auth])
async def create_sweep(body: S.SweepCreate, ctx: Ctx) -> dict[str, Any]:
    """Run a preset over every point of ``grid`` x the seeds, in a process pool or on the
    server's Dask cluster; queued while ``max_sweeps`` others run."""
    sc = load_preset(body.preset)
    if body.overrides:
        sc = await asyncio.to_thread(_overridden, sc, body.overrides)
    if body.seeds is not None:
        seeds = body.seeds
    else:
        assert body.count is not None  # SweepCreate._seeds: exactly one of seeds, count
        seeds = list(range(body.count))
    try:  # in a thread: a large grid takes a while to check (about 0.2 ms a point)
        sid = await asyncio.to_thread(ctx.sweeps.start, body.preset, sc, seeds, body.t_final,
                                      body.jobs, body.model_dump(mode="json"), grid=body.grid,
                                      cluster=ctx.settings.sweep_cluster)
    except sim.ScenarioError as exc:  # a grid path or value that does not apply
        raise invalid(("body", "grid"), str(exc)) from None
    except Conflict as exc:  # the server is shutting down
        raise HTTPException(409, str(exc)) from None
    return ctx.sweeps.record(sid)


def _overridden(sc: sim.Scenario, overrides: dict[str, Any]) -> sim.Scenario:
    """``sc`` with ``overrides``; 422 naming the first path that does not apply."""
    try:
        return sc.with_overrides(overrides)
    except sim.ScenarioError as exc:
        for path, value in overrides.items():  # which one: the first that fails alone
            try:
                sc.with_overrides({path: value})
            except sim.ScenarioError as one:
                raise invalid(("body", "overrides", path), str(one)) from None
        raise invalid(("body", "overrides"), str(exc)) from None


@router.get("/sweeps/{sweep_id}", response_model=S.SweepOut, operation_id="get_sweep")
async def get_sweep(sweep_id: str, ctx: Ctx) -> dict[str, Any]:
    out = ctx.sweeps.get(sweep_id)
    if out is None:
        raise HTTPException(404, f"unknown sweep {sweep_id!r}")
    return out


@router.post("/sweeps/{sweep_id}/cancel", response_model=S.SweepOut,
             operation_id="cancel_sweep", dependencies=[Auth])
async def cancel_sweep(sweep_id: str, ctx: Ctx) -> dict[str, Any]:
    """Cancel a queued or running sweep (``cancelled``); a running one's worker
    processes are terminated before the reply. 409 for a sweep that has ended."""
    try:
        out = await asyncio.to_thread(ctx.sweeps.cancel, sweep_id)
    except Conflict as exc:
        raise HTTPException(409, str(exc)) from None
    if out is None:
        raise HTTPException(404, f"unknown sweep {sweep_id!r}")
    return out


@router.get("/sweeps", response_model=list[S.SweepOut], operation_id="list_sweeps")
async def list_sweeps(ctx: Ctx) -> list[dict[str, Any]]:
    return [ctx.sweeps.record(s["id"]) for s in ctx.store.sweeps()]
