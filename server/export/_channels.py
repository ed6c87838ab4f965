"""The channels of a CovCon recording or live feed, on one ``foxglove.Context``.

Topics (docs/foxglove.md):

- ``/<fleet>/<id>/pose``: ``geometry_msgs/msg/PoseStamped`` (``ros2msg`` schema, CDR), in
  the map frame, one channel per agent;
- ``/covcon/scene``: ``foxglove.SceneUpdate``; ``/covcon/density`` and ``/covcon/maps``:
  ``foxglove.Grid``; ``/covcon/tf``: ``foxglove.FrameTransforms``; ``/covcon/log``:
  ``foxglove.Log`` (protobuf);
- ``/covcon/metrics``: JSON with a JSON schema;
- ``/<fleet>/<id>/cmd``: the commands the console sent an external agent (the Zenoh wire
  model ``ZCmd`` as JSON, schema ``covcon.Cmd``), one channel per agent.

Channels are made on the context given (never the SDK's global one), so an export and the
live server never see each other's messages.
"""

from __future__ import annotations

import json
from collections.abc import Iterable

import foxglove
from foxglove import channels as FC
from foxglove._foxglove_py import BaseChannel
from foxglove.messages import SceneUpdate

from .. import _schemas as S
from ._ros2 import POSE_STAMPED, ros2msg_schema

__all__ = ["CMD_SCHEMA", "METRICS_SCHEMA", "Channels", "cmd_topic", "pose_topic"]

SCENE, DENSITY, MAPS, TF, LOG, METRICS = ("/covcon/scene", "/covcon/density", "/covcon/maps",
                                          "/covcon/tf", "/covcon/log", "/covcon/metrics")

#: rosbag2's QoS of a recorded topic (reliable, volatile, keep last 10), as its MCAP
#: storage writes it into the channel metadata
QOS = ("- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n    sec: "
       "2147483647\n    nsec: 4294967295\n  lifespan:\n    sec: 2147483647\n    nsec: "
       "4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 2147483647\n"
       "    nsec: 4294967295\n  avoid_ros_namespace_conventions: false")


def pose_topic(fleet: str, agent: str) -> str:
    """The ROS 2 topic of an agent's pose."""
    return f"/{fleet}/{agent}/pose"


def cmd_topic(fleet: str, agent: str) -> str:
    """The topic of the commands sent to an external agent."""
    return f"/{fleet}/{agent}/cmd"


#: the JSON schema of a command: the wire model the bridge sent (``server._schemas.ZCmd``)
CMD_SCHEMA = json.dumps({**S.ZCmd.model_json_schema(), "title": "covcon.Cmd"}).encode()


def METRICS_SCHEMA(names: Iterable[str]) -> bytes:  # noqa: N802 - a schema, named as one
    """The JSON schema of ``/covcon/metrics``: ``step``, ``t`` and each metric (null where
    the engine had no finite value)."""
    props: dict[str, object] = {"step": {"type": "integer"}, "t": {"type": "number"}}
    props.update({n: {"type": ["number", "null"]} for n in names if n not in props})
    return json.dumps({"title": "covcon.Metrics", "type": "object", "properties": props}
                      ).encode()


class Channels:
    """The channels on ``ctx``; ``ros2_only``: the pose channels alone (a rosbag2 bag)."""

    def __init__(self, ctx: foxglove.Context, ros2_only: bool = False) -> None:
        self.ctx = ctx
        self.ros2_only = ros2_only
        self.poses: dict[str, BaseChannel] = {}
        self.cmds: dict[str, BaseChannel] = {}
        self._pose_schema = foxglove.Schema(name=POSE_STAMPED, encoding="ros2msg",
                                            data=ros2msg_schema(POSE_STAMPED))
        self.scene: BaseChannel | None = None
        self.density = self.maps = self.tf = self.log = None
        self.metrics: BaseChannel | None = None
        if not ros2_only:
            # bytes: a scene is encoded where its frame is made (an export's workers)
            self.scene = ctx._create_channel(SCENE, message_encoding="protobuf",
                                             schema=SceneUpdate.get_schema())
            self.density = FC.GridChannel(DENSITY, context=ctx)
            self.maps = FC.GridChannel(MAPS, context=ctx)
            self.tf = FC.FrameTransformsChannel(TF, context=ctx)
            self.log = FC.LogChannel(LOG, context=ctx)

    def pose(self, topic: str) -> BaseChannel:
        """The pose channel of ``topic`` (made on first use)."""
        ch = self.poses.get(topic)
        if ch is None:
            ch = self.poses[topic] = self.ctx._create_channel(
                topic, message_encoding="cdr", schema=self._pose_schema,
                metadata={"offered_qos_profiles": QOS})
        return ch

    def cmd(self, topic: str) -> BaseChannel:
        """The command channel of ``topic`` (made on first use)."""
        ch = self.cmds.get(topic)
        if ch is None:
            ch = self.cmds[topic] = self.ctx._create_channel(
                topic, message_encoding="json",
                schema=foxglove.Schema(name="covcon.Cmd", encoding="jsonschema",
                                       data=CMD_SCHEMA))
        return ch

    def metrics_channel(self, names: Iterable[str]) -> BaseChannel | None:
        """``/covcon/metrics`` (made on first use, its schema from the metric names)."""
        if self.metrics is None and not self.ros2_only:
            self.metrics = self.ctx._create_channel(
                METRICS, message_encoding="json",
                schema=foxglove.Schema(name="covcon.Metrics", encoding="jsonschema",
                                       data=METRICS_SCHEMA(names)))
        return self.metrics

    def close(self) -> None:
        for ch in [*self.poses.values(), *self.cmds.values(), self.scene, self.density,
                   self.maps, self.tf, self.log, self.metrics]:
            if ch is not None:
                ch.close()
