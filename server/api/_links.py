"""OpenAPI links: which response value another operation takes (a run's id, an agent's id,
the current epoch, a stored scenario's or a sweep's id), added to the generated schema
(``install``). Clients can follow them; schemathesis' stateful phase chains calls on them,
so edits and exports are tested on real runs, agents and epochs."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI

__all__ = ["LINKS", "install"]

_RUN_OPS = ("get_run", "start_run", "pause_run", "stop_run", "reset_run", "step_run",
            "put_speed", "get_run_state", "get_run_cells", "get_run_metrics",
            "get_run_trajectory", "get_run_events", "put_density", "put_partition",
            "put_controller")
_SAME_RUN = {"run_id": "$request.path.run_id"}
_AGENT = {**_SAME_RUN, "agent_id": "$response.body#/agents/0/id"}


def _to(op: str, parameters: dict[str, str] | None = None, body: Any = None) -> dict:
    link: dict[str, Any] = {"operationId": op}
    if parameters:
        link["parameters"] = parameters
    if body is not None:
        link["requestBody"] = body
    return link


#: operation id -> (status code -> {link name -> OpenAPI link object})
LINKS: dict[str, dict[str, dict[str, dict]]] = {
    "create_run": {"201": {
        **{op: _to(op, {"run_id": "$response.body#/id"}) for op in _RUN_OPS},
        "put_view": _to("put_view", body={"run_id": "$response.body#/id"})}},
    # replay: a frame of the run's newest stored step, a fork there (itself a run)
    "step_run": {"200": {
        "get_run_frame": _to("get_run_frame", {**_SAME_RUN, "step": "$response.body#/steps",
                                               "epoch": "$response.body#/epoch"}),
        "fork_run": _to("fork_run", _SAME_RUN, body={"step": "$response.body#/steps",
                                                     "epoch": "$response.body#/epoch"})}},
    "fork_run": {"201": {op: _to(op, {"run_id": "$response.body#/id"})
                         for op in ("get_run", "step_run", "get_run_state", "stop_run")}},
    "list_runs": {"200": {op: _to(op, {"run_id": "$response.body#/0/id"})
                          for op in ("get_run", "get_run_state", "get_run_events")}},
    "get_run": {"200": {op: _to(op, {**_SAME_RUN, "epoch": "$response.body#/epoch"})
                        for op in ("get_run_metrics", "get_run_trajectory")}},
    "reset_run": {"200": {op: _to(op, {**_SAME_RUN, "epoch": "$response.body#/epoch"})
                          for op in ("get_run_metrics", "get_run_trajectory")}},
    "get_run_state": {"200": {
        **{op: _to(op, _AGENT) for op in ("patch_agent", "hold_agent", "resume_agent")},
        "put_link": _to("put_link", {**_SAME_RUN, "source": "$response.body#/agents/0/id",
                                     "target": "$response.body#/agents/1/id"})}},
    "create_scenario": {"201": {
        "get_scenario": _to("get_scenario", {"scenario_id": "$response.body#/id"}),
        "create_run": _to("create_run", body={"scenario_id": "$response.body#/id",
                                              "speed": "max"})}},
    "list_presets": {"200": {"get_preset": _to("get_preset",
                                               {"preset_id": "$response.body#/0/id"})}},
    "create_sweep": {"201": {op: _to(op, {"sweep_id": "$response.body#/id"})
                             for op in ("get_sweep", "cancel_sweep")}},
}


def _add(schema: dict) -> dict:
    ops = {op["operationId"]: op for path in schema.get("paths", {}).values()
           for op in path.values() if isinstance(op, dict) and "operationId" in op}
    for source, by_status in LINKS.items():
        for status, links in by_status.items():
            response = ops[source]["responses"][status]
            response["links"] = {name: link for name, link in links.items()
                                 if link["operationId"] in ops}
    return schema


def install(app: FastAPI) -> None:
    """Serve ``app``'s OpenAPI schema with the links."""
    generate = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = _add(generate())
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]  # FastAPI's documented override
