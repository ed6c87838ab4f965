"""The live Foxglove channel (``covcon serve --foxglove``): a WebSocket client subscribes
to the SDK's server as the Foxglove app does (``foxglove.sdk.v1``), decodes the scene from
the schema the server advertises, and beyond loopback needs the token."""

from __future__ import annotations

import asyncio
import base64
import json
import struct
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory as PbDecoders
from mcap_ros2.decoder import DecoderFactory as Ros2Decoders
from websockets.asyncio.client import connect
from websockets.exceptions import InvalidStatus

from covcon.server._settings import Settings
from covcon.server.api import create_app
from covcon.server.export import FoxgloveLive, export_mcap

from .conftest import settings, wait_for

TOKEN = "a-lab-token-of-16-chars"


def _decoder(ch: dict[str, Any]) -> Any:
    if ch["encoding"] == "protobuf":
        schema = Schema(id=ch["id"], name=ch["schemaName"], encoding="protobuf",
                        data=base64.b64decode(ch["schema"]))
        return PbDecoders().decoder_for("protobuf", schema)
    if ch["encoding"] == "cdr":
        schema = Schema(id=ch["id"], name=ch["schemaName"], encoding="ros2msg",
                        data=ch["schema"].encode())
        return Ros2Decoders().decoder_for("cdr", schema)
    return json.loads


async def _receive(url: str, topics: list[str], n: int = 2, **kw: Any
                   ) -> tuple[str | None, dict[str, list[Any]]]:
    """Subscribe to ``topics`` and decode ``n`` messages of each (as the Foxglove app)."""
    got: dict[str, list[Any]] = {t: [] for t in topics}
    async with connect(url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"],
                       max_size=None, **kw) as ws:
        info = json.loads(await ws.recv())
        assert info["op"] == "serverInfo"
        subs: dict[int, tuple[str, Any]] = {}
        async with asyncio.timeout(30):
            while any(len(v) < n for v in got.values()):
                msg = await ws.recv()
                if isinstance(msg, str):
                    d = json.loads(msg)
                    if d["op"] != "advertise":
                        continue
                    new = [c for c in d["channels"] if c["topic"] in topics]
                    for c in new:
                        subs[len(subs) + 1] = (c["topic"], _decoder(c))
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": sid, "channelId": c["id"]} for sid, c in zip(
                            range(len(subs) - len(new) + 1, len(subs) + 1), new,
                            strict=True)]}))
                    continue
                assert msg[0] == 1  # message data: subscription, log time, payload
                sid, _ = struct.unpack_from("<IQ", msg, 1)
                topic, decode = subs[sid]
                got[topic].append(decode(bytes(msg[13:])))
        return ws.subprotocol, got


@pytest.fixture
def live(tmp_path, small):
    with TestClient(create_app(settings(tmp_path, foxglove_port=0))) as c:
        ctx = c.app.state.covcon
        rid = c.post("/api/runs", json={"scenario": small, "fleet": "lab"}).json()["id"]
        c.post(f"/api/runs/{rid}/start")
        wait_for(lambda: c.get(f"/api/runs/{rid}/state").json()["step"] > 5)
        yield c, ctx.foxglove, rid


def test_a_client_subscribes_and_decodes_the_live_scene_and_poses(live):
    c, fox, rid = live
    proto, got = asyncio.run(_receive(f"ws://127.0.0.1:{fox.port}", [
        "/covcon/scene", "/lab/a2/pose", "/covcon/metrics", "/covcon/density"], n=2))
    assert proto == "foxglove.sdk.v1"
    for upd in got["/covcon/scene"]:
        ids = [e.id for e in upd.entities]
        for a in ("a0", "a1", "a2", "a3"):
            assert f"lab/agent/{a}" in ids and f"lab/cell/{a}" in ids
        assert all(d.type == 0 for d in upd.deletions)  # by id: runs share the topic
    st = c.get(f"/api/runs/{rid}/state").json()
    pose = got["/lab/a2/pose"][-1]
    assert pose.header.frame_id == "map"
    a2 = next(a for a in st["agents"] if a["id"] == "a2")
    assert abs(pose.pose.position.x - a2["p"][0]) < 2.0  # the run moves on meanwhile
    assert got["/covcon/metrics"][-1]["step"] >= 1
    g = got["/covcon/density"][0]
    assert g.column_count > 0 and len(g.data) % (4 * g.column_count) == 0
    assert np.isfinite(np.frombuffer(g.data, "<f4")).any()


