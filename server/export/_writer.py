"""One run epoch as an MCAP file (the Foxglove SDK's writer, zstd chunks).

The messages are written in time order, step by stored step: the metrics and events up to
the step, the scene frames up to it (from the replay core, at ``scene_hz``), then the
agents' poses. The poses of a block of stored steps are encoded at once
(:func:`pose_stamped_batch`), so a 36,000-step run of ten agents exports in seconds.

Not exported: the commands the console sent to external agents (``covcon/<fleet>/agents/
<id>/cmd``, ROS 2 setpoints) are not stored; the centroid each agent was steered to is in
the scene (``centroid/<id>``).
"""

from __future__ import annotations

import importlib
import io
import json
import math
import threading
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import foxglove
import numpy as np
from foxglove import messages as M
from foxglove.mcap import MCAPWriteOptions

from ..store import Store
from ._channels import Channels, cmd_topic, pose_topic
from ._ros2 import pose_stamped_batch
from ._run import RunEpoch, run_epoch
from ._scene import frame_transforms, grid, log_message, scene_update

__all__ = ["DEFAULT_SCENE_HZ", "MAX_SCENE_HZ", "MIN_SCENE_HZ", "Summary",
           "export_mcap", "map_poses", "replay_frames"]

DEFAULT_SCENE_HZ = 2.0
MIN_SCENE_HZ = 0.001  #: scene frames per run second at least (one each 1000 s)
MAX_SCENE_HZ = 100.0  #: scene frames per run second at most
"""Scene frames per run second unless asked: a frame of the demo's ten MW cells takes about
4 ms to draw (their arcs have hundreds of vertices), so a 30-minute run's 3,600 frames
stay within the export's budget; the poses carry every stored step (up to 20 Hz)."""
_BLOCK = 2048  #: stored steps read and encoded at once


@dataclass
class Summary:
    """What an export wrote: messages per topic, the first and last stamp (ns) and the
    scene frames' decimation (``kept_every``: 0 when the file has no scene)."""

    messages: dict[str, int] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None
    scene_every: int = 0
    notes: list[str] = field(default_factory=list)

    def count(self, topic: str, n: int, first_ns: int, last_ns: int) -> None:
        if n <= 0:
            return
        self.messages[topic] = self.messages.get(topic, 0) + n
        self.start_ns = first_ns if self.start_ns is None else min(self.start_ns, first_ns)
        self.end_ns = last_ns if self.end_ns is None else max(self.end_ns, last_ns)


def map_poses(rows: np.ndarray, spec: Any) -> tuple[np.ndarray, np.ndarray]:
    """Field poses ``rows`` ``(M, >= 4)`` (x, y, z, yaw) in the map frame of ``spec``
    (``sim.FrameSpec``), in the map's own convention, as ``(M, 3)`` positions and ``(M, 4)``
    quaternions x, y, z, w (``MapFrame.to_map``, for whole arrays)."""
    from ..ros2._frames import MapFrame

    mf = MapFrame.from_spec(spec)
    c, s = math.cos(mf.heading), math.sin(mf.heading)
    x, y, z, yaw = (rows[:, i].astype(np.float64) for i in range(4))
    X, Y, Z, W = mf.ox + c * x - s * y, mf.oy + s * x + c * y, mf.oz + z, yaw + mf.heading
    if spec.convention == "ned":
        X, Y, Z, W = Y, X, -Z, 0.5 * np.pi - W
    W = np.remainder(W + np.pi, 2 * np.pi) - np.pi
    quat = np.column_stack([np.zeros_like(W), np.zeros_like(W), np.sin(0.5 * W),
                            np.cos(0.5 * W)])
    return np.column_stack([X, Y, Z]), quat


def replay_frames(store: Store, run: RunEpoch, every: int) -> Iterator[Any] | None:
    """The replay core's scene frames of the epoch, about every ``every`` steps (from the
    stored poses where they suffice: ``Replay.scene_frames``); None where this server has
    no replay core (``server.replay``), so the file has no scene."""
    try:  # imported by name: the replay core may be absent (an older server)
        replay = importlib.import_module("..replay", __package__)
    except ImportError:
        return None
    return iter(replay.Replay(store, run.run_id, epoch=run.epoch).scene_frames(
        every, stamp0_ns=run.wall0_ns))


