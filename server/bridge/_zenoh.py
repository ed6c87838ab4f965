"""The Zenoh bridge: one peer session per server, live runs' agents on the key space.

Key space (docs/zenoh.md): ``covcon/<fleet>/agents/<id>/{pose,cmd,state}``,
``covcon/<fleet>/{world,maps,scenario}``, liveliness ``covcon/<fleet>/alive/<id>``.

Threads: Zenoh's callback threads validate incoming poses and drop the newest of each
agent into a latest-value mailbox; the run's worker takes them once per tick (the run's
``tick_hook``), so engine state is still touched by the worker only. Two bridge threads
publish: commands (reliable, blocking, a publisher per agent, at ``cmd_rate`` whatever the
run's dt, plus the link-loss watchdog) and telemetry (latest value wins: dropped under
congestion, never queued).

Vehicles stop when the console does: a running run whose worker thread died or made no step
for the hold timeout gets ``hold`` in every cmd (without asking the worker: it cannot
answer), and before an agent's commands end (its run stopped, finished or was reset, it is
no longer external, the bridge closes) it gets a burst of ``hold`` (``HOLD_BURST`` cmds over
at least ``HOLD_BURST_S``), so a lost packet or two still leaves it held.

Beyond loopback the peer must authenticate and filter its peers (:func:`require_secure`):
``covcon serve`` and the bridge refuse a config that is reachable from the network without
user / password or TLS client certificates, and access control with default deny.
"""

from __future__ import annotations

import json
import math
import re
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import zenoh
from pydantic import ValidationError

from covcon import sim

from .. import _schemas as S
from .._settings import is_loopback
from .._vocab import LIVE_STATUSES
from ..runs import LiveRun, RunManager
from ._outlet import Outlet
from ._outlet import PoseSample as _Link
from ._ros2 import Ros2Side

__all__ = ["HOLD_BURST", "HOLD_BURST_S", "LEASE_MS", "SKEW_TOLERANCE", "ZenohBridge",
           "endpoint_is_local", "require_secure", "session_config"]

LEASE_MS = 1000  #: link lease: a dead peer's liveliness tokens go within about 1 s
SKEW_TOLERANCE = 0.05  #: s; a sender timestamp further ahead of our clock is flagged
HOLD_BURST = 5  #: hold cmds at least, to each agent whose commands end
HOLD_BURST_S = 0.25  #: s the final hold burst spans at least
LOG_FLUSH_S = 1.0  #: s between two stores of the commands sent
REJECT_REASONS = ("malformed", "non_finite", "unknown_fleet", "unknown_id", "not_external",
                  "outside_field", "stale_seq", "wrong_link", "frame_id", "type_hash")


_DEFAULTS = json.loads(str(zenoh.Config()))  # Zenoh's own: a peer listens on tcp/[::]:0
_LOCAL_PROTOCOLS = ("unixsock-stream", "unixpipe")  # a file on this host, not the network
_TLS_PROTOCOLS = ("tls", "quic")


def _endpoints(body: dict[str, Any], section: str) -> list[str]:
    """The ``listen`` or ``connect`` endpoints a config (as JSON) really uses: the list
    for its mode when they are mode-dependent, Zenoh's default when unset."""
    mode = body.get("mode") or "peer"
    eps, default = (body.get(section) or {}).get("endpoints"), _DEFAULTS[section]["endpoints"]
    if isinstance(eps, dict):
        eps = eps.get(mode, default.get(mode) if isinstance(default, dict) else default)
    return [str(e) for e in eps or []]


def endpoint_is_local(endpoint: str) -> bool:
    """Whether a Zenoh endpoint (``tcp/127.0.0.1:7447``, ``tls/[::1]:7447``,
    ``unixsock-stream//run/x.sock``) is reachable from this host only."""
    proto, _, rest = endpoint.partition("/")
    if proto in _LOCAL_PROTOCOLS:
        return True
    address = re.split(r"[?#]", rest, maxsplit=1)[0]
    return is_loopback(address.rsplit(":", 1)[0].strip("[]"))


