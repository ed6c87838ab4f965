"""Scenarios: the built-in presets (``/api/presets``) and scenarios uploaded to the store
(``/api/scenarios``, parsed and built in a worker process under a time budget before they
are kept: ``_vet``)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException

from covcon import sim

from ... import _schemas as S
from ...runs import new_id
from .._deps import Auth, Ctx, OffLoop, load_preset
from .._vet import vet

__all__ = ["router"]

router = APIRouter(route_class=OffLoop)  # uploads: large bodies


@router.get("/presets", response_model=list[S.PresetOut], operation_id="list_presets")
async def presets() -> list[dict[str, Any]]:
    out = []
    for name in sim.list_presets():
        sc = sim.load_preset(name)
        out.append({"id": name, "name": sc.name, "description": sc.description,
                    "agents": len(sc.agents), "kind": sc.partition.kind,
                    "t_final": sc.t_final})
    return out


@router.get("/presets/{preset_id}", operation_id="get_preset")
async def preset(preset_id: str) -> dict[str, Any]:
    return load_preset(preset_id).model_dump(mode="json", by_alias=True)


@router.post("/scenarios", status_code=201, response_model=S.ScenarioOut,
             operation_id="create_scenario", dependencies=[Auth])
async def create_scenario(body: S.ScenarioUpload, ctx: Ctx) -> dict[str, Any]:
    # built too: that catches what only a built scenario can tell (placement, field)
    budget = ctx.settings.scenario_budget_s
    if body.scenario is not None:
        data = await vet(budget, ("body", "scenario"),
                         data=body.scenario.model_dump(mode="json", by_alias=True))
    else:
        assert body.content is not None  # ScenarioUpload._one: exactly one of the two
        data = await vet(budget, ("body", "content"), text=body.content,
                         name=f"upload.{body.format}")
    sid = new_id()
    name = body.name or data["name"]
    ctx.store.add_scenario(sid, name, data)
    row = ctx.store.scenario(sid)
    assert row is not None  # just added
    return {"id": sid, "name": name, "created": row["created"], "scenario": data}


@router.get("/scenarios", response_model=list[S.ScenarioOut], operation_id="list_scenarios")
async def scenarios(ctx: Ctx) -> list[dict[str, Any]]:
    return ctx.store.scenarios()


@router.get("/scenarios/{scenario_id}", response_model=S.ScenarioOut,
            operation_id="get_scenario")
async def scenario(scenario_id: str, ctx: Ctx) -> dict[str, Any]:
    row = ctx.store.scenario(scenario_id)
    if row is None:
        raise HTTPException(404, f"unknown scenario {scenario_id!r}")
    return {"id": row["id"], "name": row["name"], "created": row["created"],
            "scenario": row["body"]}
