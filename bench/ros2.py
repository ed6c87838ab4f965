"""ROS 2 link benchmark: ``python -m bench.ros2``.

Starts ``covcon serve`` on free loopback ports and, in that one server, plays back to back
the same 100-agent run (``bench.server.SCENARIO``: dt = 0.02 s, speed 1, model double) with
all agents external, each load a fresh run measured the way ``bench.zenoh`` measures
(``bench/_vehicles.py``, shared with it): windows of ``SECONDS`` in the order (a) (b) (b) (a),
so that a drift of the machine's other load weighs on both alike, then (c):

(a) JSON: 100 vehicles on CovCon's JSON keys, exactly ``bench.zenoh``'s load: the reference;
(b) rmw_zenoh: 100 agents each with a ROS 2 link (profile twist_stamped, domain 0, kilted):
    this process is 100 robots (one node each, ``/r<i>``, with its node, publisher and
    subscription tokens), putting real CDR ``geometry_msgs/msg/PoseStamped`` on
    ``/r<i>/pose`` at 50 Hz with the rmw_zenoh attachment, and hearing the
    ``geometry_msgs/msg/TwistStamped`` on ``/r<i>/cmd_vel``;
(c) ros2dds: the same on zenoh-bridge-ros2dds's keys (``r<i>/pose``, ``r<i>/cmd_vel``), no
    attachment, one window of ``SECONDS_DDS`` (its ratio against both JSON windows).

Each load subscribes to every agent's ``state`` too, so the server's output is the same.
Printed per load: server CPU (process user + system / wall), this process's CPU, cmd latency
p50 / p99 (JSON: the cmd's ``t``; ROS: the TwistStamped header stamp, set before the setpoint
is built and encoded, and the attachment's source timestamp, set at the put; both against
arrival here, one clock), cmds Hz per agent, poses sent here vs accepted by the server
(``GET /api/config`` counters over the whole load) and lost commands two ways: gaps in the
sequence numbers of each publisher (JSON: ``seq`` per agent; rmw_zenoh: the attachment's per
publisher GID; ros2dds has none), and the server's cmds counter over the whole load (until
its final holds are out) minus the cmds received here. Targets (the issue): ROS CPU <= 1.5x
JSON CPU, ROS cmd p99 <= 10 ms, none lost.
"""

from __future__ import annotations

import os
from typing import Any

import zenoh

from bench._util import covcon_server, free_port, machine_header, report, run_main
from bench._vehicles import Cmd, Drive, Fleet, Measured, PosePut, merge
from bench.server import SCENARIO, pct
from bench.zenoh import json_fleet
from covcon.server.bridge import session_config
from covcon.server.ros2 import _msgs as M
from covcon.server.ros2 import _rmw_zenoh as RZ

SECONDS = 5.0  #: per window; JSON and rmw_zenoh get two each, in the order A B B A
SECONDS_DDS = 6.0
N = 100
POSE = "geometry_msgs/msg/PoseStamped"
TWIST = "geometry_msgs/msg/TwistStamped"


