"""The bridge's ROS 2 side: agents whose vehicles speak ROS 2 topics on Zenoh (docs/ros2.md).

Each live agent with a ROS 2 link (``Ros2LinkSpec``) gets a :class:`RosOutlet`: a subscription
on its pose topic and publishers on its setpoint topics, in its dialect's keys (rmw_zenoh:
``<domain>/<topic>/<DDS type>/<type hash>`` with the attachment and graph tokens;
zenoh-bridge-ros2dds: the topic name as the key). Its poses go through the bridge's one
admission path (:meth:`ZenohBridge.admit`), so the JSON link's rules hold unchanged:
staleness, the hold timeout and ``link_lost``, guaranteed discs from the pose's age, the
resume rule, the hold burst, the frozen-engine rule and the rejection counters. Its
commands are the profile's setpoints, and its hold the profile's own safe setpoint.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import zenoh

from covcon import sim

from ..ros2 import _frames as F
from ..ros2 import _msgs as M
from ..ros2 import _profiles as P
from ..ros2 import _rmw_zenoh as RZ
from ..ros2 import _ros2dds as RD
from ._outlet import Outlet, PoseSample

if TYPE_CHECKING:
    from .. import _schemas as S
    from ..runs import LiveRun
    from ._zenoh import ZenohBridge, _RunLink

__all__ = ["NODE_NAME", "RosOutlet", "Ros2Side"]

NODE_NAME = "covcon"  #: the console's node in the ROS graph (namespace "/")
NOTIFY_STOP = "crazyflie_interfaces/msg/NotifySetpointsStop"


def _join(namespace: str, topic: str) -> str:
    """``/cf1`` + ``pose`` -> ``/cf1/pose``."""
    return f"{namespace.rstrip('/')}/{topic}"


def stream_end(link: sim.Ros2LinkSpec) -> list[P.Out]:
    """What ends a vehicle's setpoint stream after its final holds: a Crazyflie gets
    ``notify_setpoints_stop``, which hands it back to its high-level commander (so the
    ground station's land / go_to are obeyed again) instead of the low-level watchdog that
    levels it out after 0.5 s and cuts its motors after 2 s."""
    if link.profile != "crazyswarm2":
        return []
    return [P.Out("notify_setpoints_stop", NOTIFY_STOP,
                  {"group_mask": 0, "remain_valid_millisecs": 100})]


class _Node:
    """The console as a node of one ROS domain (rmw_zenoh): its token and entity ids."""

    def __init__(self, session: zenoh.Session, domain_id: int) -> None:
        self.session, self.domain_id = session, domain_id
        self.zid = str(session.zid())
        self.nid = 0
        self._eid = 0
        self._lock = threading.Lock()
        self.token = session.liveliness().declare_token(RZ.node_token(
            domain_id=domain_id, zid=self.zid, node_id=self.nid, name=NODE_NAME))

    def endpoint(self, kind: RZ.EntityKind, topic: str, type_name: str,
                 distro: sim.Ros2Distro) -> RZ.Ros2Endpoint:
        """A publisher or subscription of this node: its key, token and GID."""
        with self._lock:
            self._eid += 1
            eid = self._eid
        dds, th = RZ.dds_type_name(type_name), RZ.type_hash(distro, M.type_hash(type_name))
        token = RZ.entity_token(kind=kind, domain_id=self.domain_id, zid=self.zid,
                                node_id=self.nid, entity_id=eid, node_name=NODE_NAME,
                                topic=topic, dds_type=dds, type_hash=th, qos=RZ.qos_string())
        return RZ.Ros2Endpoint(kind=kind, topic=topic,
                               key=RZ.data_key(self.domain_id, topic, dds, th), token=token,
                               gid=RZ.entity_gid(token), layout=RZ.attachment_layout(distro))

    def close(self) -> None:
        self.token.undeclare()


class _Pub:
    """One setpoint topic of one vehicle."""

    def __init__(self, outlet: RosOutlet, topic: str, type_name: str) -> None:
        link, s = outlet.link, outlet.session
        self.type_name = type_name
        self.token: Any = None
        self.endpoint: RZ.Ros2Endpoint | None = None
        if outlet.node is not None:  # rmw_zenoh: a publisher of our node, in the graph
            ep = self.endpoint = outlet.node.endpoint(RZ.EntityKind.PUBLISHER, topic,
                                                      type_name, link.distro)
            key = ep.key
            self.token = s.liveliness().declare_token(ep.token)
        else:
            key = RD.data_key(topic, link.bridge_namespace)
        self.key = key
        self.pub = s.declare_publisher(
            key, congestion_control=zenoh.CongestionControl.BLOCK,
            reliability=zenoh.Reliability.RELIABLE, priority=zenoh.Priority.REAL_TIME)

    def put(self, msg: dict[str, Any]) -> None:
        data = M.encode(self.type_name, msg)
        if self.endpoint is None:
            self.pub.put(data)
        else:
            self.pub.put(data, attachment=self.endpoint.attachment())

    def close(self) -> None:
        self.pub.undeclare()
        if self.token is not None:
            self.token.undeclare()


class RosOutlet(Outlet):
    """One agent's ROS 2 link: its pose subscription and its setpoint publishers."""

    pose_topic: str

    def __init__(self, side: Ros2Side, bridge: ZenohBridge, rl: _RunLink, aid: str,
                 link: sim.Ros2LinkSpec) -> None:
        self.key = link
        self.bridge, self.rl, self.aid, self.link = bridge, rl, aid, link
        self.side = side
        self.session = bridge._open_session()
        self.node = side.node(link.domain_id) if link.dialect == "rmw_zenoh" else None
        self.profile = P.profile(link.profile)
        self._frame: tuple[sim.FrameSpec, F.MapFrame] | None = None
        topics = self.profile.topics(link)
        rel, self.pose_type = topics.pose
        self.pose_topic = _join(link.namespace, rel)
        self.topics = tuple(_join(link.namespace, t) for t, _ in (*topics.cmd, *topics.fallback))
        self.period = self.profile.period
        self._next = 0.0
        self._mode: str | None = None
        self._anchor: P.RosPose | None = None  # where the vehicle was when its hold began
        self._v_prev: tuple[float, float] | None = None
        self._seq = -1
        self._pubs: dict[str, _Pub] = {}
        self._token: Any = None
        ep = None
        if self.node is not None:  # rmw_zenoh: our subscription in the graph, any type hash
            self._hash = RZ.type_hash(link.distro, M.type_hash(self.pose_type))
            ep = self.node.endpoint(RZ.EntityKind.SUBSCRIPTION, self.pose_topic,
                                    self.pose_type, link.distro)
            sub_key = RZ.subscription_key(link.domain_id, self.pose_topic,
                                          RZ.dds_type_name(self.pose_type))
        else:
            sub_key = RD.data_key(self.pose_topic, link.bridge_namespace)
        self.sub_key = sub_key
        side.claim(link.vehicle, (rl.run.id, aid))  # ValueError: another agent commands it
        if ep is not None:
            self._token = self.session.liveliness().declare_token(ep.token)
            self._route = sub_key.rsplit("/", 1)[0]  # <domain>/<topic>/<DDS type>
            pattern = f"{link.domain_id}/**/{RZ.dds_type_name(self.pose_type)}/*"
        else:
            self._route = sub_key
            depth = len([c for c in link.namespace.split("/") if c])
            prefix = RD.data_key("/x", link.bridge_namespace)[:-1]  # "" or "<bridge ns>/"
            pattern = prefix + "*/" * depth + rel
        side.route(pattern, self._route, self)

    @property
    def frame(self) -> F.MapFrame:
        """The run's map frame now (an operator may move it while the run is live)."""
        spec = self.rl.run.frame
        got = self._frame
        if got is None or got[0] is not spec:
            got = self._frame = (spec, F.MapFrame.from_spec(spec))
        return got[1]

    @property
    def frame_id(self) -> str:
        return self.link.frame_id or self.rl.run.frame.frame_id

    # --- poses in ------------------------------------------------------------------------
    def _on_pose(self, sample: zenoh.Sample) -> None:
        recv = time.time()
        bridge, rl, aid, link = self.bridge, self.rl, self.aid, self.link
        att = None
        if link.dialect == "rmw_zenoh":
            got = str(sample.key_expr).rsplit("/", 1)[-1]
            if got != self._hash and RZ.HUMBLE_TYPE_HASH not in (got, self._hash):
                bridge._reject(rl, aid, "type_hash")
                return
            if sample.attachment is not None:
                try:
                    att = RZ.decode_attachment(sample.attachment.to_bytes())
                except ValueError:
                    bridge._reject(rl, aid, "malformed")
                    return
        try:
            msg = M.decode(self.pose_type, sample.payload.to_bytes())
            frame = self.frame
            pose = self.profile.read_pose(link.pose_kind, msg, frame)
        except P.PoseError as exc:
            bridge._reject(rl, aid, "non_finite" if "finite" in str(exc) else "malformed")
            return
        except ValueError:  # CdrError: not this message type
            bridge._reject(rl, aid, "malformed")
            return
        if pose.frame_id is not None and pose.frame_id != (link.frame_id or frame.frame_id):
            bridge._reject(rl, aid, "frame_id")
            return
        if att is not None:
            seq, session = att.sequence_number, att.source_gid.hex()
        else:  # ros2dds carries no sequence number: arrival order is the order
            self._seq += 1
            seq, session = self._seq, None
        if link.stamp == "receipt":
            t = recv
        elif pose.stamp is not None:
            t = pose.stamp
        else:  # no header stamp (PX4): the publisher's clock if rmw_zenoh says it
            t = recv if att is None else att.source_timestamp * 1e-9
        bridge.admit(rl, aid, seq=seq, t=t, p=(pose.x, pose.y, pose.z), yaw=pose.yaw,
                     v=pose.velocity, session=session, recv=recv)

    # --- setpoints out -------------------------------------------------------------------
    def send(self, cmd: S.ZCmd, pose: PoseSample | None, agent: sim.AgentParams,
             run: LiveRun, last: bool) -> int:
        now = time.monotonic()
        # due within half a bridge tick: a profile at the bridge's rate sends every tick
        if not (last or cmd.mode != self._mode
                or now + 0.5 * self.bridge.cmd_period >= self._next):
            return 0
        self._next = max(self._next + self.period, now)
        here = None if pose is None else P.RosPose(x=pose.p[0], y=pose.p[1], z=pose.p[2],
                                                   yaw=pose.yaw, velocity=pose.v)
        if cmd.mode == "track":
            self._anchor = None
        elif self._anchor is None or self._mode != "hold":
            self._anchor = here  # hold where it was when the hold began, not where it drifts
        self._mode = cmd.mode
        frame = self.frame
        sp = P.Setpoint(
            mode=cmd.mode, u=(cmd.u[0], cmd.u[1]), u_kind=cmd.u_kind, v_max=cmd.v_max,
            target=cmd.target, pose=here, kv=agent.gains.kv, kw=agent.gains.kw,
            now=time.time(), kind=self.link.setpoint_kind,
            frame_id=self.link.frame_id or frame.frame_id,
            v_prev=self._v_prev, anchor=self._anchor)
        outs = self.profile.setpoints(sp, frame, cmd_topic=self.link.cmd_topic)
        if cmd.mode == "track" and cmd.u_kind == "acceleration":  # integrated from it when
            vx, vy, _, _ = self.profile.world_velocity(sp)  # the vehicle reports no velocity
            self._v_prev = (vx, vy) if math.isfinite(vx) and math.isfinite(vy) else None
        if last:
            outs = [*outs, *stream_end(self.link)]
        for topic, type_name, msg in outs:
            full = _join(self.link.namespace, topic)
            pub = self._pubs.get(full)
            if pub is None:
                pub = self._pubs[full] = _Pub(self, full, type_name)
            pub.put(msg)
        return len(outs)

    def close(self) -> None:
        self.side.unclaim(self.link.vehicle)
        self.side.unroute(self._route, self)
        if self._token is not None:
            self._token.undeclare()
        for pub in self._pubs.values():
            pub.close()
        self._pubs.clear()


class Ros2Side:
    """The ROS 2 links of one bridge: the console's node per domain, the robots' graph."""

    def __init__(self, bridge: ZenohBridge) -> None:
        self.bridge = bridge
        self.session: zenoh.Session | None = None
        self._nodes: dict[int, _Node] = {}
        self._lock = threading.Lock()
        #: live entity tokens of other processes: (domain, topic) -> token keys
        self._graph: dict[tuple[int, str], set[str]] = {}
        #: poses: a few wildcard subscriptions shared by all the vehicles (one per vehicle
        #: costs Zenoh ~10 us more per sample), routed to the outlets by key: rmw_zenoh one
        #: per domain and DDS type (the route: the key without its type hash), ros2dds one
        #: per shape of key (the namespace's chunks as "*": tb1/pose, cf1/pose -> */pose)
        self._routes: dict[str, RosOutlet] = {}
        self._wild: dict[str, Any] = {}
        #: vehicle (Ros2LinkSpec.vehicle) -> [(run id, agent id) commanding it, outlets]
        self._claims: dict[tuple[Any, ...], list[Any]] = {}

    def claim(self, vehicle: tuple[Any, ...], owner: tuple[str, str]) -> None:
        """One agent commands a vehicle (its outlets may overlap while one takes over)."""
        with self._lock:
            got = self._claims.get(vehicle)
            if got is not None and got[0] != owner:
                raise ValueError(f"{vehicle[0]} {vehicle[3]} is commanded by run "
                                 f"{got[0][0]} agent {got[0][1]}")
            if got is None:
                self._claims[vehicle] = [owner, 1]
            else:
                got[1] += 1

    def route(self, pattern: str, route: str, outlet: RosOutlet) -> None:
        """Deliver the samples whose route (rmw_zenoh: the key without its type hash;
        ros2dds: the key) is ``route`` to ``outlet``, through one shared subscription on
        ``pattern``."""
        with self._lock:
            self._routes[route] = outlet  # (an outlet taking over from another: the new one)
            if pattern not in self._wild:
                assert self.session is not None
                self._wild[pattern] = self.session.declare_subscriber(pattern, self._on_sample)

    def unroute(self, route: str, outlet: RosOutlet) -> None:
        with self._lock:
            if self._routes.get(route) is outlet:
                del self._routes[route]

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        outlet = self._routes.get(key)  # ros2dds
        if outlet is None:  # rmw_zenoh, whatever the type hash
            outlet = self._routes.get(key.rsplit("/", 1)[0])
        if outlet is not None:  # (else a topic no live agent reads, our own goals included)
            outlet._on_pose(sample)

    def unclaim(self, vehicle: tuple[Any, ...]) -> None:
        with self._lock:
            got = self._claims.get(vehicle)
            if got is not None:
                got[1] -= 1
                if got[1] <= 0:
                    del self._claims[vehicle]

    def start(self, session: zenoh.Session) -> list[Any]:
        self.session = session
        return [session.liveliness().declare_subscriber("@ros2_lv/**", self._on_token,
                                                        history=True)]

    def node(self, domain_id: int) -> _Node:
        with self._lock:
            node = self._nodes.get(domain_id)
            if node is None:
                assert self.session is not None
                node = self._nodes[domain_id] = _Node(self.session, domain_id)
            return node

    def outlet(self, bridge: ZenohBridge, rl: _RunLink, aid: str,
               link: sim.Ros2LinkSpec) -> RosOutlet:
        return RosOutlet(self, bridge, rl, aid, link)

    def _on_token(self, sample: zenoh.Sample) -> None:
        try:
            tok = RZ.parse_token(str(sample.key_expr))
        except ValueError:
            return
        if tok.kind != RZ.EntityKind.PUBLISHER or tok.topic is None:
            return
        if self.session is not None and tok.zid == str(self.session.zid()):
            return  # our own publishers
        where = (tok.domain_id, tok.topic)
        with self._lock:
            keys = self._graph.setdefault(where, set())
            if sample.kind == zenoh.SampleKind.PUT:
                keys.add(str(sample.key_expr))
            else:
                keys.discard(str(sample.key_expr))

    def publishing(self, domain_id: int, topic: str) -> bool:
        """Whether some process has a publisher token on ``topic`` in the domain."""
        with self._lock:
            return bool(self._graph.get((domain_id, topic)))

    def alive(self, rl: _RunLink) -> dict[str, bool]:
        """Agents of ``rl`` on rmw_zenoh links: whether their pose publisher is in the
        graph (ros2dds links carry no graph: absent)."""
        out = {}
        for aid, pub in list(rl.cmd_pubs.items()):
            if isinstance(pub, RosOutlet) and pub.link.dialect == "rmw_zenoh":
                out[aid] = self.publishing(pub.link.domain_id, pub.pose_topic)
        return out

    def info(self, links: Iterable[_RunLink]) -> dict[str, Any]:
        """For GET /api/config: the console's nodes and every ROS 2 link with counters."""
        rows = []
        for rl in list(links):
            for aid, pub in list(rl.cmd_pubs.items()):
                if not isinstance(pub, RosOutlet):
                    continue
                st = rl.run.link_of(aid)
                ln = pub.link
                rows.append({
                    "run_id": rl.run.id, "fleet": rl.fleet, "agent": aid,
                    "namespace": ln.namespace, "profile": ln.profile, "dialect": ln.dialect,
                    "domain_id": ln.domain_id, "distro": ln.distro,
                    "pose_topic": pub.pose_topic, "pose_type": pub.pose_type,
                    "pose_key": pub.sub_key, "cmd_topics": list(pub.topics),
                    "frame_id": pub.frame_id, "rate_hz": pub.profile.rate_hz,
                    "accepted": st.accepted, "rejected": st.rejected, "sent": st.sent,
                    "age": None if st.last_t is None else max(0.0, time.time() - st.last_t),
                    "publisher_seen": (self.publishing(ln.domain_id, pub.pose_topic)
                                       if ln.dialect == "rmw_zenoh" else None)})
        with self._lock:
            nodes = [{"domain_id": d, "node": f"/{NODE_NAME}", "zid": n.zid}
                     for d, n in sorted(self._nodes.items())]
        return {"nodes": nodes, "links": rows}

    def close(self) -> None:
        with self._lock:
            nodes, self._nodes = list(self._nodes.values()), {}
            wild, self._wild = list(self._wild.values()), {}
        for sub in wild:
            sub.undeclare()
        for node in nodes:
            node.close()
