"""The server itself: ``/api/health``, ``/api/config`` (versions, URLs, Zenoh, database,
auth), ``/api/vocabulary`` (every choice the console offers) and ``/api/view``, which live run
the 3D view draws."""

from __future__ import annotations

import os
from importlib import metadata
from typing import Any

from fastapi import APIRouter, HTTPException, Request

from covcon import sim

from ... import _schemas as S
from ... import _vocab as V
from ...ros2._profiles import PROFILES
from ...store import Policy
from .._deps import AppState, Auth, Ctx, full_access, live_run

__all__ = ["router", "version"]

router = APIRouter()


def version() -> str:
    """The installed covcon version (``0+unknown`` from an uninstalled tree)."""
    try:
        return metadata.version("covcon")
    except metadata.PackageNotFoundError:
        return "0+unknown"


@router.get("/health", response_model=S.HealthOut, operation_id="health")
async def health(ctx: Ctx) -> dict[str, Any]:
    """Up, its version, and the database's size on disk beside the retention policy's caps
    (two ``stat`` calls: as cheap as before)."""
    return {"status": "ok", "version": version(), "db": _db_out(ctx)}


def _db_out(ctx: AppState) -> dict[str, Any] | None:
    path = str(ctx.settings.db)
    if path == ":memory:":
        return None
    file, wal = (_size(path), _size(path + "-wal"))
    policy = Policy.from_settings(ctx.settings)
    m = ctx.retention
    last = None if m is None else m.last
    return {"bytes": file + wal, "file_bytes": file, "wal_bytes": wal,
            "used_bytes": None if last is None else last.used_after,
            "cap_bytes": policy.file_cap_bytes, "run_cap_bytes": policy.run_cap_bytes,
            "retention": policy.enabled, "passes": 0 if m is None else m.passes,
            "longest_hold_ms": 0.0 if m is None else round(m.longest_hold_s * 1e3, 3),
            "transactions": 0 if m is None else m.transactions,
            "slow_holds": 0 if m is None else m.slow_holds}


def _size(path: str) -> int:
    try:
        return os.stat(path).st_size
    except OSError:
        return 0


def _model_out(name: sim.ModelName) -> dict[str, Any]:
    """A vehicle model with its traits, and whether ``covcon agent`` offers it."""
    model = sim.make_model(name)
    return {"name": name, "command": model.command, "airborne": model.airborne,
            "agent": name in V.AGENT_MODELS}


@router.get("/vocabulary", response_model=S.VocabularyOut, operation_id="vocabulary")
async def vocabulary() -> dict[str, Any]:
    """The partition kinds with their traits, the coverage laws, controllers, limited-range
    readings, vehicle models, offered speeds, run statuses and the ROS 2 profiles, dialects
    and distributions, from the registries that
    define them (the console fills its choices from here)."""
    return {
        "partition_kinds": [
            {"name": t.name, "label": t.label, "equation": t.equation, "weighted": t.weighted,
             "guaranteed": t.guaranteed, "certain": t.certain}
            for t in sim.PARTITIONS.values()],
        "laws": [{"name": k, "label": V.LAW_LABELS[k]} for k in sim.LAW_KINDS],
        "controllers": list(sim.CONTROLLER_KINDS),
        "limited": list(sim.LIMITED_KINDS),
        "models": [_model_out(m) for m in sim.MODEL_NAMES],
        "speeds": list(V.SPEED_CHOICES),
        "max_speed": V.MAX_SPEED,
        "statuses": list(V.RUN_STATUSES),
        "ros2_profiles": [
            {"name": p.name, "pose_types": list(p.pose_types), "setpoints": list(p.setpoint_kinds),
             "rate_hz": p.rate_hz, "airborne": p.airborne, "convention": p.convention}
            for p in PROFILES.values()],
        "ros2_dialects": list(sim.ROS2_DIALECTS),
        "ros2_distros": list(sim.ROS2_DISTROS),
    }


@router.get("/config", response_model=S.ConfigOut, operation_id="config")
async def config(ctx: Ctx, request: Request) -> dict[str, Any]:
    """Versions, URLs, Zenoh and auth; the database path only for a client with full
    access (no token set, or it carries it)."""
    vers = {}
    for p in ("covcon", "numpy", "scipy", "numba", "fastapi", "viser", "eclipse-zenoh"):
        try:
            vers[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            continue
    return {"version": version(), "versions": vers, "api_url": ctx.api_url,
            "console_url": ctx.api_url + "/", "viser_url": ctx.viser_url,
            "zenoh": ctx.zenoh.info() if ctx.zenoh is not None else {"enabled": False},
            "db": str(ctx.settings.db) if full_access(request) else None,
            "auth": bool(ctx.settings.token)}


def _view_out(ctx: AppState) -> dict[str, Any]:
    v = ctx.view
    return {"enabled": v is not None, "viser_url": ctx.viser_url,
            "following": None if v is None else v.following,
            "run_id": None if v is None else v.run_id,
            "read_only": ctx.settings.view_read_only}


@router.get("/view", response_model=S.ViewOut, operation_id="get_view")
async def get_view(ctx: Ctx) -> dict[str, Any]:
    return _view_out(ctx)


@router.put("/view", response_model=S.ViewOut, operation_id="put_view", dependencies=[Auth])
async def put_view(body: S.ViewFollow, ctx: Ctx) -> dict[str, Any]:
    """Make the 3D view draw this live run (null: the newest live run)."""
    if ctx.view is None:
        raise HTTPException(409, "the 3D view is off (--no-viser)")
    if body.run_id is not None:
        live_run(ctx, body.run_id)  # 404 unknown, 409 stored-only
    ctx.view.follow(body.run_id)
    return _view_out(ctx)