def _writer(dest: str | Path | BinaryIO | io.RawIOBase, ctx: foxglove.Context, profile: str,
            stream: bool) -> Any:
    opts = MCAPWriteOptions(profile=profile, disable_seeking=stream,
                            compression_threads=0)
    return foxglove.open_mcap(dest, allow_overwrite=True, context=ctx, writer_options=opts)


class _Export:
    """The write loop of one export (see :func:`export_mcap`)."""

    def __init__(self, store: Store, run: RunEpoch, ch: Channels, summary: Summary,
                 frames: Iterator[Any] | None, cancel: threading.Event | None) -> None:
        self.store, self.run, self.ch, self.summary = store, run, ch, summary
        self.frames = frames
        self.cancel = cancel
        self.next_frame: Any = None
        self.events = list(run.events)
        self.ev_i = 0
        self.metrics: list[dict[str, Any]] = []
        self.metrics_since: int | None = None
        self.metrics_done = False
        self.tf_spec: Any = None
        #: the newest grid sent: (its version key, values)
        self.density_last: tuple[Any, np.ndarray] | None = None
        self.maps_last: tuple[Any, np.ndarray] | None = None
        self.kept_every: int | None = None
        self.cmd_rows: list[dict[str, Any]] = []  # a page of stored commands, newest first
        self.cmds_since: int | None = None
        self.cmds_done = False

    # --- streams that are not poses ---------------------------------------------------
    def _tf(self, spec: Any, ns: int) -> None:
        if self.ch.tf is None or spec == self.tf_spec:
            return
        self.tf_spec = spec
        self.ch.tf.log(frame_transforms(spec, ns), log_time=ns)
        self.summary.count(self.ch.tf.topic(), 1, ns, ns)

    def _events_until(self, t: float) -> None:
        while self.ev_i < len(self.events) and self.events[self.ev_i]["t"] <= t:
            ev = self.events[self.ev_i]
            self.ev_i += 1
            ns = self.run.stamp(float(ev["t"]))
            if ev["kind"] == "frame":
                self._tf(self.run.frame_at(float(ev["t"])), ns)
            if self.ch.log is not None:
                self.ch.log.log(log_message(ev, ns, self.run.fleet), log_time=ns)
                self.summary.count(self.ch.log.topic(), 1, ns, ns)

    def _metrics_until(self, step: int) -> None:
        if self.ch.ros2_only:
            return
        while True:
            if not self.metrics and not self.metrics_done:
                page = self.store.metrics_page(self.run.run_id, self.run.epoch,
                                               self.metrics_since, limit=8192)
                self.metrics = page.rows
                self.metrics_done = page.next is None
                if self.metrics:
                    self.metrics_since = self.metrics[-1]["step"]
                self.metrics.reverse()  # popped from the end
            if not self.metrics or self.metrics[-1]["step"] > step:
                return
            row = self.metrics.pop()
            chan = self.ch.metrics_channel(k for k in row)
            assert chan is not None
            ns = self.run.stamp(float(row["t"]))
            chan.log(json.dumps(row, separators=(",", ":")).encode(), log_time=ns)
            self.summary.count(chan.topic(), 1, ns, ns)

    def _frames_until(self, step: int) -> None:
        if self.frames is None or self.ch.scene is None:
            return
        while True:
            if self.next_frame is None:
                self.next_frame = next(self.frames, None)
                if self.next_frame is None:
                    self.frames = None
                    return
            fr = self.next_frame
            if fr.step > step:
                return
            self.next_frame = None
            self.write_frame(fr)

    def write_frame(self, fr: Any) -> None:
        """One scene frame: its transform (if the frame moved), scene and changed grids."""
        ns = self.run.stamp(float(fr.t))
        if fr.state.frame is not None:
            self._tf(fr.state.frame, ns)
        kept = getattr(fr, "kept_every", None)
        if kept is not None and kept != self.kept_every and self.ch.log is not None:
            self.kept_every = kept  # the rate the store kept this stretch at
            self.ch.log.log(M.Log(timestamp=M.Timestamp(ns // 10**9, ns % 10**9),
                                  level=M.LogLevel.Info, name=f"{self.run.fleet}/export",
                                  message=f"trajectory kept every {kept} steps from here"),
                            log_time=ns)
            self.summary.count(self.ch.log.topic(), 1, ns, ns)
        assert self.ch.scene is not None  # (a worker's frame comes encoded)
        data = getattr(fr, "scene", None) or scene_update(fr, ns)[0].encode()
        self.ch.scene.log(data, log_time=ns)
        self.summary.count(self.ch.scene.topic(), 1, ns, ns)
        st = fr.state  # a grid is read (sampled) only when its version moved
        dkey = ("d", st.density_version)
        mkey = ("m", st.search.version if st.search is not None else None)
        for key, get, chan, attr, name in (
                (dkey, lambda: fr.density, self.ch.density, "density_last", "phi"),
                (mkey, lambda: getattr(fr, "maps", None), self.ch.maps, "maps_last", "p")):
            last = getattr(self, attr)
            if chan is None or (last is not None and last[0] == key):
                continue
            layer = get()
            if layer is None:
                continue
            values, extent = layer
            if last is not None and last[1].shape == values.shape and np.array_equal(
                    last[1], values, equal_nan=True):
                setattr(self, attr, (key, last[1]))
                continue
            setattr(self, attr, (key, np.array(values, copy=True)))
            chan.log(grid(values, extent, ns, name=name), log_time=ns)
            self.summary.count(chan.topic(), 1, ns, ns)

    # --- poses --------------------------------------------------------------------------
    def _poses(self, block: list[tuple[int, float, list[str], np.ndarray]]) -> None:
        """The poses of a block of stored steps: one batch encoding per agent set."""
        run = self.run
        rows = np.concatenate([r for _, _, _, r in block])
        counts = [len(ids) for _, _, ids, _ in block]
        ts = np.repeat([t for _, t, _, _ in block], counts)
        stamps = run.wall0_ns + np.round(ts * 1e9).astype(np.int64)
        topics = [pose_topic(run.fleet, a) for _, _, ids, _ in block for a in ids]
        specs = [run.frame_at(t) for _, t, _, _ in block]
        xyz = np.empty((len(rows), 3))
        quat = np.empty((len(rows), 4))
        starts = np.concatenate([[0], np.cumsum(counts)])
        g = 0  # runs of steps under the same frame (it rarely moves) converted at once
        for b in range(1, len(block) + 1):
            if b == len(block) or specs[b] != specs[g]:
                i, j = int(starts[g]), int(starts[b])
                if j > i:
                    xyz[i:j], quat[i:j] = map_poses(rows[i:j], specs[g])
                g = b
        frame_ids = {spec.frame_id for spec in specs}
        if len(frame_ids) == 1:
            data, size = pose_stamped_batch(stamps, xyz, quat, specs[0].frame_id)
            msgs = [data[k * size:(k + 1) * size] for k in range(len(rows))]
        else:
            per_row = np.repeat([s.frame_id for s in specs], counts)
            msgs = [pose_stamped_batch(stamps[k:k + 1], xyz[k:k + 1], quat[k:k + 1],
                                       str(per_row[k]))[0] for k in range(len(rows))]
        k = 0
        for (step, t, _, _), n in zip(block, counts, strict=True):
            self._metrics_until(step)
            self._events_until(t)
            self._frames_until(step)
            self._cmds_until(step)
            for m in range(k, k + n):
                ns = int(stamps[m])
                self.ch.pose(topics[m]).log(msgs[m], log_time=ns)
                self.summary.count(topics[m], 1, ns, ns)
            k += n

    def run_all(self) -> None:
        run = self.run
        self._tf(run.frame_at(0.0), run.stamp(0.0))
        since: int | None = None
        while True:
            if self.cancel is not None and self.cancel.is_set():
                raise _Cancelled
            block = self.store.trajectory_steps(run.run_id, run.epoch, since, _BLOCK)
            if not block:
                break
            self._poses(block)
            since = block[-1][0]
        self._metrics_until(2**62)
        self._events_until(math.inf)
        self._frames_until(2**62)
        self._cmds_until(2**62)

    def _cmds_until(self, step: int) -> None:
        """The commands sent to external agents at steps <= ``step`` (JSON, per agent)."""
        if self.ch.ros2_only:
            return
        while True:
            if not self.cmd_rows:
                if self.cmds_done:
                    return
                self.cmd_rows = self.store.commands(self.run.run_id, self.run.epoch,
                                                    self.cmds_since, _BLOCK)[::-1]
                if not self.cmd_rows:
                    self.cmds_done = True
                    return
                self.cmds_since = self.cmd_rows[0]["step"]
            if self.cmd_rows[-1]["step"] > step:
                return
            row = self.cmd_rows.pop()
            ns = self.run.stamp(float(row["t"]))
            for aid, cmd in sorted(row["agents"].items()):
                topic = cmd_topic(self.run.fleet, aid)
                self.ch.cmd(topic).log(json.dumps(cmd, separators=(",", ":")).encode(),
                                       log_time=ns)
                self.summary.count(topic, 1, ns, ns)


class _Cancelled(Exception):
    """The reader of a streamed export went away."""


def export_mcap(store: Store, run_id: str, dest: str | Path | BinaryIO | io.RawIOBase, *,
                epoch: int | None = None, scene_hz: float = DEFAULT_SCENE_HZ,
                frames: Iterable[Any] | None = None, ros2_only: bool = False,
                cancel: threading.Event | None = None,
                on_run: Callable[[RunEpoch], None] | None = None) -> Summary:
    """Write ``run_id``'s ``epoch`` (default: its current one) to ``dest`` (a path, or a
    file-like object: written without seeking back) as MCAP; returns what was written.

    ``frames``: the scene frames (``ReplayFrame``-shaped) to draw; default the replay
    core's every ``round(1 / (dt scene_hz))`` steps, none when there is no replay core.
    ``ros2_only``: the ROS 2 topics alone, in the ``ros2`` profile (a rosbag2 bag's file).
    ``cancel`` set: stop at the next block (:class:`_Cancelled`). ``on_run``: called with
    the epoch's :class:`RunEpoch` before anything is written. :class:`ExportError` for an
    unknown run or epoch."""
    run = run_epoch(store, run_id, epoch)
    if on_run is not None:
        on_run(run)
    summary = Summary()
    it: Iterator[Any] | None = None
    if not ros2_only:
        if not (math.isfinite(scene_hz) and MIN_SCENE_HZ <= scene_hz <= MAX_SCENE_HZ):
            raise ValueError(f"scene_hz must be in [{MIN_SCENE_HZ:g}, {MAX_SCENE_HZ:g}], "
                             f"got {scene_hz}")
        every = max(1, round(1.0 / (run.dt * scene_hz)))
        it = iter(frames) if frames is not None else replay_frames(store, run, every)
        summary.scene_every = every if it is not None else 0
        if it is None:
            summary.notes.append("no scene: this server has no replay core")
    ctx = foxglove.Context()
    stream = not isinstance(dest, str | Path)
    writer = _writer(dest, ctx, "ros2" if ros2_only else "", stream)
    ch = Channels(ctx, ros2_only=ros2_only)
    try:
        if not ros2_only:
            writer.write_metadata("covcon", {
                "run_id": run.run_id, "epoch": str(run.epoch), "fleet": run.fleet,
                "scene_every_steps": str(summary.scene_every), "dt": f"{run.dt:g}",
                "notes": "; ".join(summary.notes),
                "scenario": json.dumps(run.scenario, separators=(",", ":"))})
        _Export(store, run, ch, summary, it, cancel).run_all()
    finally:
        ch.close()
        writer.close()
    return summary
