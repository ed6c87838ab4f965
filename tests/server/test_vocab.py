"""One vocabulary each: the CLI's choices, the view's dropdowns and the wire schema's enums
are the engine's tuples (``sim.PARTITION_KINDS``, ...) or the server's (``server._vocab``),
and the schemas that carry an engine spec are built from it."""

from __future__ import annotations

import argparse
import contextlib
from typing import Any

import pytest

from covcon import sim
from covcon.server import _schemas as S
from covcon.server import _vocab as V
from covcon.server.cli import _build_parser
from covcon.server.vehicle import AGENT_MODELS


def _choices(command: str, option: str) -> tuple[str, ...]:
    parser = _build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    action = next(a for a in sub.choices[command]._actions if option in a.option_strings)
    return tuple(action.choices)


def test_cli_choices_are_the_vocabularies():
    assert _choices("partition-demo", "--kind") == sim.PARTITION_KINDS
    assert _choices("agent", "--model") == AGENT_MODELS
    assert _choices("swarm", "--model") == AGENT_MODELS
    # the vehicle models covcon agent offers: engine models, in the engine's order
    assert AGENT_MODELS is V.AGENT_MODELS
    assert AGENT_MODELS == tuple(m for m in sim.MODEL_NAMES if m in AGENT_MODELS)


class _Handle:
    def __init__(self, options: Any = None, value: Any = None) -> None:
        self.options, self.value = options, value

    def on_update(self, fn: Any) -> Any:
        return fn

    on_click = on_update


class _Gui:
    """Records the controls a Panel builds (no Viser server)."""

    def __init__(self) -> None:
        self.dropdowns: dict[str, tuple] = {}

    def add_folder(self, *_: Any, **__: Any) -> contextlib.AbstractContextManager:
        return contextlib.nullcontext()

    def add_dropdown(self, label: str, options: Any, initial_value: Any = None) -> _Handle:
        self.dropdowns[label] = tuple(options)
        return _Handle(options, initial_value if initial_value is not None else options[0])

    def __getattr__(self, name: str) -> Any:  # add_button, add_slider, add_uplot, ...
        return lambda *a, **k: _Handle()


def test_view_dropdowns_are_the_vocabularies():
    from covcon.server.view._edits import Edits
    from covcon.server.view._gui import Panel

    gui = _Gui()
    server = type("Server", (), {"gui": gui})()
    edits = Edits(lambda _: None)
    try:
        Panel(server, edits, lambda _: None)
    finally:
        edits.close()
    assert gui.dropdowns["kind"] == sim.PARTITION_KINDS


def _enum(model: type, *path: str, mode: str = "validation") -> tuple:
    """The enum of a field of ``model``'s JSON schema (through $refs and null unions)."""
    schema = model.model_json_schema(mode=mode)
    defs = schema.get("$defs", {})
    node: dict = schema
    for key in path:
        node = node["properties"][key]
        if "$ref" in node:
            node = defs[node["$ref"].rsplit("/", 1)[1]]
    options = [o for o in node.get("anyOf", [node]) if o.get("type") != "null"]
    (only,) = options
    return tuple(only["enum"])


@pytest.mark.parametrize(("model", "path", "values"), [
    (S.PartitionPut, ("kind",), sim.PARTITION_KINDS),
    (S.PartitionPut, ("limited",), sim.LIMITED_KINDS),
    (S.PartitionOut, ("kind",), sim.PARTITION_KINDS),
    (S.AgentPatch, ("source",), sim.AGENT_SOURCES),
    (S.AgentOut, ("source",), sim.AGENT_SOURCES),
    (S.AgentOut, ("mode",), sim.MODES),
    (S.ScenarioUpload, ("format",), sim.SCENARIO_FORMATS),
    (S.RunOut, ("status",), V.RUN_STATUSES),
    (S.StateOut, ("status",), V.RUN_STATUSES),
    (S.StateOut, ("partition", "kind"), sim.PARTITION_KINDS),
    (S.ZCmd, ("mode",), sim.MODES),
    (S.ZCmd, ("u_kind",), sim.COMMAND_KINDS),
    (S.ZAgentState, ("mode",), sim.MODES),
    (S.ZAgentState, ("source",), sim.AGENT_SOURCES),
    (S.ZWorld, ("status",), V.RUN_STATUSES),
    (S.ZScenario, ("status",), V.RUN_STATUSES),
], ids=lambda x: x.__name__ if isinstance(x, type) else None)
def test_schema_enums_are_the_vocabularies(model, path, values):
    assert _enum(model, *path) == values
    assert _enum(model, *path, mode="serialization") == values


def test_run_statuses_are_declared_once():
    assert V.RUN_STATUSES == ("created", "running", "paused", "finished", "stopped",
                              "interrupted", "failed")
    assert V.LIVE_STATUSES == V.RUN_STATUSES[:3]
    assert set(V.LIVE_STATUSES) | set(V.ENDED_STATUSES) == set(V.RUN_STATUSES)
    assert not set(V.LIVE_STATUSES) & set(V.ENDED_STATUSES)


def test_peak_and_gains_schemas_are_built_from_the_engine_specs():
    gains = sim.Scenario.model_fields["gains"].annotation
    assert S.GainsSpec is gains
    assert issubclass(S.PeakIn, sim.PeakSpec)
    for public, spec in ((S.PeakOut, sim.PeakSpec), (S.GainsOut, gains)):
        assert list(public.model_fields) == list(spec.model_fields)
        assert all(f.is_required() for f in public.model_fields.values())
    assert list(S.GainsPatch.model_fields) == list(gains.model_fields)
    assert all(f.default is None for f in S.GainsPatch.model_fields.values())
    # the patch keeps the spec's constraints; the default gains are a valid patch
    assert S.GainsPatch(**gains().model_dump()).model_dump() == gains().model_dump()
    with pytest.raises(ValueError):
        S.GainsPatch(k1=0)
    assert S.GainsPatch(k2=0).model_dump(exclude_none=True) == {"k2": 0.0}
