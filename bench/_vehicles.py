"""The vehicle side of ``bench.zenoh`` and ``bench.ros2``: this process plays a fleet of
external vehicles against a ``covcon serve`` over one Zenoh client session (50 Hz poses in,
every agent's commands and states out) and measures the server meanwhile. What differs
between the benchmarks (CovCon's JSON keys, ROS 2 topics in either dialect) is a
:class:`Fleet`: the run's scenario, how a vehicle puts its pose and how a command is read."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import httpx
import numpy as np
import zenoh

from bench._util import cpu_share
from covcon.server.vehicle import fetch_scenario

POSE_PERIOD = 0.02  #: s between one vehicle's poses (50 Hz)

#: puts one vehicle's pose: (its sample number k from 0, unix time now, x, y in the field)
PosePut = Callable[[int, float, float, float], None]


@dataclass
class Cmd:
    """What a command sample says: who sent it, its sequence number (None: it has none)
    and when it was sent (unix s; ``t_alt``: a second clock of it, e.g. rmw_zenoh's
    attachment timestamp beside the header stamp)."""

    publisher: str
    seq: int | None
    t: float
    t_alt: float | None = None


@dataclass
class Fleet:
    """One load: the run's fleet and scenario, where its commands come (a key expression
    matching every agent's), and the vehicle side of its link."""

    name: str
    scenario: dict[str, Any]
    cmd_key: str
    #: ``(session, agent ids, keep)`` -> one pose put per agent; ``keep`` collects what
    #: must be undeclared when the load ends (publishers, liveliness tokens)
    make_puts: Callable[[zenoh.Session, list[str], list[Any]], list[PosePut]]
    parse_cmd: Callable[[zenoh.Sample], Cmd]


@dataclass
class Measured:
    """One load's figures. In the measurement window: ``wall`` s, ``cpu`` server cores,
    ``own_cpu`` this process's cores, ``steps``, ``lat`` / ``lat_alt`` cmd latencies in ms,
    ``cmds``, ``states`` and ``poses`` counted here. Over the whole load (from the run's
    creation until its final holds are out): poses sent here and the server's
    accepted / rejected counters, cmds the server counted as sent and cmds received here,
    ``lost`` (gaps in the sequence numbers of each publisher)."""

    rid: str
    wall: float = 0.0
    cpu: float = 0.0
    own_cpu: float = 0.0
    steps: int = 0
    lat: list[float] = field(default_factory=list)
    lat_alt: list[float] = field(default_factory=list)
    cmds: int = 0
    states: int = 0
    poses: int = 0
    last_pose: float = 0.0
    held: list[str] = field(default_factory=list)
    poses_sent: int = 0
    accepted: int = 0
    rejected: int = 0
    cmds_sent: int | None = None
    cmds_received: int = 0
    lost: int = 0

    def per_agent_hz(self, n: int) -> float:
        return self.cmds / max(self.wall, 1e-9) / n


def _counters(base: str) -> dict[str, int]:
    return httpx.get(base + "/api/config").json()["zenoh"]["counters"]


def _rejected(c: dict[str, int]) -> int:
    return sum(v for k, v in c.items() if k.startswith("rejected"))


