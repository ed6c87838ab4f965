"""The MCAP export (``server.export``, ``covcon export --mcap``, ``GET /export.mcap``): the
file read back with the ``mcap`` reader and ``mcap-ros2-support``'s decoder, the rosbag2
directory with rosbags' reader; the scene and grids drawn from frames of the real engine."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory as PbDecoders
from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

from covcon import sim
from covcon.server import _schemas as S
from covcon.server.cli import main as cli
from covcon.server.export import (
    POSE_STAMPED,
    ExportError,
    export_mcap,
    export_path,
    frame_transforms,
    map_poses,
    pose_stamped_batch,
    run_epoch,
)
from covcon.server.ros2 import _msgs
from covcon.server.ros2._frames import MapFrame

from .conftest import settings


@dataclass(frozen=True)
class Frame:
    """A ``ReplayFrame``-shaped frame made from a live run's published state."""

    step: int
    t: float
    state: S.StateOut
    cells: list[np.ndarray]
    density: tuple[np.ndarray, tuple[float, float, float, float]] | None
    maps: Any = None
    events: list[Any] = field(default_factory=list)
    kept_every: int = 1


def _density(client, rid) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    d = client.get(f"/api/runs/{rid}/density?pixels=20").json()
    return np.array(d["values"], dtype=float), tuple(d["extent"])


def _frame(client, rid) -> Frame:
    run = client.app.state.covcon.runs.live[rid]
    st = run.state_out
    polys = iter(run.obs.cells.polygons)  # the active agents' (health 0 leaves the partition)
    cells = [np.asarray(next(polys), dtype=float) if a.active else np.zeros((0, 2))
             for a in run.obs_params.agents]
    return Frame(step=st.step, t=st.t, state=st, cells=cells, density=_density(client, rid))


@pytest.fixture
def recorded(tmp_path, small):
    """A small run stepped 40 + 20 steps with an edit between, and two frames."""
    from fastapi.testclient import TestClient

    from covcon.server.api import create_app

    small["frame"] = {"x": 5.0, "y": -2.0, "z": 0.5, "yaw": 0.7, "frame_id": "lab"}
    with TestClient(create_app(settings(tmp_path))) as c:
        rid = c.post("/api/runs", json={"scenario": small, "fleet": "team"}).json()["id"]
        assert c.post(f"/api/runs/{rid}/step", json={"steps": 40}).status_code == 200
        c.get(f"/api/runs/{rid}/state")
        _wait_steps(c, rid, 40)
        frames = [_frame(c, rid)]
        c.patch(f"/api/runs/{rid}/agents/a1", json={"health": 0.0})
        c.put(f"/api/runs/{rid}/density", json={"peaks": [{"mean": [5, 5], "sigma": 2}]})
        assert c.post(f"/api/runs/{rid}/step", json={"steps": 20}).status_code == 200
        _wait_steps(c, rid, 60)
        frames.append(_frame(c, rid))
        yield c, rid, frames


def _wait_steps(c, rid, n):
    from .conftest import wait_for

    wait_for(lambda: c.get(f"/api/runs/{rid}/state").json()["step"] >= n)