def require_secure(cfg: zenoh.Config) -> None:
    """Refuse (``ValueError``, one line) a config that makes the peer reachable beyond
    loopback (a listen or connect endpoint elsewhere, or multicast scouting on) unless it
    authenticates every peer (a user / password dictionary, or TLS with client certificates
    of a CA on every such endpoint) and filters them with access control, default deny."""
    body = json.loads(str(cfg))
    multicast = body["scouting"]["multicast"].get("enabled") is not False  # unset: on
    remote = [(what, e) for what in ("listen", "connect") for e in _endpoints(body, what)
              if not endpoint_is_local(e)]
    exposed = [f"{what}s on {e}" if what == "listen" else f"connects to {e}"
               for what, e in remote] + ["multicast scouting on"] * multicast
    if not exposed:
        return
    acl = body.get("access_control") or {}
    tls = body["transport"]["link"].get("tls") or {}
    mtls = (tls.get("enable_mtls") is True and bool(tls.get("root_ca_certificate"))
            and not multicast and all(e.split("/", 1)[0] in _TLS_PROTOCOLS for _, e in remote))
    missing = []
    if not (body["transport"]["auth"]["usrpwd"].get("dictionary_file") or mtls):
        missing.append("authentication (transport.auth.usrpwd.dictionary_file, or "
                       "transport.link.tls enable_mtls with root_ca_certificate, only tls/ or "
                       "quic/ endpoints and multicast scouting off)")
    if not (acl.get("enabled") is True and acl.get("default_permission") == "deny"):
        missing.append('access control (access_control enabled, default_permission "deny")')
    if missing:
        raise ValueError(f"the Zenoh peer is reachable beyond loopback ({', '.join(exposed)}) "
                         f"without {' and '.join(missing)}: see docs/zenoh-lab.json5")


def session_config(*, listen: list[str] | None = None, connect: list[str] | None = None,
                   config_file: Path | str | None = None, mode: str = "peer") -> zenoh.Config:
    """A Zenoh config: the lab file when given (it wins: TLS, user/password, ACL live
    there; ``listen`` / ``connect`` only fill what it leaves unset), else a peer with
    multicast scouting off and a short lease."""
    if config_file is not None:
        cfg = zenoh.Config.from_file(str(config_file))
        have = json.loads(str(cfg))
        for key, eps in (("listen", listen), ("connect", connect)):
            mine = (have.get(key) or {}).get("endpoints")
            if eps and (not mine or mine == _DEFAULTS[key]["endpoints"]):
                cfg.insert_json5(f"{key}/endpoints", json.dumps(eps))
        return cfg
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps(listen or []))
    cfg.insert_json5("connect/endpoints", json.dumps(connect or []))
    cfg.insert_json5("transport/link/tx/lease", str(LEASE_MS))
    cfg.insert_json5("transport/link/tx/keep_alive", "4")
    return cfg


@dataclass
class _Burst:
    """The final hold cmds one agent still gets before its publisher goes."""

    left: int = HOLD_BURST
    until: float = field(default_factory=lambda: time.monotonic() + HOLD_BURST_S)


class JsonOutlet(Outlet):
    """An agent's commands on CovCon's JSON cmd key (docs/zenoh.md)."""

    def __init__(self, session: zenoh.Session, key_expr: str) -> None:
        self.topics = (key_expr,)
        self._pub = session.declare_publisher(
            key_expr, congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE, priority=zenoh.Priority.REAL_TIME)

    def send(self, cmd: S.ZCmd, pose: _Link | None, agent: sim.AgentParams, run: LiveRun,
             last: bool) -> int:
        self._pub.put(cmd.model_dump_json())
        return 1

    def close(self) -> None:
        self._pub.undeclare()


@dataclass
class _RunLink:
    run: LiveRun
    fleet: str
    epoch: int
    lock: threading.Lock = field(default_factory=threading.Lock)
    mail: dict[str, _Link] = field(default_factory=dict)
    cmd_pubs: dict[str, Outlet] = field(default_factory=dict)  # agent id -> its commands
    state_pubs: dict[str, Any] = field(default_factory=dict)
    cmd_seq: dict[str, int] = field(default_factory=dict)
    state_seq: int = 0
    since: dict[str, float] = field(default_factory=dict)  # running + external, not heard
    pending: set[str] = field(default_factory=set)  # holds submitted, not yet applied
    fresh: set[str] = field(default_factory=set)  # new liveliness token: any seq goes next
    bursts: dict[str, _Burst] = field(default_factory=dict)  # agent id -> final holds
    # outlets replaced by another (the agent's link changed): final holds, then they close
    leaving: list[tuple[str, Outlet, _Burst]] = field(default_factory=list)
    retired: bool = False  # the run ended: final holds, then the link goes
    version: int = -1
    next_world: float = 0.0
    map_version: Any = None
    #: the commands sent, per tick ``(epoch, step, run t, wall, {agent: cmd})``, stored
    #: every ``LOG_FLUSH_S`` (and when the link goes)
    sent: list[tuple[int, int, float, float, dict[str, Any]]] = field(default_factory=list)
    flushed: float = 0.0