class Drive:
    """Plays ``fleet`` against the server ``proc`` at ``base`` on ``session``: creates its
    run, subscribes to its commands and states, then :meth:`measure` and :meth:`finish`."""

    def __init__(self, proc: Any, base: str, session: zenoh.Session, fleet: Fleet) -> None:
        self.proc, self.base, self.s, self.fleet = proc, base, session, fleet
        self.c0 = _counters(base)
        # subscribed before the run exists: its outlets' every command is heard
        self._lock = threading.Lock()
        self._lat: list[float] = []
        self._lat_alt: list[float] = []
        self._last_seq: dict[str, int] = {}
        self._lost = 0
        self._received = 0
        self._states = 0
        self._subs = [session.declare_subscriber(fleet.cmd_key, self._on_cmd),
                      session.declare_subscriber(f"covcon/{fleet.name}/agents/*/state",
                                                 self._on_state)]
        self.rid = httpx.post(base + "/api/runs", json={"scenario": fleet.scenario,
                                                        "fleet": fleet.name}).json()["id"]
        info = fetch_scenario(session, fleet.name)
        self.ids: list[str] = info["ids"]
        self.p0 = np.array(info["positions"])
        self._keep: list[Any] = []
        self._puts = fleet.make_puts(session, self.ids, self._keep)
        self._stop = threading.Event()
        self._sent = 0
        self._last_pose = 0.0
        self._thread = threading.Thread(target=self._vehicles, daemon=True)

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        now = time.time()
        c = self.fleet.parse_cmd(sample)
        with self._lock:
            self._received += 1
            self._lat.append((now - c.t) * 1e3)
            if c.t_alt is not None:
                self._lat_alt.append((now - c.t_alt) * 1e3)
            if c.seq is not None:
                prev = self._last_seq.get(c.publisher)
                if prev is not None and c.seq != prev + 1:
                    self._lost += max(c.seq - prev - 1, 0)
                self._last_seq[c.publisher] = c.seq

    def _on_state(self, _sample: zenoh.Sample) -> None:
        self._states += 1

    def _vehicles(self) -> None:
        k, t0 = 0, time.monotonic()
        while not self._stop.is_set():
            ang = 0.5 * k * POSE_PERIOD
            off = 0.05 * np.array([np.cos(ang), np.sin(ang)])
            now = time.time()
            for put, (x, y) in zip(self._puts, (self.p0 + off).tolist(), strict=True):
                put(k, now, x, y)
            self._last_pose = now
            self._sent += len(self._puts)
            k += 1
            wait = t0 + k * POSE_PERIOD - time.monotonic()
            if wait > 0:
                time.sleep(wait)

    def measure(self, seconds: float) -> Measured:
        """Vehicles on for 1 s, the run started, 1 s to settle, then ``seconds`` measured;
        the vehicles go silent at the end (the run goes on)."""
        base, rid = self.base, self.rid
        self._thread.start()
        time.sleep(1.0)
        httpx.post(f"{base}/api/runs/{rid}/start")
        time.sleep(1.0)
        with self._lock:
            self._lat.clear()
            self._lat_alt.clear()
            n0 = self._received
        states0, sent0 = self._states, self._sent
        st0 = httpx.get(f"{base}/api/runs/{rid}").json()["steps"]
        own0, t0 = time.process_time(), time.monotonic()
        cpu = cpu_share(self.proc.pid, seconds)
        wall = time.monotonic() - t0
        own = (time.process_time() - own0) / wall
        with self._lock:
            lat, lat_alt, cmds = list(self._lat), list(self._lat_alt), self._received - n0
        states, poses = self._states - states0, self._sent - sent0
        steps = httpx.get(f"{base}/api/runs/{rid}").json()["steps"] - st0
        self._stop.set()
        self._thread.join()
        time.sleep(0.3)
        c1 = _counters(base)
        held = [a["id"] for a in httpx.get(f"{base}/api/runs/{rid}/state").json()["agents"]
                if a["mode"] == "hold"]
        return Measured(
            rid=rid, wall=wall, cpu=cpu, own_cpu=own, steps=steps, lat=lat, lat_alt=lat_alt,
            cmds=cmds, states=states, poses=poses, last_pose=self._last_pose, held=held,
            poses_sent=self._sent, accepted=c1["accepted"] - self.c0["accepted"],
            rejected=_rejected(c1) - _rejected(self.c0))

    def finish(self, m: Measured, timeout: float = 10.0) -> Measured:
        """Stop the run, wait for its final holds to be out (the server's cmds counter
        stands still; no other run may be sending cmds), fill in the whole-load cmd counts
        and undeclare everything."""
        httpx.post(f"{self.base}/api/runs/{self.rid}/stop")
        time.sleep(1.0)
        end = time.monotonic() + timeout
        sent = _counters(self.base)["cmds"]
        while time.monotonic() < end:
            time.sleep(0.3)
            now = _counters(self.base)["cmds"]
            if now == sent:
                break
            sent = now
        time.sleep(0.2)
        for sub in self._subs:
            sub.undeclare()
        for obj in self._keep:
            obj.undeclare()
        with self._lock:
            m.cmds_received, m.lost = self._received, self._lost
        m.cmds_sent = sent - self.c0["cmds"]
        return m


def merge(parts: list[Measured]) -> Measured:
    """Several windows of one load as one: CPU shares weighted by wall time, counts summed,
    latencies pooled."""
    wall = sum(m.wall for m in parts)
    sent = [m.cmds_sent for m in parts]
    return Measured(
        rid=",".join(m.rid for m in parts), wall=wall,
        cpu=sum(m.cpu * m.wall for m in parts) / wall,
        own_cpu=sum(m.own_cpu * m.wall for m in parts) / wall,
        steps=sum(m.steps for m in parts), lat=[x for m in parts for x in m.lat],
        lat_alt=[x for m in parts for x in m.lat_alt], cmds=sum(m.cmds for m in parts),
        states=sum(m.states for m in parts), poses=sum(m.poses for m in parts),
        last_pose=max(m.last_pose for m in parts), held=[a for m in parts for a in m.held],
        poses_sent=sum(m.poses_sent for m in parts), accepted=sum(m.accepted for m in parts),
        rejected=sum(m.rejected for m in parts),
        cmds_sent=None if None in sent else sum(s for s in sent if s is not None),
        cmds_received=sum(m.cmds_received for m in parts), lost=sum(m.lost for m in parts))
