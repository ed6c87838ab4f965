"""Experimental ROS 2 bridge: ``geometry_msgs/msg/PoseStamped`` over Zenoh, rmw_zenoh style.

rmw_zenoh maps a topic to the key ``<domain_id>/<topic without leading slash>/<DDS type
name>/<type hash>`` and carries CDR bytes (little-endian, with the 4-byte encapsulation
header). :func:`encode_pose` / :func:`decode_pose` do the CDR with ``rosbags``; the
:class:`Ros2PoseBridge` republishes CovCon poses as PoseStamped and accepts PoseStamped as
CovCon poses.

Not tested against a real ROS 2 system: the type hash (``RIHS01_...``, which differs per
ROS distribution; pass the one ``ros2 topic info -v`` prints), rmw_zenoh's attachment
(sequence number, source timestamp, GID; we send none) and its liveliness graph tokens
(we declare none, so ``ros2 topic list`` will not show the bridge). Only the CDR round trip
and the key naming are covered by tests.
"""

from __future__ import annotations

import json
import math
import time
from typing import Any

from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.stores.ros2_humble import geometry_msgs__msg__PoseStamped as PoseStamped

__all__ = ["POSE_TYPE", "Ros2PoseBridge", "decode_pose", "encode_pose", "topic_key"]

POSE_TYPE = "geometry_msgs/msg/PoseStamped"
_TS = get_typestore(Stores.ROS2_HUMBLE)


def dds_type_name(msgtype: str) -> str:
    """``geometry_msgs/msg/PoseStamped`` -> ``geometry_msgs::msg::dds_::PoseStamped_``."""
    pkg, kind, name = msgtype.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def topic_key(topic: str, domain_id: int = 0, msgtype: str = POSE_TYPE,
              type_hash: str = "*") -> str:
    """rmw_zenoh's data key of a topic; ``type_hash="*"`` matches any (for subscribing)."""
    if not topic.startswith("/"):
        raise ValueError("a ROS 2 topic name is fully qualified: it starts with '/'")
    return f"{domain_id}/{topic.strip('/')}/{dds_type_name(msgtype)}/{type_hash}"


def encode_pose(x: float, y: float, z: float, yaw: float, t: float,
                frame_id: str = "map") -> bytes:
    """CDR bytes of a PoseStamped (orientation: yaw about z)."""
    M = _TS.types
    sec = math.floor(t)
    msg = M[POSE_TYPE](
        header=M["std_msgs/msg/Header"](
            stamp=M["builtin_interfaces/msg/Time"](sec=int(sec), nanosec=int((t - sec) * 1e9)),
            frame_id=frame_id),
        pose=M["geometry_msgs/msg/Pose"](
            position=M["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=float(z)),
            orientation=M["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=math.sin(yaw / 2.0), w=math.cos(yaw / 2.0))))
    return bytes(_TS.serialize_cdr(msg, POSE_TYPE))


def decode_pose(data: bytes) -> dict[str, Any]:
    """A PoseStamped's CDR bytes as a CovCon pose body (without ``seq``)."""
    msg = _TS.deserialize_cdr(data, POSE_TYPE)
    if not isinstance(msg, PoseStamped):  # the typestore's class for POSE_TYPE
        raise TypeError(f"expected a {POSE_TYPE}, got {type(msg).__name__}")
    p, q = msg.pose.position, msg.pose.orientation
    yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
    return {"t": msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9,
            "p": [p.x, p.y, p.z], "yaw": yaw, "frame_id": msg.header.frame_id}


class Ros2PoseBridge:
    """Within one Zenoh session: ROS 2 ``<ns>/<id>/pose`` PoseStamped -> CovCon ``pose``
    of agent ``<id>`` of ``fleet`` (and CovCon poses -> ROS 2, for RViz-style viewers)."""

    def __init__(self, session: Any, fleet: str, ids: list[str], *, namespace: str = "/covcon",
                 domain_id: int = 0, type_hash: str = "TypeHashNotSupported") -> None:
        self.session, self.fleet = session, fleet
        self._seq: dict[str, int] = {}
        self._subs = []
        self._pubs = {}
        for aid in ids:
            topic = f"{namespace.rstrip('/')}/{aid}/pose"
            self._subs.append(session.declare_subscriber(
                topic_key(topic + "_in", domain_id), lambda s, aid=aid: self._from_ros(aid, s)))
            self._pubs[aid] = session.declare_publisher(
                topic_key(topic, domain_id, type_hash=type_hash))
            self._subs.append(session.declare_subscriber(
                f"covcon/{fleet}/agents/{aid}/pose", lambda s, aid=aid: self._to_ros(aid, s)))

    def _from_ros(self, aid: str, sample: Any) -> None:
        try:
            body = decode_pose(sample.payload.to_bytes())
        except Exception:  # not a PoseStamped: the console would reject it anyway
            return
        body.pop("frame_id")
        seq = self._seq.get(aid, -1) + 1
        self._seq[aid] = seq
        self.session.put(f"covcon/{self.fleet}/agents/{aid}/pose",
                         json.dumps({"seq": seq, **body}))

    def _to_ros(self, aid: str, sample: Any) -> None:
        try:
            m = json.loads(sample.payload.to_bytes())
            x, y, z = m["p"][:3]
            data = encode_pose(x, y, z, m.get("yaw", 0.0), m.get("t", time.time()))
        except (ValueError, KeyError, TypeError):
            return
        self._pubs[aid].put(data)

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        for p in self._pubs.values():
            p.undeclare()