def test_an_export_at_the_same_time_gets_none_of_the_live_messages(live, tmp_path):
    c, fox, rid = live
    wait_for(lambda: fox.sent >= 3)
    from mcap.reader import make_reader

    path = tmp_path / "x.mcap"
    summary = export_mcap(c.app.state.covcon.store, rid, path, frames=[])
    assert "/covcon/scene" not in summary.messages
    with open(path, "rb") as f:
        topics = {ch.topic for ch in make_reader(f).get_summary().channels.values()}
    assert "/covcon/scene" not in topics and "/covcon/density" not in topics


class _NoRuns:
    live: dict[str, Any] = {}


def test_beyond_loopback_it_needs_the_token_or_refuses_to_start():
    with pytest.raises(ValueError, match="needs COVCON_TOKEN"):
        FoxgloveLive(_NoRuns(), host="0.0.0.0", port=0)
    with pytest.raises(ValueError, match="--foxglove on --host 0.0.0.0"):
        Settings(host="0.0.0.0", foxglove_port=0).check()
    fox = FoxgloveLive(_NoRuns(), host="0.0.0.0", port=0, token=TOKEN).start()
    try:
        url = f"ws://127.0.0.1:{fox.port}"
        with pytest.raises(InvalidStatus, match="401"):
            asyncio.run(_receive(url, [], n=0))
        with pytest.raises(InvalidStatus, match="401"):
            asyncio.run(_receive(url + "?token=wrong-token-of-16-chars", [], n=0))
        assert asyncio.run(_receive(url + f"?token={TOKEN}", [], n=0))[0] == "foxglove.sdk.v1"
        headers = {"Authorization": f"Bearer {TOKEN}"}
        assert asyncio.run(_receive(url, [], n=0, additional_headers=headers))[0]
    finally:
        fox.close()


class _Runs:
    def __init__(self, runs: dict[str, Any]) -> None:
        self.live = runs


def test_each_look_sends_the_newest_state_once_and_an_ended_run_leaves_the_scene(live):
    c, _, rid = live
    run = c.app.state.covcon.runs.live[rid]
    runs = _Runs({rid: run})
    fox = FoxgloveLive(runs, port=0, repeat_s=3600).start(thread=False)
    try:
        fox.sync()
        assert fox.sent == 1 and fox._seen[rid].ids
        fox.sync()  # nothing new published: nothing sent
        assert fox.sent == 1
        v = run.version
        wait_for(lambda: run.version >= v + 3)  # several states published meanwhile
        fox.sync()
        assert fox.sent == 2  # one look, one update: the newest
        runs.live = {}
        fox.sync()
        assert rid not in fox._seen
    finally:
        fox.close()


def test_the_commands_sent_are_served_live_each_once(live):
    """What the bridge sent an external agent (``LiveRun.sent_cmds``) goes out on
    ``/<fleet>/<id>/cmd`` as the wire model's JSON, each command once, in order."""
    import threading
    import time

    c, fox, rid = live
    run = c.app.state.covcon.runs.live[rid]
    stop = threading.Event()

    def bridge() -> None:  # (as the bridge's cmd loop sets it, 20 Hz)
        seq = 0
        while not stop.is_set():
            run.sent_cmds = {"a2": {"seq": seq, "t": time.time(), "step": seq, "run_t": 0.0,
                                    "epoch": 0, "mode": "hold", "target": [1.0, 2.0, 0.0],
                                    "u": [0.0, 0.0], "u_kind": "velocity", "v_max": 1.0}}
            seq += 1
            stop.wait(0.05)

    th = threading.Thread(target=bridge, daemon=True)
    th.start()
    wait_for(lambda: fox._seen.get(rid) is not None and "a2" in fox._seen[rid].cmd_seq)
    try:
        _, got = asyncio.run(_receive(f"ws://127.0.0.1:{fox.port}", ["/lab/a2/cmd"], n=5))
    finally:
        stop.set()
        th.join()
    seqs = [m["seq"] for m in got["/lab/a2/cmd"]]
    assert seqs == sorted(set(seqs)) and len(seqs) >= 5
    assert got["/lab/a2/cmd"][0]["mode"] == "hold"