def _box(f: sim.Field) -> tuple[float, float, float, float] | None:
    """The field's bounds when it is exactly its bounding box (no obstacles)."""
    if f.obstacles:
        return None
    x0, y0, x1, y1 = f.bounds
    corners = {(x0, y0), (x1, y0), (x1, y1), (x0, y1)}
    pts = {(float(x), float(y)) for x, y in f.polygon}
    return (x0, y0, x1, y1) if pts == corners else None


_BOXES: dict[int, tuple[Any, tuple[float, float, float, float] | None]] = {}


def _inside(f: sim.Field, x: float, y: float) -> bool:
    """Point in the free area; a rectangle costs four comparisons (5000 poses / s)."""
    cached = _BOXES.get(id(f))
    if cached is None or cached[0] is not f:
        cached = _BOXES[id(f)] = (f, _box(f))
        if len(_BOXES) > 256:
            _BOXES.clear()
    box = cached[1]
    if box is not None:
        return box[0] <= x <= box[2] and box[1] <= y <= box[3]
    return bool(f.contains(np.array([[x, y]]))[0])


class ZenohBridge:
    """Connects the live runs of a :class:`RunManager` to Zenoh."""

    def __init__(self, runs: RunManager, *, listen: str | None = "tcp/127.0.0.1:7447",
                 config_file: Path | str | None = None, hold_timeout: float = 2.0,
                 cmd_rate: float = 20.0, world_rate: float = 2.0) -> None:
        if not (math.isfinite(hold_timeout) and hold_timeout > 0):
            raise ValueError("hold timeout must be finite and > 0")
        self.runs = runs
        self.hold_timeout = float(hold_timeout)
        self.cmd_period = 1.0 / cmd_rate
        self.world_period = 1.0 / world_rate
        self.config = session_config(listen=[listen] if listen else None,
                                     config_file=config_file)
        require_secure(self.config)
        self.session: zenoh.Session | None = None
        self.counters: dict[str, int] = {"accepted": 0, "skewed": 0, "cmds": 0,
                                         "states": 0, "holds": 0, "worker_holds": 0,
                                         **{f"rejected_{r}": 0 for r in REJECT_REASONS}}
        self._count_lock = threading.Lock()
        self._links: dict[str, _RunLink] = {}  # run id -> link state
        self._fleets: dict[str, _RunLink] = {}  # live fleet -> link state
        self._stalled: dict[str, str] = {}  # running run id -> why its worker is not stepping
        # liveliness by fleet, whether or not a run uses it yet (tokens come first)
        self._alive: dict[str, set[str]] = {}
        self._alive_lock = threading.Lock()
        self._last_error: str | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._decl: list[Any] = []
        self._pool = ThreadPoolExecutor(max_workers=2, thread_name_prefix="zenoh-hold")
        self._ros = Ros2Side(self)

    # --- life ------------------------------------------------------------------------
    def start(self) -> ZenohBridge:
        self.session = zenoh.open(self.config)
        s = self.session
        self._decl = [
            s.declare_subscriber("covcon/*/agents/*/pose", self._on_pose),
            s.liveliness().declare_subscriber("covcon/*/alive/*", self._on_alive,
                                              history=True),
            s.declare_queryable("covcon/*/scenario", self._on_scenario),
            *self._ros.start(s),
        ]
        for name, fn in (("zenoh-cmd", self._cmd_loop), ("zenoh-telemetry", self._tm_loop)):
            th = threading.Thread(target=fn, name=name, daemon=True)
            th.start()
            self._threads.append(th)
        return self

    def close(self) -> None:
        """Stop the threads, send every commanded vehicle its final hold burst, close."""
        self._stop.set()
        for th in self._threads:
            th.join(timeout=5.0)
        self._pool.shutdown(wait=False, cancel_futures=True)
        links = list(self._links.values())
        for rl in links:
            self._retire(rl)
        if self.session is not None:
            while True:
                for rl in links:
                    try:
                        self._send_cmds(rl)
                    except Exception:  # no endless shutdown for a broken run
                        self._count("errors")
                        rl.bursts.clear()
                        rl.leaving.clear()
                if not any(rl.bursts or rl.leaving for rl in links):
                    break
                time.sleep(self.cmd_period)
            self._ros.close()
            self.session.close()
            self.session = None

    def _open_session(self) -> zenoh.Session:
        """The session, between :meth:`start` and the end of :meth:`close`."""
        if self.session is None:
            raise RuntimeError("the Zenoh bridge is not started (or is closed)")
        return self.session

    def endpoints(self) -> list[str]:
        return _endpoints(json.loads(str(self.config)), "listen")

    def info(self) -> dict[str, Any]:
        """For GET /api/config: where to connect and what the bridge has seen."""
        with self._count_lock:
            counters = dict(self.counters)
        fleets = {}
        for fleet, rl in list(self._fleets.items()):
            with rl.lock:
                mail = dict(rl.mail)
            alive = sorted(self._alive_in(fleet))
            now = time.time()
            fleets[fleet] = {"run_id": rl.run.id, "alive": alive, "agents": {
                aid: {"age": max(0.0, now - ln.t), "seq": ln.seq, "skew": ln.skew}
                for aid, ln in mail.items()}}
        mode = json.loads(str(self.config)).get("mode") or "peer"
        return {"enabled": True, "mode": mode, "listen": self.endpoints(),
                "zid": str(self.session.zid()) if self.session else None,
                "hold_timeout": self.hold_timeout, "lease_ms": LEASE_MS,
                "cmd_rate": 1.0 / self.cmd_period, "counters": counters,
                "last_error": self._last_error, "stalled_runs": sorted(self._stalled),
                "fleets": fleets, "ros2": self._ros.info(self._links.values())}

    def _count(self, key: str, n: int = 1) -> None:
        with self._count_lock:
            self.counters[key] = self.counters.get(key, 0) + n

    # --- runs ------------------------------------------------------------------------
    def _refresh(self) -> list[_RunLink]:
        """Track the live runs: install the tick hook on new ones (and on ended ones that a
        reset made live again); an ended or reset run's agents get their final holds. Returns
        every link, the ended ones still sending them included."""
        fleets: dict[str, _RunLink] = {}
        live = dict(self.runs.live)
        for rid, run in live.items():
            if run.status not in LIVE_STATUSES:
                continue
            rl = self._links.get(rid)
            if rl is None:
                rl = self._links[rid] = _RunLink(run=run, fleet=run.record["fleet"],
                                                 epoch=run.epoch)
            if rl.retired or run.tick_hook is None:
                rl.retired = False
                run.tick_hook = self._tick
            if run.epoch != rl.epoch:  # a reset: the agents' old commands are void
                rl.epoch = run.epoch
                rl.bursts = {aid: _Burst() for aid in rl.cmd_pubs}
            fleets[rl.fleet] = rl
        for rid, rl in self._links.items():
            if not rl.retired and (rid not in live or live[rid].status not in LIVE_STATUSES):
                self._retire(rl)
        self._fleets = fleets
        return list(self._links.values())

    def _retire(self, rl: _RunLink) -> None:
        """The run ended: no more poses in; each commanded agent gets its final holds."""
        rl.retired = True
        rl.run.tick_hook = None
        for aid in rl.cmd_pubs:
            rl.bursts.setdefault(aid, _Burst())

    def _drop(self, rl: _RunLink) -> None:
        """Forget an ended run once its final holds are out (and stored)."""
        self._store_sent(rl, time.time())
        self._links.pop(rl.run.id, None)
        for out in (*rl.cmd_pubs.values(), *(o for _, o, _ in rl.leaving)):
            out.close()
        for pub in rl.state_pubs.values():
            pub.undeclare()

    def _stall(self, run: LiveRun) -> str | None:
        """Why a running run's worker cannot be trusted with its vehicles (None: it can)."""
        if run.status != "running":
            return None
        if not run.thread.is_alive():
            return "its worker thread died"
        last = getattr(run, "last_step_mono", None)  # None: a LiveRun that does not say
        if last is not None and time.monotonic() - last > self.hold_timeout:
            return f"its worker made no step for {time.monotonic() - last:.1f} s"
        return None

    def _tick(self, run: LiveRun) -> None:
        """On the run's worker, once per step: the newest poses become the engine's inputs,
        each with its age now (skew clamped: a pose from the future is fresh)."""
        rl = self._links.get(run.id)
        if rl is None:
            return
        with rl.lock:
            mail = dict(rl.mail)
        now = time.time()
        index, agents = run.params.index, run.params.agents
        for aid in [a for a in run.poses if a not in mail]:
            run.poses.pop(aid, None)
        for aid, ln in mail.items():
            i = index.get(aid)
            if i is None or not agents[i].external:
                run.poses.pop(aid, None)
                continue
            run.poses[aid] = sim.Pose(p=(ln.p[0], ln.p[1]), yaw=ln.yaw, v=ln.v, z=ln.p[2],
                                      age=max(0.0, now - ln.t))
            run.last_seen[aid] = ln.recv

    # --- incoming --------------------------------------------------------------------
    def _on_pose(self, sample: zenoh.Sample) -> None:
        recv = time.time()
        parts = str(sample.key_expr).split("/")
        if len(parts) != 5:
            self._count("rejected_malformed")
            return
        fleet, aid = parts[1], parts[3]
        try:
            msg = S.ZPose.model_validate_json(sample.payload.to_bytes())
        except ValidationError as exc:
            finite = any(e["type"] == "finite_number" for e in exc.errors())
            self._reject(self._fleets.get(fleet), aid,
                         "non_finite" if finite else "malformed")
            return
        rl = self._fleets.get(fleet)
        if rl is None:
            self._count("rejected_unknown_fleet")
            return
        if aid in rl.run.ros2:  # its vehicle speaks ROS 2: one source of poses per agent
            self._reject(rl, aid, "wrong_link")
            return
        v = None if msg.v is None else (msg.v[0], msg.v[1])
        self.admit(rl, aid, seq=msg.seq, t=msg.t, p=msg.p, yaw=msg.yaw, v=v,
                   session=msg.session, recv=recv)

    def _reject(self, rl: _RunLink | None, aid: str, reason: str) -> None:
        self._count(f"rejected_{reason}")
        if rl is not None and aid in rl.run.params.index:
            rl.run.link_of(aid).rejected += 1

    def admit(self, rl: _RunLink, aid: str, *, seq: int, t: float,
              p: tuple[float, float, float], yaw: float, v: tuple[float, float] | None,
              session: str | None, recv: float) -> bool:
        """Take a vehicle's pose (field frame, m / rad / m/s; ``t`` its sender time, unix s)
        as the newest of agent ``aid`` of the run, or count why not. Both links (CovCon's
        JSON keys and ROS 2 topics) come through here, so every rule is the same for both.
        Any thread (Zenoh's callbacks)."""
        params = rl.run.params
        i = params.index.get(aid)
        if i is None:
            self._count("rejected_unknown_id")
            return False
        if not params.agents[i].external:
            self._reject(rl, aid, "not_external")
            return False
        if not all(math.isfinite(x) for x in (t, *p, yaw, *(v or ()))):
            self._reject(rl, aid, "non_finite")
            return False
        if not _inside(params.field, p[0], p[1]):
            self._reject(rl, aid, "outside_field")
            return False
        skew = t > recv + SKEW_TOLERANCE
        link = _Link(seq=seq, t=min(t, recv), recv=recv, p=p, yaw=yaw, v=v, skew=skew,
                     session=session)
        with rl.lock:
            old = rl.mail.get(aid)
            # a restarted vehicle (a new session, or a new liveliness token for senders that
            # do not name theirs) counts from 0 again; within one, an old seq is a replay
            restarted = aid in rl.fresh or (old is not None and session is not None
                                            and session != old.session)
            stale = old is not None and not restarted and seq <= old.seq
            if not stale:
                rl.mail[aid] = link
                rl.fresh.discard(aid)
                rl.since.pop(aid, None)
        if stale:
            self._reject(rl, aid, "stale_seq")
            return False
        self._count("accepted")
        stats = rl.run.link_of(aid)
        stats.accepted += 1
        stats.last_recv, stats.last_t = recv, link.t
        if skew:
            self._count("skewed")
        return True

    def _on_alive(self, sample: zenoh.Sample) -> None:
        parts = str(sample.key_expr).split("/")
        if len(parts) != 4:
            return
        fleet, aid = parts[1], parts[3]
        put = sample.kind == zenoh.SampleKind.PUT
        with self._alive_lock:
            ids = self._alive.setdefault(fleet, set())
            if put:
                ids.add(aid)
            else:
                ids.discard(aid)
        rl = self._fleets.get(fleet)
        if put and rl is not None:  # a (re)started vehicle: its seq may begin anew
            with rl.lock:
                rl.fresh.add(aid)

    def _alive_in(self, fleet: str) -> set[str]:
        with self._alive_lock:
            return set(self._alive.get(fleet, ()))

    def _on_scenario(self, query: zenoh.Query) -> None:
        parts = str(query.key_expr).split("/")
        rl = self._fleets.get(parts[1]) if len(parts) == 3 else None
        if rl is None:
            query.reply_err(json.dumps({"error": "no live run has this fleet"}))
            return
        run = rl.run
        agents = run.state_out.agents
        reply = S.ZScenario(run_id=run.id, fleet=rl.fleet, seed=run.record["seed"],
                            status=run.status, scenario=run.record["scenario"],
                            ids=[a.id for a in agents], positions=[a.p for a in agents],
                            hold_timeout=self.hold_timeout)
        query.reply(query.key_expr, reply.model_dump_json())

    # --- commands and the watchdog ----------------------------------------------------
    def _cmd_loop(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                self._cmd_tick()
            except Exception as exc:  # a bad run must not stop the bridge
                self._count("errors")
                self._last_error = f"{type(exc).__name__}: {exc}"
            next_t += self.cmd_period
            wait = next_t - time.monotonic()
            if wait < -1.0:
                next_t = time.monotonic()
            self._stop.wait(max(wait, 0.0))

    def _cmd_tick(self) -> None:
        links = self._refresh()
        stalled = {rl.run.id: why for rl in links if (why := self._stall(rl.run))}
        for rid in stalled.keys() - self._stalled.keys():
            self._last_error = f"run {rid}: {stalled[rid]}; its vehicles are held"
        self._stalled = stalled
        now = time.time()
        for rl in links:
            if not rl.retired:
                self._watchdog(rl, now)
            self._send_cmds(rl)
            if rl.retired and not rl.bursts and not rl.leaving:
                self._drop(rl)
            elif now - rl.flushed >= LOG_FLUSH_S:
                self._store_sent(rl, now)

    def _store_sent(self, rl: _RunLink, now: float) -> None:
        """Store the commands sent since the last time (one transaction), for replay and
        the export; a store that refuses (a full disk) loses them, never a command."""
        rl.flushed = now
        rows, rl.sent = rl.sent, []
        try:
            rl.run.store.add_commands(rl.run.id, rows)
        except Exception as exc:  # (the vehicles get their commands regardless)
            self._count("errors")
            self._last_error = f"run {rl.run.id}: commands not stored: {exc}"

    def _send_cmds(self, rl: _RunLink) -> None:
        """A cmd to each external agent: its mode while the run runs with a working worker,
        else hold. An agent whose commands end (the run ended or was reset, the agent is no
        longer external) gets the hold burst first; then its outlet goes. So does an outlet
        that another takes over from (the agent's link changed)."""
        run = rl.run
        obs, params = run.obs, run.obs_params
        if len(obs.positions) != len(params.agents):
            return
        stalled = run.id in self._stalled
        track = run.status == "running" and not stalled and not rl.retired
        external = set() if rl.retired else {a.id for a in params.agents if a.external}
        for aid in rl.cmd_pubs.keys() - external - rl.bursts.keys():
            rl.bursts[aid] = _Burst()
        epoch, out = run.epoch, run.state_out
        z = out.agents
        with rl.lock:
            mail = dict(rl.mail)
        # a ROS vehicle is sent its altitude set-point; the JSON cmd's target z stays the
        # agent's altitude (docs/zenoh.md)
        zref = run.state.altitude_setpoints if run.ros2 else None
        if zref is not None and len(zref) != len(params.agents):
            zref = None  # (the worker is between a state and its params)

        def cmd(i: int, aid: str, mode: str) -> S.ZCmd:
            a = params.agents[i]
            seq = rl.cmd_seq.get(aid, -1) + 1
            rl.cmd_seq[aid] = seq
            alt = z[i].z if i < len(z) and z[i].id == aid else 0.0
            if zref is not None and aid in run.ros2:
                alt = float(zref[i])
            c = obs.centroid[i]
            return S.ZCmd(seq=seq, t=time.time(), step=out.step, run_t=out.t, epoch=epoch,
                          mode=mode, target=(float(c[0]), float(c[1]), alt),
                          u=[float(x) for x in obs.command[i]], u_kind=a.model.command,
                          v_max=a.v_max)

        sent: dict[str, Any] = {}
        for aid in external | rl.bursts.keys():
            i = params.index[aid]
            burst = rl.bursts.get(aid)
            pub = rl.cmd_pubs.get(aid)
            want = self._outlet_key(run, aid)
            if pub is not None and aid in external and pub.key != want:
                rl.leaving.append((aid, rl.cmd_pubs.pop(aid), _Burst()))
                pub = None
            if pub is None:
                try:
                    pub = rl.cmd_pubs[aid] = self._outlet(rl, aid, want)
                except ValueError as exc:  # (another live run commands that vehicle)
                    self._count("errors")
                    self._last_error = f"run {run.id} agent {aid}: {exc}"
                    continue
            last = burst is not None and burst.left <= 1
            mode = "hold" if aid in run.held else params.agents[i].mode
            c = cmd(i, aid, mode if track and burst is None else "hold")
            if self._put(rl, aid, pub, c, mail.get(aid), params.agents[i], last, stalled):
                sent[aid] = c
            if burst is not None and self._burst_done(burst):
                del rl.bursts[aid]
                if aid not in external:
                    rl.cmd_pubs.pop(aid).close()
        for entry in list(rl.leaving):
            aid, pub, burst = entry
            j = params.index.get(aid)
            if j is None:
                pub.close()
                rl.leaving.remove(entry)
                continue
            c = cmd(j, aid, "hold")
            if self._put(rl, aid, pub, c, mail.get(aid), params.agents[j], burst.left <= 1,
                         stalled):
                sent[aid] = c
            if self._burst_done(burst):
                pub.close()
                rl.leaving.remove(entry)
        if sent:
            body = {aid: c.model_dump(mode="json") for aid, c in sent.items()}
            rl.sent.append((epoch, out.step, out.t, time.time(), body))
            run.sent_cmds = {**run.sent_cmds, **body}  # (replaced whole: any thread reads)

    def _put(self, rl: _RunLink, aid: str, pub: Outlet, cmd: S.ZCmd, pose: _Link | None,
             agent: sim.AgentParams, last: bool, stalled: bool) -> int:
        """Send one cmd; returns the messages it went out as (0: none)."""
        try:
            n = pub.send(cmd, pose, agent, rl.run, last)
        except Exception as exc:  # one agent's outlet must not stop the others' commands
            self._count("errors")
            self._last_error = f"run {rl.run.id} agent {aid}: {type(exc).__name__}: {exc}"
            return 0
        if n:
            self._count("cmds", n)
            rl.run.link_of(aid).sent += n
            if stalled:
                self._count("worker_holds", n)
        return n

    @staticmethod
    def _burst_done(burst: _Burst) -> bool:
        burst.left -= 1
        return burst.left <= 0 and time.monotonic() >= burst.until

    def _outlet_key(self, run: LiveRun, aid: str) -> Any:
        """What agent ``aid``'s commands should go to now (:attr:`Outlet.key`)."""
        return run.ros2.get(aid)  # the link spec itself (frozen): a changed one, a new outlet

    def _outlet(self, rl: _RunLink, aid: str, key: Any) -> Outlet:
        session = self._open_session()
        out: Outlet
        if key is None:
            out = JsonOutlet(session, f"covcon/{rl.fleet}/agents/{aid}/cmd")
        else:
            out = self._ros.outlet(self, rl, aid, key)
        with rl.lock:  # a new link counts its poses anew: the next one is taken whatever seq
            rl.fresh.add(aid)
        stats = rl.run.link_of(aid)
        stats.pose_topic = out.pose_topic or f"covcon/{rl.fleet}/agents/{aid}/pose"
        stats.cmd_topics = out.topics
        return out

    def _watchdog(self, rl: _RunLink, now: float) -> None:
        """Hold an external agent whose newest pose is older than the hold timeout (or that
        was never heard for that long while the run runs). Timestamps decide: a hung loop
        whose session (and liveliness) lives on is caught too. No automatic resume."""
        run = rl.run
        if run.status != "running":
            rl.since.clear()
            return
        if run.id in self._stalled:  # its worker cannot take a hold; every cmd holds
            return
        with rl.lock:
            mail = dict(rl.mail)
        for a in run.params.agents:
            if not a.external or a.mode != "track" or a.id in rl.pending or a.id in run.held:
                continue
            ln = mail.get(a.id)
            if ln is not None:
                age = now - ln.t
            else:
                age = now - rl.since.setdefault(a.id, now)
            if age > self.hold_timeout:
                rl.pending.add(a.id)
                self._pool.submit(self._hold, rl, a.id, age)

    def _hold(self, rl: _RunLink, aid: str, age: float) -> None:
        run = rl.run

        def hold() -> None:
            i = run.params.index.get(aid)
            if (i is None or run.params.agents[i].mode != "track" or aid in run.held
                    or run.status not in LIVE_STATUSES):
                return
            run.cmd_mode(aid, "hold", source="zenoh")
            run._event("zenoh", "link_lost", {"agent": aid, "age": round(age, 3),
                                              "hold_timeout": self.hold_timeout})
        try:
            run.submit(hold, timeout=10.0, quick=True)  # (held at once, even mid-step)
            self._count("holds")
        except Exception:
            self._count("errors")
        finally:
            rl.pending.discard(aid)

    # --- telemetry -------------------------------------------------------------------
    def _tm_loop(self) -> None:
        while not self._stop.is_set():
            try:
                now = time.time()
                for rl in list(self._fleets.values()):
                    if rl.run.version != rl.version:
                        self._send_states(rl, now)
                    if now >= rl.next_world:
                        rl.next_world = now + self.world_period
                        self._send_world(rl)
            except Exception as exc:
                self._count("errors")
                self._last_error = f"{type(exc).__name__}: {exc}"
            self._stop.wait(0.005)

    def _pub(self, rl: _RunLink, key: str) -> Any:
        pub = rl.state_pubs.get(key)
        if pub is None:
            pub = rl.state_pubs[key] = self._open_session().declare_publisher(
                key, congestion_control=zenoh.CongestionControl.DROP,
                reliability=zenoh.Reliability.BEST_EFFORT, priority=zenoh.Priority.DATA)
        return pub

    def _send_states(self, rl: _RunLink, now: float) -> None:
        run = rl.run
        rl.version = run.version
        out, obs, params = run.state_out, run.obs, run.obs_params
        cells = obs.cells
        polys = None
        if cells is not None and cells.polygons is not None:
            active = [a.id for a in params.agents if a.active]
            polys = dict(zip(active, cells.polygons, strict=False))
        with rl.lock:
            mail = dict(rl.mail)
        alive = self._alive_in(rl.fleet)
        ros_alive = self._ros.alive(rl)
        rl.state_seq += 1
        weight = dict(zip([a.id for a in params.agents], sim.mw_weights(params).tolist(),
                          strict=True))
        for a in out.agents:
            ext = a.source == "external"
            ln = mail.get(a.id)
            poly = polys.get(a.id) if polys is not None else None
            msg = S.ZAgentState(
                id=a.id, seq=rl.state_seq, t=out.t, wall=now, p=(*a.p, a.z), yaw=a.yaw,
                centroid=a.centroid, mass=a.mass, weight=weight.get(a.id, 1.0),
                radius=a.uncertainty, mode=a.mode, source=a.source,
                age=max(0.0, now - ln.t) if ext and ln is not None else None,
                skew=bool(ln.skew) if ln is not None else False,
                alive=ros_alive.get(a.id, a.id in alive) if ext else None,
                cell=None if poly is None else np.round(poly, 4).tolist())
            self._pub(rl, f"covcon/{rl.fleet}/agents/{a.id}/state").put(msg.model_dump_json())
        self._count("states", len(out.agents))

    def _send_world(self, rl: _RunLink) -> None:
        run = rl.run
        out = run.state_out
        world = S.ZWorld(run_id=run.id, fleet=rl.fleet, status=out.status, t=out.t,
                         step=out.step, H=out.H,
                         agents=[S.ZWorldAgent.model_validate(a, from_attributes=True)
                                 for a in out.agents],
                         field=out.field, peaks=out.peaks, search=out.search)
        self._pub(rl, f"covcon/{rl.fleet}/world").put(world.model_dump_json())
        layer = getattr(run, "map_layer", None)
        if layer is None:
            return
        got = layer()
        if got is None:
            return
        values, extent = got
        # the maps change only with a search step (their version); their sum never does
        key = (run.id, None if out.search is None else out.search.version)
        if key == rl.map_version:
            return
        rl.map_version = key
        maps = {"run_id": run.id, "version": key[1], "extent": [float(x) for x in extent],
                "shape": list(values.shape), "values": np.round(values, 9).tolist()}
        self._pub(rl, f"covcon/{rl.fleet}/maps").put(json.dumps(maps, separators=(",", ":")))