def _pose_stamped(now: float, x: float, y: float) -> dict[str, Any]:
    return {"header": {"stamp": {"sec": int(now), "nanosec": int(now % 1 * 1e9)},
                       "frame_id": "map"},
            "pose": {"position": {"x": x, "y": y, "z": 0.0},
                     "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}}


def _header_t(payload: bytes) -> float:
    st = M.decode(TWIST, payload)["header"]["stamp"]
    return st["sec"] + st["nanosec"] * 1e-9


def _scenario(dialect: str, n: int) -> dict[str, Any]:
    return {**SCENARIO, "agents": [
        {"id": f"r{i}", "model": "double",
         "ros2": {"namespace": f"/r{i}", "profile": "twist_stamped", "dialect": dialect,
                  "domain_id": 0, "distro": "kilted"}} for i in range(n)]}


def rmw_zenoh_fleet(name: str, n: int = N) -> Fleet:
    """``n`` robots on rmw_zenoh's keys: a node per robot on this one session."""

    def make_puts(s: zenoh.Session, ids: list[str], keep: list[Any]) -> list[PosePut]:
        zid = str(s.zid())
        lv = s.liveliness()

        def put_of(ep: RZ.Ros2Endpoint) -> PosePut:
            # rmw_zenoh's publishers: reliable keep-last -> Zenoh congestion control DROP
            pub = s.declare_publisher(ep.key, congestion_control=zenoh.CongestionControl.DROP)
            keep.append(pub)
            return lambda k, now, x, y: pub.put(M.encode(POSE, _pose_stamped(now, x, y)),
                                                attachment=ep.attachment())

        puts = []
        for i, aid in enumerate(ids):
            node = RZ.Ros2Node(domain_id=0, zid=zid, name="robot", namespace=f"/{aid}",
                               node_id=4 * i, distro="kilted")
            ep = node.publisher(f"/{aid}/pose", POSE, M.type_hash(POSE))
            sub = node.subscription(f"/{aid}/cmd_vel", TWIST, M.type_hash(TWIST))
            keep.extend(lv.declare_token(t) for t in (node.token, ep.token, sub.token))
            puts.append(put_of(ep))
        return puts

    def parse_cmd(sample: zenoh.Sample) -> Cmd:
        assert sample.attachment is not None
        att = RZ.decode_attachment(sample.attachment.to_bytes())
        return Cmd(publisher=att.source_gid.hex(), seq=att.sequence_number,
                   t=_header_t(sample.payload.to_bytes()), t_alt=att.source_timestamp * 1e-9)

    # every robot's cmd_vel, whatever the type hash: RZ.subscription_key(0, "/r<i>/cmd_vel",
    # ...) with a wildcard namespace (which it refuses in a ROS name)
    cmd_key = f"0/*/cmd_vel/{RZ.dds_type_name(TWIST)}/*"
    return Fleet(name=name, scenario=_scenario("rmw_zenoh", n), cmd_key=cmd_key,
                 make_puts=make_puts, parse_cmd=parse_cmd)


def ros2dds_fleet(name: str, n: int = N) -> Fleet:
    """``n`` robots behind zenoh-bridge-ros2dds: the topic is the key, CDR, no attachment."""

    def make_puts(s: zenoh.Session, ids: list[str], keep: list[Any]) -> list[PosePut]:
        def put_of(pub: zenoh.Publisher) -> PosePut:
            return lambda k, now, x, y: pub.put(M.encode(POSE, _pose_stamped(now, x, y)))

        pubs = [s.declare_publisher(f"{a}/pose",
                                    congestion_control=zenoh.CongestionControl.DROP)
                for a in ids]
        keep.extend(pubs)
        return [put_of(p) for p in pubs]

    def parse_cmd(sample: zenoh.Sample) -> Cmd:
        return Cmd(publisher=str(sample.key_expr), seq=None,
                   t=_header_t(sample.payload.to_bytes()))

    return Fleet(name=name, scenario=_scenario("ros2dds", n), cmd_key="*/cmd_vel",
                 make_puts=make_puts, parse_cmd=parse_cmd)


def _load(proc: Any, base: str, s: zenoh.Session, fleet: Fleet, seconds: float) -> Measured:
    drive = Drive(proc, base, s, fleet)
    return drive.finish(drive.measure(seconds))


def _print(label: str, m: Measured, alt: str | None = None, gaps: bool = True) -> None:
    w = m.wall
    lost_sent = "?" if m.cmds_sent is None else m.cmds_sent - m.cmds_received
    print(f"\n{label}")
    print(f"  server CPU {m.cpu:.2f} cores (this process {m.own_cpu:.2f}); run "
          f"{m.steps / w:.1f} steps/s; states received {m.states / w / N:.1f}/s per agent")
    print(f"  poses: {m.poses / w:.0f}/s sent in the window; over the load {m.poses_sent} sent, "
          f"{m.accepted} accepted, {m.rejected} rejected")
    lat = f"  cmd latency p50 {pct(m.lat, 50):.2f} ms, p99 {pct(m.lat, 99):.2f} ms"
    if alt is not None and m.lat_alt:
        lat += f" ({alt}: p50 {pct(m.lat_alt, 50):.2f}, p99 {pct(m.lat_alt, 99):.2f} ms)"
    print(f"{lat}; {m.cmds} cmds, {m.per_agent_hz(N):.1f} Hz per agent")
    print(f"  lost: {m.lost if gaps else 'n/a'} by sequence gaps; "
          f"server sent {m.cmds_sent}, received {m.cmds_received}: {lost_sent} missing; "
          f"held at the end of the window {len(m.held)}")


def main() -> int:
    print(machine_header(("numpy", "eclipse-zenoh", "fastapi")))
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with covcon_server("--no-viser", "--zenoh-listen", endpoint) as (proc, base):
        s = zenoh.open(session_config(connect=[endpoint], mode="client"))
        # A B B A: a machine whose other load drifts slows both alike
        j1 = _load(proc, base, s, json_fleet("json1", N), SECONDS)
        r1 = _load(proc, base, s, rmw_zenoh_fleet("rmwz1", N), SECONDS)
        r2 = _load(proc, base, s, rmw_zenoh_fleet("rmwz2", N), SECONDS)
        j2 = _load(proc, base, s, json_fleet("json2", N), SECONDS)
        dd = _load(proc, base, s, ros2dds_fleet("dds", N), SECONDS_DDS)
        s.close()
    js, rz = merge([j1, j2]), merge([r1, r2])
    print(f"\n{N} agents x 50 Hz poses, one server; windows in the order JSON, rmw_zenoh, "
          f"rmw_zenoh, JSON ({SECONDS:g} s each), ros2dds ({SECONDS_DDS:g} s); server CPU "
          f"per window {j1.cpu:.2f}, {r1.cpu:.2f}, {r2.cpu:.2f}, {j2.cpu:.2f}, {dd.cpu:.2f}")
    _print("(a) JSON keys (bench.zenoh's load), both windows: latency from the cmd's t", js)
    _print("(b) ROS 2 rmw_zenoh, twist_stamped, both windows: latency from the TwistStamped "
           "header stamp", rz, alt="from the attachment's source timestamp")
    _print("(c) ROS 2 ros2dds, twist_stamped: latency from the header stamp (no sequence "
           "numbers: lost only by the server's count)", dd, gaps=False)
    ratio, ratio_dds = rz.cpu / max(js.cpu, 1e-9), dd.cpu / max(js.cpu, 1e-9)
    p99 = pct(rz.lat, 99)
    print(f"\nROS (rmw_zenoh) CPU / JSON CPU {ratio:.2f} (target <= 1.5); ros2dds / JSON "
          f"{ratio_dds:.2f}")
    print(f"ROS cmd p99 {p99:.2f} ms (target <= 10; ros2dds {pct(dd.lat, 99):.2f} ms, "
          f"JSON {pct(js.lat, 99):.2f} ms)")
    print(f"load average after: {os.getloadavg()[0]:.2f}")

    def none_lost(m: Measured, gaps: bool = True) -> bool:
        return (m.cmds > 0 and (m.lost == 0 or not gaps)
                and m.cmds_sent == m.cmds_received)

    def poses_in(m: Measured) -> bool:
        return m.accepted == m.poses_sent and m.rejected == 0

    report([
        ("rmw_zenoh: server CPU <= 1.5x the JSON load's", ratio <= 1.5),
        ("rmw_zenoh: cmd p99 <= 10 ms (header stamp -> arrival)", p99 <= 10.0),
        ("rmw_zenoh: no cmd lost (attachment sequence numbers; server sent = received)",
         none_lost(rz)),
        ("rmw_zenoh: every pose sent accepted (poses go DROP: a congested link may drop)",
         poses_in(rz)),
        ("rmw_zenoh: cmds >= 10 Hz per agent", rz.per_agent_hz(N) >= 10.0),
        ("ros2dds: server CPU <= 1.5x the JSON load's", ratio_dds <= 1.5),
        ("ros2dds: cmd p99 <= 10 ms", pct(dd.lat, 99) <= 10.0),
        ("ros2dds: no cmd lost (server sent = received)", none_lost(dd, gaps=False)),
        ("ros2dds: every pose accepted", poses_in(dd)),
        ("JSON: no cmd lost, every pose accepted", none_lost(js) and poses_in(js)),
    ])
    return 0


if __name__ == "__main__":
    run_main(main)