def _read(path: Path, encoding: str = "cdr") -> tuple[Any, list[tuple[Any, Any, Any, Any]]]:
    """The file's summary and its decoded messages of ``encoding`` (cdr: by
    mcap-ros2-support, protobuf: by mcap-protobuf-support, each from the file's schema)."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[Ros2Decoders(), PbDecoders()])
        summary = reader.get_summary()
        msgs = list(reader.iter_decoded_messages(
            topics=[c.topic for c in summary.channels.values()
                    if c.message_encoding == encoding]))
    return summary, msgs


def _pb(msg: Any) -> Any:
    """A foxglove message decoded from its own schema (as a reader of the file would)."""
    fs = msg.get_schema()
    schema = Schema(id=1, name=fs.name, encoding=fs.encoding, data=fs.data)
    decode = PbDecoders().decoder_for("protobuf", schema)
    assert decode is not None
    return decode(msg.encode())


def test_poses_decode_to_the_stored_trajectory_in_the_map_frame(recorded, tmp_path):
    c, rid, _ = recorded
    store = c.app.state.covcon.store
    path, summary = export_path(store, rid, tmp_path / "run.mcap", frames=[])
    info, msgs = _read(path)
    topics = {ch.topic: info.schemas[ch.schema_id] for ch in info.channels.values()}
    ids = ["a0", "a1", "a2", "a3"]
    for a in ids:
        sch = topics[f"/team/{a}/pose"]
        assert sch.name == POSE_STAMPED and sch.encoding == "ros2msg"
    assert {t: s.name for t, s in topics.items() if not t.endswith("/pose")} == {
        "/covcon/tf": "foxglove.FrameTransforms", "/covcon/log": "foxglove.Log",
        "/covcon/metrics": "covcon.Metrics"}  # no frames: no scene, no grids
    rows = store.trajectory(rid, 0)
    assert len(msgs) == len(rows) == summary.messages["/team/a0/pose"] * 4
    run = run_epoch(store, rid)
    mf = MapFrame.from_spec(sim.FrameSpec(x=5, y=-2, z=0.5, yaw=0.7, frame_id="lab"))
    by = {(r["agent"], run.stamp(r["t"])): r for r in rows}
    for _, channel, message, decoded in msgs:
        agent = channel.topic.split("/")[2]
        r = by[(agent, message.log_time)]
        X, Y, Z, YAW = mf.to_map(r["x"], r["y"], r["z"], r["yaw"])
        p, q = decoded.pose.position, decoded.pose.orientation
        assert decoded.header.frame_id == "lab"
        assert (decoded.header.stamp.sec * 10**9 + decoded.header.stamp.nanosec
                == message.log_time)
        assert (p.x, p.y, p.z) == pytest.approx((X, Y, Z), abs=1e-9)
        assert 2 * math.atan2(q.z, q.w) == pytest.approx(YAW, abs=1e-9) or abs(
            abs(2 * math.atan2(q.z, q.w) - YAW) - 2 * math.pi) < 1e-9
    # the metrics, one per step, and the events as logs
    with open(path, "rb") as f:
        reader = make_reader(f)
        metrics = [json.loads(m.data) for _, _, m in reader.iter_messages(
            topics=["/covcon/metrics"])]
    assert [m["step"] for m in metrics] == [m["step"] for m in store.metrics(rid, 0)]
    assert summary.messages["/covcon/log"] == len(store.events(rid))


def test_the_stamps_are_the_runs_wall_start_plus_run_time(recorded, tmp_path):
    c, rid, _ = recorded
    store = c.app.state.covcon.store
    run = run_epoch(store, rid)
    step_ev = next(e for e in store.events(rid) if e["kind"] == "step")
    assert run.wall0_ns == round((step_ev["wall"] - step_ev["t"]) * 1e9)
    _, summary = export_path(store, rid, tmp_path / "run.mcap", frames=[])
    assert summary.start_ns == run.stamp(0.0)
    assert summary.end_ns == run.stamp(store.metrics(rid, 0)[-1]["t"])


def test_the_scene_has_one_entity_per_agent_and_cell_and_replaces_each_frame(recorded,
                                                                            tmp_path):
    c, rid, frames = recorded
    store = c.app.state.covcon.store
    path, summary = export_path(store, rid, tmp_path / "run.mcap", frames=frames)
    assert summary.messages["/covcon/scene"] == 2
    assert summary.messages["/covcon/density"] == 2  # the density changed between them
    _, msgs = _read(path, "protobuf")
    scenes = [(m, d) for _, ch, m, d in msgs if ch.topic == "/covcon/scene"]
    assert len(scenes) == 2
    for (m, upd), fr in zip(scenes, frames, strict=True):
        assert [d.type for d in upd.deletions] == [1]  # All: a full replacement
        ids = [e.id for e in upd.entities]
        assert len(ids) == len(set(ids))
        agents = [a.id for a in fr.state.agents]
        assert sorted(i for i in ids if i.startswith("agent/")) == sorted(
            f"agent/{a}" for a in agents)
        cells = {i: e for i, e in zip(ids, upd.entities, strict=True)
                 if i.startswith("cell/")}
        assert len(cells) == sum(len(p) >= 3 for p in fr.cells)
        assert len([i for i in ids if i.startswith("centroid/")]) == len(agents)
        assert len([i for i in ids if i.startswith("peak/")]) == len(fr.state.peaks)
        for a, poly in zip(agents, fr.cells, strict=True):  # the outline is the cell's
            if len(poly) >= 3:
                pts = np.array([[p.x, p.y] for p in cells[f"cell/{a}"].lines[0].points])
                assert pts == pytest.approx(poly)
                prim = cells[f"cell/{a}"].triangles[0]
                tri = np.array([[p.x, p.y] for p in prim.points])[list(prim.indices)]
                u, v = tri[1::3] - tri[0::3], tri[2::3] - tri[0::3]
                area = 0.5 * np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]).sum()
                x, y = poly[:, 0], poly[:, 1]
                assert area == pytest.approx(  # the fill: within 0.1 % of the cell's size
                    0.5 * abs(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1))), rel=4e-3)
        agent = next(e for e in upd.entities if e.id == f"agent/{agents[2]}")
        p = fr.state.agents[2].p
        assert (agent.spheres[0].pose.position.x, agent.spheres[0].pose.position.y) == (
            pytest.approx(p))
        assert m.log_time == run_epoch(store, rid).stamp(fr.t)
    grids = [d for _, ch, _, d in msgs if ch.topic == "/covcon/density"]
    for g, fr in zip(grids, frames, strict=True):
        values, extent = fr.density
        ny, nx = values.shape
        assert (g.column_count, g.row_stride, g.cell_stride) == (nx, 4 * nx, 4)
        got = np.frombuffer(g.data, dtype="<f4").reshape(ny, nx)
        assert np.array_equal(np.isnan(got), np.isnan(values))
        assert got[~np.isnan(got)] == pytest.approx(values[~np.isnan(values)], rel=1e-6)
        assert (g.pose.position.x, g.pose.position.y) == (extent[0], extent[1])
        assert g.cell_size.x == pytest.approx((extent[2] - extent[0]) / nx)


def test_pose_batches_are_the_cdr_of_the_msgs_encoder():
    stamps = np.array([0, 1_500_000_000, 1798094584231905280])
    xyz = np.array([[1.0, -2.0, 3.5], [0, 0, 0], [1e3, 2e-3, -7]])
    quat = np.array([[0, 0, 0.6, 0.8], [0, 0, 0, 1], [0, 0, 1, 0]], dtype=float)
    for fid in ("map", "a", "world_frame_1"):
        data, size = pose_stamped_batch(stamps, xyz, quat, fid)
        for k in range(3):
            ref = _msgs.encode(POSE_STAMPED, {
                "header": {"stamp": {"sec": int(stamps[k] // 10**9),
                                     "nanosec": int(stamps[k] % 10**9)}, "frame_id": fid},
                "pose": {"position": dict(zip("xyz", xyz[k], strict=True)),
                         "orientation": dict(zip("xyzw", quat[k], strict=True))}})
            assert data[k * size:(k + 1) * size] == ref


@pytest.mark.parametrize("convention", ["enu", "ned"])
def test_map_poses_and_the_transform_agree_with_the_map_frame(convention):
    spec = sim.FrameSpec(x=3, y=-1, z=2, yaw=0.4, convention=convention, frame_id="map")
    mf = MapFrame.from_spec(spec)
    rows = np.array([[1.0, 2.0, 0.5, 0.3], [-4, 0.5, 1, -2.5]])
    xyz, quat = map_poses(rows, spec)
    msg = _pb(frame_transforms(spec, 0)).transforms[0]
    t, r = msg.translation, msg.rotation
    for row, p, q in zip(rows, xyz, quat, strict=True):
        X, Y, Z, YAW = mf.to_map(*row)
        assert p == pytest.approx([X, Y, Z])
        assert math.remainder(2 * math.atan2(q[2], q[3]) - YAW, 2 * math.pi) == (
            pytest.approx(0, abs=1e-12))
        # the field point through the transform: R v + t
        v = np.array([row[0], row[1], row[2]])
        qv = np.array([r.x, r.y, r.z])
        tt = 2 * np.cross(qv, v)
        w = v + r.w * tt + np.cross(qv, tt) + [t.x, t.y, t.z]
        assert w == pytest.approx([X, Y, Z])


def test_unknown_runs_and_epochs_are_export_errors(recorded, tmp_path):
    c, rid, _ = recorded
    store = c.app.state.covcon.store
    with pytest.raises(ExportError, match="unknown run"):
        run_epoch(store, "nope")
    with pytest.raises(ExportError, match="no epoch 3"):
        export_mcap(store, rid, tmp_path / "x.mcap", epoch=3)
    assert not (tmp_path / "x.mcap").exists()


def test_a_directory_is_a_rosbag2_bag_that_rosbags_reads(recorded, tmp_path):
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader

    c, rid, frames = recorded
    store = c.app.state.covcon.store
    bag = tmp_path / "flight"
    full, _ = export_path(store, rid, f"{bag}/", frames=frames)
    assert full == bag / f"{rid}-e0.mcap" and (bag / "metadata.yaml").is_file()
    rows = store.trajectory(rid, 0)
    with Reader(bag) as reader:
        assert reader.message_count == len(rows)
        assert {x.topic: x.msgtype for x in reader.connections} == {
            f"/team/a{i}/pose": POSE_STAMPED for i in range(4)}
    with AnyReader([bag]) as reader:
        got = [(conn.topic, ts, reader.deserialize(raw, conn.msgtype))
               for conn, ts, raw in reader.messages()]
    run = run_epoch(store, rid)
    by = {(f"/team/{r['agent']}/pose", run.stamp(r["t"])): r for r in rows}
    mf = MapFrame.from_spec(sim.FrameSpec(x=5, y=-2, z=0.5, yaw=0.7, frame_id="lab"))
    assert len(got) == len(by)
    for topic, ts, msg in got:
        r = by[(topic, ts)]
        X, Y, Z, _ = mf.to_map(r["x"], r["y"], r["z"], r["yaw"])
        assert (msg.pose.position.x, msg.pose.position.y, msg.pose.position.z) == (
            pytest.approx((X, Y, Z), abs=1e-9))
        assert msg.header.frame_id == "lab"
    # the Foxglove file beside it has the scene
    info, _ = _read(full)
    assert "/covcon/scene" in {ch.topic for ch in info.channels.values()}


def test_covcon_export_writes_the_file_and_says_what_is_wrong_in_one_line(
        recorded, tmp_path, capsys):
    c, rid, _ = recorded
    db = str(c.app.state.covcon.store.path)
    out = tmp_path / "cli.mcap"
    assert cli(["export", rid, "--mcap", str(out), "--db", db, "--no-scene"]) == 0
    assert out.stat().st_size > 0 and f"{out}:" in capsys.readouterr().out
    info, msgs = _read(out)
    assert len(msgs) == len(c.app.state.covcon.store.trajectory(rid, 0))
    for argv, what in (
            (["export", "nope", "--mcap", str(out), "--db", db], "unknown run 'nope'"),
            (["export", rid, "--mcap", str(out), "--epoch", "5", "--db", db], "no epoch 5"),
            (["export", rid, "--mcap", "/nonexistent/dir/x.mcap", "--db", db],
             "/nonexistent/dir is not a directory"),
            (["export", rid, "--mcap", str(out), "--db", str(tmp_path / "none.sqlite")],
             "no database at")):
        assert cli(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith("covcon: error: ") and what in err and err.count("\n") == 1
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o500)
    try:
        if not __import__("os").access(ro, __import__("os").W_OK):  # root writes anyway
            assert cli(["export", rid, "--mcap", str(ro / "x.mcap"), "--db", db]) == 2
            assert "cannot write in" in capsys.readouterr().err
    finally:
        ro.chmod(0o700)
    for hz in ("0", "5e-324", "1000"):  # (5e-324: a period no float holds; fuzzed)
        with pytest.raises(SystemExit):
            cli(["export", rid, "--mcap", str(out), "--scene-hz", hz, "--db", db])


def test_rest_streams_the_export_in_chunks(recorded, tmp_path):
    c, rid, _ = recorded
    store = c.app.state.covcon.store
    with c.stream("GET", f"/api/runs/{rid}/export.mcap?scene_hz=5") as r:
        assert r.status_code == 200
        assert r.headers["content-type"] == "application/octet-stream"
        assert f'filename="{rid}-e0.mcap"' in r.headers["content-disposition"]
        assert "content-length" not in r.headers  # streamed
        data = b"".join(r.iter_bytes())
    path = tmp_path / "rest.mcap"
    path.write_bytes(data)
    info, msgs = _read(path)
    assert len(msgs) == len(store.trajectory(rid, 0))
    assert c.get("/api/runs/nope/export.mcap").status_code == 404
    r = c.get(f"/api/runs/{rid}/export.mcap?epoch=4")
    assert r.status_code == 404 and "no epoch 4" in r.json()["detail"]
    for hz in ("0", "5e-324", "1000"):  # (5e-324 broke the stream after its headers)
        r = c.get(f"/api/runs/{rid}/export.mcap?scene_hz={hz}")
        assert r.status_code == 422 and "scene_hz" in r.text, (hz, r.text)
    bare = tmp_path / "bare.mcap"
    bare.write_bytes(c.get(f"/api/runs/{rid}/export.mcap?scene=false").content)
    info, _ = _read(bare)
    assert "/covcon/scene" not in {ch.topic for ch in info.channels.values()}
    info, _ = _read(path)
    assert "/covcon/scene" in {ch.topic for ch in info.channels.values()}


def test_a_stream_never_holds_more_than_its_queue():
    from covcon.server.export import McapStream

    s = McapStream(chunk=1024, depth=2)
    for _ in range(2):
        s.write(b"x" * 1024)
    assert s.q.qsize() == 2 and s.tell() == 2048
    s.stop()  # the reader went away: the writer no longer waits
    s.write(b"y" * 4096)
    assert s.q.qsize() == 2
    assert s.seek(0, 1) == 2048 + 4096
    with pytest.raises(OSError):
        s.seek(0)


def test_the_replay_cores_frames_make_the_scene(recorded, tmp_path):
    c, rid, frames = recorded
    store = c.app.state.covcon.store
    path, summary = export_path(store, rid, tmp_path / "replay.mcap", scene_hz=4)
    every = summary.scene_every
    assert every == 5  # dt 0.05 s, 4 Hz
    last = store.metrics(rid, 0)[-1]["step"]
    assert summary.messages["/covcon/scene"] == last // every + 1
    assert summary.messages["/covcon/density"] == 2  # the PUT /density between
    _, msgs = _read(path, "protobuf")
    scenes = [d for _, ch, _, d in msgs if ch.topic == "/covcon/scene"]
    at40 = {e.id: e for e in scenes[40 // every].entities}
    from covcon.server.replay import Replay

    fr = Replay(store, rid).frame(40)  # the edits made at step 40 are in its frame
    assert "cell/a1" not in at40  # health 0 (edited at step 40): out of the partition
    for a, ring in zip(fr.state.agents, fr.cells, strict=True):
        e = at40[f"agent/{a.id}"]
        assert (e.spheres[0].pose.position.x, e.spheres[0].pose.position.y) == (
            pytest.approx(a.p))
        if len(ring) >= 3:  # the exact boundary the replay traced, as it is
            outline = np.array([[p.x, p.y] for p in at40[f"cell/{a.id}"].lines[0].points])
            assert outline == pytest.approx(ring)
    # the positions at 40 are the live run's own at 40 (its frame was taken then)
    for a, live in zip(fr.state.agents, frames[0].state.agents, strict=True):
        assert a.p == pytest.approx(live.p, abs=1e-9)
