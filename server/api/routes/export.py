"""Run exports in other tools' formats: ``GET /api/runs/{id}/export.mcap`` (an MCAP file for
Foxglove and ROS 2, streamed while it is written; docs/foxglove.md)."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query
from fastapi.responses import StreamingResponse

from ...export import (
    DEFAULT_SCENE_HZ,
    MAX_SCENE_HZ,
    MIN_SCENE_HZ,
    ExportError,
    McapStream,
    run_epoch,
)
from .._deps import Ctx
from .runs import Epoch

__all__ = ["router"]

router = APIRouter()



@router.get("/runs/{run_id}/export.mcap", operation_id="export_run_mcap",
            response_class=StreamingResponse,
            responses={200: {"content": {"application/octet-stream": {}},
                             "description": "the MCAP file"},
                       404: {"description": "unknown run, or no such epoch"}})
async def export_mcap(run_id: str, ctx: Ctx, epoch: Epoch = None,
                      scene_hz: Annotated[float, Query(
                          ge=MIN_SCENE_HZ, le=MAX_SCENE_HZ,
                          description="scene frames per run second")] = DEFAULT_SCENE_HZ,
                      scene: Annotated[bool, Query(description=(
                          "false: no scene and grids (no re-simulation)"))] = True
                      ) -> StreamingResponse:
    """One run epoch as MCAP (what ``covcon export RUN_ID --mcap FILE`` writes): the
    agents' poses as ``geometry_msgs/msg/PoseStamped`` (CDR), the scene, the density and
    maps grids, the map -> field transform, the events as logs and the metrics as JSON,
    stamped with the run's wall start plus run time (``scene=false``: without the scene
    and grids, which the replay core re-simulates the epoch for). Written by a process of
    its own and sent in chunks as it is written (never whole in memory); a client that
    goes away ends it."""
    try:
        run = await asyncio.to_thread(run_epoch, ctx.store, run_id, epoch)
    except ExportError as exc:
        raise HTTPException(404, str(exc)) from None
    stream = McapStream()
    stream.start(ctx.store, run_id, run.epoch, scene_hz, scene)

    async def body() -> AsyncIterator[bytes]:
        try:
            while (chunk := await asyncio.to_thread(stream.next_chunk)) is not None:
                yield chunk
        finally:
            stream.stop()

    name = f"{run_id}-e{run.epoch}.mcap"
    return StreamingResponse(body(), media_type="application/octet-stream", headers={
        "Content-Disposition": f'attachment; filename="{name}"'})
