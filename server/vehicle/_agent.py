"""``covcon agent``: a virtual vehicle on Zenoh, following the console or on its own.

Plain mode: follow ``cmd`` (the console's coverage command for this vehicle), integrate
the vehicle model, publish ``pose`` at ``rate`` Hz, and hold by itself after ``watchdog``
seconds without a command, or without the run's progress in them (the vehicle-side half of
the link-loss safety; the rules are :class:`CmdGate`'s).

Distributed mode (``--distributed``, the source's Algorithms 1-2 run inside the vehicle):
subscribe to the others' poses, keep an information vector D^i = [p_i, (p_j, r_j)] with
r_j = v_max,j * (real message age), build the own cell with :func:`sim.partition`, apply
the coverage law of the vehicle model and publish the pose. The console then only
observes and draws; its ``cmd`` still matters for one thing: ``mode: hold`` stops the
vehicle (operator hold, a paused run, link loss).
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh
from pydantic import ValidationError

from covcon import sim

from .._schemas import ZCmd
from .._vocab import AGENT_MODELS
from ..bridge import session_config

__all__ = ["AGENT_MODELS", "CmdGate", "VirtualAgent", "fetch_scenario"]


def fetch_scenario(session: zenoh.Session, fleet: str, timeout: float = 10.0
                   ) -> dict[str, Any] | None:
    """The reply of ``covcon/<fleet>/scenario``; retried until ``timeout`` (the console or
    its run may come up after the vehicle)."""
    end = time.monotonic() + timeout
    while True:
        for reply in session.get(f"covcon/{fleet}/scenario", timeout=1.0):
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_bytes())
        if time.monotonic() >= end:
            return None
        time.sleep(0.2)


class CmdGate:
    """Which console commands a vehicle obeys; times are ``time.monotonic()`` s.

    - A payload that is not a valid :class:`ZCmd` (missing field, NaN or infinity, unknown
      mode) is dropped and counted (``rejected_cmds``).
    - A ``seq`` <= the last accepted one is a replay or a duplicate: dropped and counted
      (``stale_cmds``), unless none was accepted for ``watchdog`` s. A restarted console (or
      a new run on the fleet) counts from 0 again; the vehicle has held by then, so taking
      its stream as a new one is safe.
    - ``hold`` is always obeyed; ``track`` only while commands arrive within ``watchdog`` s
      and the run's ``(epoch, step, run_t)`` advanced within ``watchdog`` s: a console whose
      engine froze behind fresh wall-clock ``t`` stamps does not keep the vehicle moving.
    """

    def __init__(self, watchdog: float = 1.0) -> None:
        self.watchdog = watchdog
        self.cmd: ZCmd | None = None
        self.received = -math.inf  # the newest accepted command
        self.advanced = -math.inf  # when the run's progress last moved on
        self.progress: tuple[int, int, float] | None = None
        self.accepted = 0
        self.rejected_cmds = 0
        self.stale_cmds = 0
        self._lock = threading.Lock()

    def offer(self, raw: bytes | str, now: float) -> bool:
        """Take one received payload; True when it is accepted."""
        try:
            cmd = ZCmd.model_validate_json(raw)
        except ValidationError:
            with self._lock:
                self.rejected_cmds += 1
            return False
        key = (cmd.epoch, cmd.step, cmd.run_t)
        with self._lock:
            new_stream = now - self.received >= self.watchdog
            if self.cmd is not None and cmd.seq <= self.cmd.seq and not new_stream:
                self.stale_cmds += 1
                return False
            # compared with the last one seen, not the highest: a reset starts again at 0
            if new_stream or self.progress is None or key > self.progress:
                self.advanced = now
            self.progress = key
            self.cmd, self.received = cmd, now
            self.accepted += 1
        return True

    def current(self, now: float) -> tuple[str, ZCmd | None]:
        """The mode to apply now, with the newest accepted command."""
        with self._lock:
            cmd = self.cmd
            if cmd is None or now - self.received > self.watchdog:
                return "hold", cmd
            if cmd.mode == "track" and now - self.advanced > self.watchdog:
                return "hold", cmd
            return cmd.mode, cmd


@dataclass
class _Peer:
    p: tuple[float, float]
    t: float  # sender clock, s
    seq: int


class VirtualAgent:
    """One vehicle process (or thread): see the module docstring."""

    def __init__(self, fleet: str, agent_id: str, model: str = "single", *,
                 connect: list[str] | None = None, distributed: bool = False,
                 rate: float = 20.0, watchdog: float = 1.0,
                 p0: tuple[float, float] | None = None, scenario_timeout: float = 10.0,
                 config_file: str | None = None) -> None:
        if model not in AGENT_MODELS:
            raise ValueError(f"--model {model}: choose from {', '.join(AGENT_MODELS)}")
        if not (math.isfinite(rate) and 0 < rate <= 1000):
            raise ValueError("rate must be in (0, 1000] Hz")
        self.fleet, self.id, self.model_name = fleet, agent_id, model
        self.distributed = distributed
        self.rate, self.watchdog = rate, watchdog
        # a client of the console's peer: the console routes between its vehicles
        self.session = zenoh.open(session_config(
            connect=connect or ["tcp/127.0.0.1:7447"], config_file=config_file,
            mode="client"))
        reply = fetch_scenario(self.session, fleet, scenario_timeout)
        if reply is None and (distributed or p0 is None):
            self.session.close()
            raise ValueError(f"no console answers covcon/{fleet}/scenario (is a live run "
                             f"using fleet {fleet!r}?)")
        self.reply = reply
        self.params: sim.Params | None = None
        v_max = 2.0
        if reply is not None:
            sc = sim.parse_scenario(reply["scenario"])
            self.params, _, _ = sim.build(sc, reply["seed"])
            if agent_id not in self.params.index:
                self.session.close()
                raise ValueError(f"--id {agent_id}: the run of fleet {fleet!r} has agents "
                                 f"{', '.join(reply['ids'])}")
            self.index = self.params.index[agent_id]
            me = self.params.agents[self.index]
            v_max = me.v_max
            if p0 is None:
                p0 = tuple(reply["positions"][reply["ids"].index(agent_id)])
            if distributed and self.params.controller != "coverage":
                self.session.close()
                raise ValueError("distributed mode runs the coverage law; this scenario "
                                 "uses the navigation law")
            if distributed and self.params.densities is not None:
                self.session.close()
                raise ValueError("distributed mode needs one density for the team")
        self.model = sim.make_model(model, v_max=v_max)
        self.gains = (self.params.agents[self.index].gains if self.params is not None
                      else sim.Gains())
        self.batch = self.model.initial_state(np.array([p0], dtype=float))
        self.seq = 0
        self.zid = str(self.session.zid())  # in every pose: a restart is a new session
        self.cmd_gate = CmdGate(watchdog)
        self.peers: dict[str, _Peer] = {}
        self.modes: dict[str, str] = {}
        self._lock = threading.Lock()
        s = self.session
        self.token = s.liveliness().declare_token(f"covcon/{fleet}/alive/{agent_id}")
        self.pose_pub = s.declare_publisher(
            f"covcon/{fleet}/agents/{agent_id}/pose",
            congestion_control=zenoh.CongestionControl.DROP)
        self._subs = [s.declare_subscriber(f"covcon/{fleet}/agents/{agent_id}/cmd",
                                           self._on_cmd)]
        if distributed:  # the others' modes come with the low-rate world snapshot
            self._subs += [
                s.declare_subscriber(f"covcon/{fleet}/agents/*/pose", self._on_peer),
                s.declare_subscriber(f"covcon/{fleet}/world", self._on_world)]
        self.started = time.time()
        if distributed:  # first partition loads / compiles the kernels: not in the loop
            self.own_cell(self.started)

    # --- incoming ----------------------------------------------------------------------
    def _on_cmd(self, sample: zenoh.Sample) -> None:
        self.cmd_gate.offer(sample.payload.to_bytes(), time.monotonic())

    def _on_peer(self, sample: zenoh.Sample) -> None:
        aid = str(sample.key_expr).split("/")[3]
        if aid == self.id:
            return
        try:
            m = json.loads(sample.payload.to_bytes())
            p = (float(m["p"][0]), float(m["p"][1]))
            t, seq = float(m["t"]), int(m["seq"])
        except (ValueError, KeyError, TypeError, IndexError):
            return
        if not all(math.isfinite(x) for x in (*p, t)):
            return
        with self._lock:
            old = self.peers.get(aid)
            if old is None or seq > old.seq:
                self.peers[aid] = _Peer(p=p, t=t, seq=seq)

    def _on_world(self, sample: zenoh.Sample) -> None:
        try:
            m = json.loads(sample.payload.to_bytes())
            self.modes = {str(a["id"]): str(a["mode"]) for a in m["agents"]}
        except (ValueError, KeyError, TypeError):
            return

    # --- control ---------------------------------------------------------------------
    def _law(self, C: np.ndarray, M: float) -> np.ndarray:
        """The coverage command of this vehicle towards C, with cell mass M: the engine's
        (:func:`sim.coverage_command`), with the run's law and cost when there is one."""
        g, params = self.gains, self.params
        # a_i of f_i = a_i ||q - p_i||^2; without a scenario, the cost 1/2 ||q - p_i||^2
        coef = (np.array([0.5]) if params is None
                else params.cost_coefficient[self.index:self.index + 1])
        return sim.coverage_command(
            self.model, self.batch, C[None], np.array([M]), k1=np.array([g.k1]),
            k2=np.array([g.k2]), kv=np.array([g.kv]), kw=np.array([g.kw]),
            cost_coefficient=coef, law="source" if params is None else params.law)

    def own_cell(self, now: float) -> tuple[np.ndarray, float]:
        """Centroid and mass of this agent's cell from its information vector."""
        params = self.params
        assert params is not None and self.reply is not None
        ids = self.reply["ids"]
        start = self.reply["positions"]
        with self._lock:
            peers = dict(self.peers)
        hold_timeout = float(self.reply.get("hold_timeout", 2.0))
        # planar positions: this agent's (an array), a peer's (a pose), the start (JSON)
        pos: list[Sequence[float] | np.ndarray] = []
        rad: list[float] = []
        wts: list[float] = []
        own = -1
        w_all = sim.mw_weights(params)  # w = sqrt(h / alpha) [3.3, 4.9]
        for j, aid in enumerate(ids):
            a = params.agents[params.index[aid]]
            if aid == self.id:
                own = len(pos)
                pos.append(self.model.position(self.batch)[0])
                rad.append(0.0)
            else:
                if self.modes.get(aid) == "hold" or a.health <= 0:
                    continue  # held agents leave the partition
                peer = peers.get(aid)
                if peer is None:
                    if now - self.started > hold_timeout:
                        continue  # never heard: not part of the team (yet)
                    p, age = start[j], 0.0
                else:
                    age = max(0.0, now - peer.t)
                    if age > hold_timeout:
                        continue  # the console holds it too
                    p = peer.p
                pos.append(p)
                rad.append(a.v_max * age)
            wts.append(w_all[params.index[aid]])
        kind = params.cell_kind
        pts = np.array(pos, dtype=float)
        ok = params.field.contains(pts)
        ok[own] = True
        keep = np.flatnonzero(ok)
        own_k = int(np.searchsorted(keep, own))
        traits = sim.partition_traits(kind)
        cells = sim.partition(
            pts[keep], params.field, params.density, kind=kind,
            weights=np.array(wts)[keep] if traits.weighted else None,
            radii=np.array(rad)[keep] if traits.guaranteed else None,
            comm_range=params.comm_range if params.limited == "clip" else None,
            # the engine's method: exact Voronoi stays exact (focus would rasterise it)
            resolution=params.resolution,
            focus=own_k if (not traits.polygonal or params.resolution is not None) else None)
        return cells.centroid[own_k], float(cells.mass[own_k])

    def step(self, dt: float) -> str:
        """One control period: command, integrate, publish. Returns the mode applied."""
        now = time.time()
        mode, cmd = self.cmd_gate.current(time.monotonic())
        if mode == "hold" or cmd is None:
            u = sim.hold_command(self.model, self.batch, np.array([self.gains.k2]))
        elif self.distributed:
            C, M = self.own_cell(now)
            u = self._law(C, M)
        elif cmd.u_kind == self.model.command and len(cmd.u) == 2:
            u = np.array([cmd.u], dtype=float)
        else:  # the console models this vehicle differently: steer to the target instead
            u = self._law(np.array(cmd.target[:2], dtype=float), 1.0)
        new = self.model.step(self.batch, u, dt)
        p = self.model.position(new)
        if self.params is None or bool(self.params.field.contains(p)[0]):
            self.batch = new
        self.publish()
        return mode

    def publish(self) -> None:
        p = self.model.position(self.batch)[0]
        v = self.model.velocity(self.batch)[0]
        z = float(self.model.altitude(self.batch)[0])
        body = {"seq": self.seq, "t": time.time(), "p": [float(p[0]), float(p[1]), z],
                "yaw": float(self.model.heading(self.batch)[0]),
                "v": [float(v[0]), float(v[1]), 0.0], "session": self.zid}
        self.seq += 1
        self.pose_pub.put(json.dumps(body, separators=(",", ":")))

    def run(self, stop: threading.Event | None = None, duration: float | None = None) -> None:
        stop = stop or threading.Event()
        period = 1.0 / self.rate
        end = None if duration is None else time.monotonic() + duration
        last = time.monotonic()
        next_t = last
        while not stop.is_set() and (end is None or time.monotonic() < end):
            now = time.monotonic()
            self.step(min(max(now - last, 1e-4), 0.2))
            last = now
            next_t += period
            if next_t < time.monotonic() - 1.0:
                next_t = time.monotonic()
            stop.wait(max(0.0, next_t - time.monotonic()))

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.token.undeclare()
        self.session.close()
