"""The live Foxglove channel (``covcon serve --foxglove [PORT]``): the export's channels for
every live run, through the Foxglove SDK's WebSocket server.

A thread of its own looks at the live runs' published states up to ``rate`` times a second
and sends what changed (latest value wins: a state published between two looks is never
sent, and a run never waits for this). The messages go to a ``foxglove.Context`` of this
server's own, so an MCAP export running at the same time never receives them.

Per run: the agents' poses on ``/<fleet>/<id>/pose`` (stamped with the wall clock when
sent), the scene (entity ids prefixed ``<fleet>/``; each update replaces that run's
entities: the ids it no longer draws are deleted by id, so several runs share the topic),
the density and maps grids when they change, the events as logs, the metrics. The
transform and the grids are sent again every ``repeat_s`` for clients that join late.

On loopback the SDK's server listens on the port itself; beyond loopback it listens on
loopback only, behind :class:`~._proxy.TokenProxy`, which needs the REST token.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import foxglove
import numpy as np

from covcon import sim

from .. import _schemas as S
from .._grids import sample_density
from .._settings import is_loopback
from ._channels import Channels, cmd_topic, pose_topic
from ._ros2 import pose_stamped_batch
from ._scene import frame_transforms, grid, log_message, scene_update
from ._writer import map_poses

__all__ = ["DEFAULT_PORT", "FoxgloveLive", "live_cells"]

log = logging.getLogger("covcon.foxglove")

DEFAULT_PORT = 8765  #: Foxglove's own default
DENSITY_PIXELS = 128  #: the density grid's longer side, pixels (as the console draws it)


def live_cells(cells: sim.Cells | None, params: sim.Params) -> list[np.ndarray]:
    """Each agent's cell outline ``(K, 2)`` in the agents' order (empty: none, or an agent
    out of the partition): the exact polygons, or for raster cells each owner's largest
    ring of the exact boundaries."""
    n = len(params.agents)
    empty = [np.zeros((0, 2)) for _ in range(n)]
    if cells is None:
        return empty
    active = [i for i, a in enumerate(params.agents) if a.active]
    if cells.polygons is not None:
        for i, poly in zip(active, cells.polygons, strict=False):
            empty[i] = np.asarray(poly, dtype=float)
        return empty
    if cells.field is None:
        return empty
    b = cells.boundaries(128)
    best: dict[int, float] = {}
    for ring, owner in zip(b.rings, b.owner.tolist(), strict=True):
        if owner < 0 or owner >= len(active):
            continue
        x, y = ring[:, 0], ring[:, 1]
        area = 0.5 * (np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1)))
        if area < 0 and owner in best:  # a hole
            continue
        if abs(area) > best.get(owner, -1.0):
            best[owner] = abs(area)
            empty[active[owner]] = np.asarray(ring, dtype=float)
    return empty


@dataclass(frozen=True)
class _Frame:
    t: float
    state: S.StateOut
    cells: list[np.ndarray]


@dataclass
class _Seen:
    """What was last sent of one run."""

    version: int = -1
    ids: set[str] = field(default_factory=set)
    density_version: int | None = None
    maps_version: int | None = None
    density: Any = None
    maps: Any = None
    frame: Any = None
    since_seq: int | None = None
    repeated: float = 0.0
    cmd_seq: dict[str, tuple[int, int]] = field(default_factory=dict)  # per agent (epoch, seq)


class FoxgloveLive:
    """The live Foxglove WebSocket channel of a server's runs (``start`` / ``close``).

    ``port`` 0: any free one (``port`` holds the real one once started). Beyond loopback
    ``token`` (and ``read_token``) is what a client must present (:class:`TokenProxy`);
    without one it refuses to start (ValueError)."""

    def __init__(self, runs: Any, host: str = "127.0.0.1", port: int = DEFAULT_PORT,
                 token: str | None = None, read_token: str | None = None,
                 rate: float = 10.0, repeat_s: float = 2.0) -> None:
        if not is_loopback(host) and not token:
            raise ValueError(f"--foxglove beyond loopback (--host {host}) needs COVCON_TOKEN: "
                             f"a Foxglove client must present it (bearer header, "
                             f"bearer.<base64url> subprotocol or ?token=)")
        self.runs = runs
        self.host, self.requested_port = host, port
        self.tokens = [t for t in (token, read_token) if t]
        self.rate, self.repeat_s = rate, repeat_s
        self.ctx = foxglove.Context()
        self.ch = Channels(self.ctx)
        self.server: Any = None
        self.proxy: Any = None
        self.port: int | None = None
        self.sent = 0  # scene updates sent
        self._seen: dict[str, _Seen] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def start(self, thread: bool = True) -> FoxgloveLive:
        """Start the WebSocket server (and the proxy beyond loopback) and the feed thread
        (``thread`` False: call :meth:`sync` yourself)."""
        loop = is_loopback(self.host)
        self.server = foxglove.start_server(
            name="CovCon", host=self.host if loop else "127.0.0.1",
            port=self.requested_port if loop else 0, context=self.ctx)
        if loop:
            self.port = self.server.port
        else:
            from ._proxy import TokenProxy

            try:
                self.proxy = TokenProxy(self.host, self.requested_port, self.server.port,
                                        self.tokens).start()
            except BaseException:
                self.server.stop()
                raise
            self.port = self.proxy.port
        if thread:
            self._thread = threading.Thread(target=self._loop, name="covcon-foxglove",
                                            daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        if self.proxy is not None:
            self.proxy.close()
        self.ch.close()
        if self.server is not None:
            self.server.stop()

    def _loop(self) -> None:
        period = 1.0 / self.rate
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                self.sync()
            except Exception:  # a run closing under us: log it, look again next time
                log.exception("foxglove live feed")
            self._stop.wait(max(0.0, period - (time.monotonic() - t0)))

    # --- one look at the runs ---------------------------------------------------------
    def sync(self) -> None:
        """Send what changed in every live run since the last look."""
        live = dict(self.runs.live)
        for rid in [r for r in self._seen if r not in live]:  # ended runs: off the scene
            self._forget(rid)
        now = time.monotonic()
        for rid, run in live.items():
            seen = self._seen.setdefault(rid, _Seen())
            self._cmds(run, seen, str(run.record.get("fleet") or rid))
            version = run.version
            repeat = now - seen.repeated >= self.repeat_s
            if version == seen.version and not repeat:
                continue
            ns = time.time_ns()
            st: S.StateOut = run.state_out
            fleet = str(run.record.get("fleet") or rid)
            self._events(run, seen, ns, fleet)
            if repeat:
                seen.repeated, seen.frame, seen.density, seen.maps = now, None, None, None
            if version == seen.version and not repeat:
                continue
            seen.version = version
            self._state(run, st, seen, ns, fleet)

    def _forget(self, rid: str) -> None:
        seen = self._seen.pop(rid)
        if seen.ids and self.ch.scene is not None:
            from foxglove import messages as M

            ns = time.time_ns()
            ts = M.Timestamp(ns // 10**9, ns % 10**9)
            self.ch.scene.log(M.SceneUpdate(deletions=[
                M.SceneEntityDeletion(timestamp=ts, type=M.SceneEntityDeletionType.MatchingId,
                                      id=i) for i in sorted(seen.ids)]).encode(), log_time=ns)

    def _cmds(self, run: Any, seen: _Seen, fleet: str) -> None:
        """The commands the bridge sent since the last look, each once (a hold while the
        run is paused too), stamped when sent."""
        for aid, cmd in getattr(run, "sent_cmds", {}).items():
            if seen.cmd_seq.get(aid) == (cmd["epoch"], cmd["seq"]):
                continue
            seen.cmd_seq[aid] = (cmd["epoch"], cmd["seq"])
            ns = round(float(cmd["t"]) * 1e9)
            self.ch.cmd(cmd_topic(fleet, aid)).log(
                json.dumps(cmd, separators=(",", ":")).encode(), log_time=ns)

    def _events(self, run: Any, seen: _Seen, ns: int, fleet: str) -> None:
        if seen.since_seq is None:  # a run first seen: its history is not news
            rows = run.store.events_page(run.id, None, limit=None).rows
            seen.since_seq = rows[-1]["seq"] if rows else 0
            return
        page = run.store.events_page(run.id, seen.since_seq, limit=1000)
        for ev in page.rows:
            assert self.ch.log is not None
            self.ch.log.log(log_message(ev, ns, fleet), log_time=ns)
            seen.since_seq = ev["seq"]

    def _state(self, run: Any, st: S.StateOut, seen: _Seen, ns: int, fleet: str) -> None:
        spec = st.frame or run.frame
        assert self.ch.tf is not None and self.ch.scene is not None
        if spec != seen.frame:
            seen.frame = spec
            self.ch.tf.log(frame_transforms(spec, ns), log_time=ns)
        # poses: in the map frame, as the vehicles' ROS 2 links see them
        if st.agents:
            rows = np.array([[a.p[0], a.p[1], a.z, a.yaw] for a in st.agents])
            xyz, quat = map_poses(rows, spec)
            stamps = np.full(len(rows), ns, dtype=np.int64)
            data, size = pose_stamped_batch(stamps, xyz, quat, spec.frame_id)
            for k, a in enumerate(st.agents):
                self.ch.pose(pose_topic(fleet, a.id)).log(data[k * size:(k + 1) * size],
                                                          log_time=ns)
        metrics = self.ch.metrics_channel(["step", "t", *st.metrics])
        assert metrics is not None
        metrics.log(json.dumps({"step": st.step, "t": st.t, **st.metrics},
                               separators=(",", ":")).encode(), log_time=ns)
        frame = _Frame(t=st.t, state=st, cells=live_cells(run.obs.cells, run.obs_params))
        update, seen.ids = scene_update(frame, ns, prefix=f"{fleet}/", previous=seen.ids)
        self.ch.scene.log(update.encode(), log_time=ns)
        self.sent += 1
        self._grids(run, st, seen, ns)

    def _grids(self, run: Any, st: S.StateOut, seen: _Seen, ns: int) -> None:
        assert self.ch.density is not None and self.ch.maps is not None
        if st.density_version != seen.density_version or seen.density is None:
            version, dens = run.priority_density()
            values, extent = seen.density = sample_density(dens, run.params.field, DENSITY_PIXELS)
            seen.density_version = st.density_version
            self.ch.density.log(grid(values, extent, ns, name="phi"), log_time=ns)
        layer = run.map_layer()
        mv = st.search.version if st.search is not None else None
        if layer is not None and (mv != seen.maps_version or seen.maps is None):
            seen.maps, seen.maps_version = layer, mv
            self.ch.maps.log(grid(layer[0], layer[1], ns, name="p"), log_time=ns)
