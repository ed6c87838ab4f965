"""The ``/api`` routes, one module per resource, all behind ``Read`` (beyond loopback
even reads need a token): ``meta`` (health, config, the 3D view), ``scenarios`` (presets
and stored scenarios), ``runs`` (live and stored runs, their commands, edits, exports and
stream), ``export`` (MCAP) and ``sweeps``; ``router`` holds them all."""

from fastapi import APIRouter

from .._deps import Read
from . import export, meta, runs, scenarios, sweeps

__all__ = ["router"]

router = APIRouter(prefix="/api", dependencies=[Read])
router.include_router(meta.router)
router.include_router(scenarios.router)
router.include_router(runs.router)
router.include_router(export.router)
router.include_router(sweeps.router)
