"""Sweeps (``/api/sweeps``): a preset run over many seeds in a process pool, queued while
``max_sweeps`` others run; read, listed and cancelled here."""

from __future__ import annotations

import asyncio
from typing import Any

from fastapi import APIRouter, HTTPException

import sim

from ... import _schemas as S
from ...runs import Conflict
from .._deps import Auth, Ctx, load_preset
from .._errors import invalid

__all__ = ["router"]

router = APIRouter()


@router.post("/sweeps", status_code=201, response_model=S.SweepOut,
             operation_id="create_sweep", dependencies=[Auth])
async def create_sweep(body: S.SweepCreate, ctx: Ctx) -> dict[str, Any]:
    """Run a preset over many seeds in a process pool; queued while ``max_sweeps``
    others run."""
    sc = load_preset(body.preset)
    try:
        sc = sc.with_overrides(body.overrides) if body.overrides else sc
    except sim.ScenarioError as exc:
        raise invalid(("body", "overrides"), str(exc)) from None
    if body.seeds is not None:
        seeds = body.seeds
    else:
        assert body.count is not None  # SweepCreate._seeds: exactly one of seeds, count
        seeds = list(range(body.count))
    try:
        sid = ctx.sweeps.start(body.preset, sc, seeds, body.t_final, body.jobs,
                               body.model_dump(mode="json"))
    except Conflict as exc:  # the server is shutting down
        raise HTTPException(409, str(exc)) from None
    return ctx.sweeps.record(sid)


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
