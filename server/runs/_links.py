"""What each agent's link to its vehicle carries: the counters the Zenoh bridge keeps per
agent, and the links as the wire state shows them (``AgentLinkOut``)."""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from covcon import sim

__all__ = ["LinkStats", "links_out"]


@dataclass
class LinkStats:
    """What one agent's link to its vehicle has carried (counted by the Zenoh bridge)."""

    pose_topic: str | None = None  #: ROS topic or CovCon key poses come on
    cmd_topics: tuple[str, ...] = ()  #: ... and commands go on
    accepted: int = 0
    rejected: int = 0
    sent: int = 0
    last_recv: float | None = None  #: unix s of the newest accepted pose
    last_t: float | None = None  #: its sender time, s


def links_out(params: sim.Params, ros2: Mapping[str, sim.Ros2LinkSpec],
              stats: Mapping[str, LinkStats]) -> dict[str, dict[str, Any]]:
    """Each agent's link as ``AgentLinkOut`` fields: simulated, a CovCon Zenoh link or a
    ROS 2 one (``ros2``: the agents' links), with the counters of external ones."""
    now = time.time()
    out: dict[str, dict[str, Any]] = {}
    for a in params.agents:
        st = stats.get(a.id)
        link = ros2.get(a.id) if a.external else None
        body: dict[str, Any] = {
            "kind": "ros2" if link is not None else "zenoh" if a.external else "simulated"}
        if link is not None:
            body.update(dialect=link.dialect, profile=link.profile, namespace=link.namespace)
        if st is not None and a.external:
            body.update(pose_topic=st.pose_topic, cmd_topics=list(st.cmd_topics),
                        accepted=st.accepted, rejected=st.rejected, sent=st.sent,
                        age=None if st.last_t is None else max(0.0, now - st.last_t))
        out[a.id] = body
    return out
