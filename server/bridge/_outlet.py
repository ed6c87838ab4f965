"""What the bridge's two links (CovCon's JSON keys, ROS 2 topics) share: a vehicle's accepted
pose, and the outlet its commands go to."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from covcon import sim

    from .. import _schemas as S
    from ..runs import LiveRun


@dataclass
class PoseSample:
    """The newest accepted pose of one agent, in the field frame."""

    seq: int
    t: float  #: sender clock, unix s (never ahead of ``recv``)
    recv: float  #: our clock at arrival, unix s
    p: tuple[float, float, float]  #: m
    yaw: float  #: rad
    v: tuple[float, float] | None  #: m/s
    skew: bool  #: the sender's clock was ahead of ours
    session: str | None  #: the sender's session (zid or publisher gid), when known


class Outlet:
    """Where one agent's commands go. ``key`` says what it talks to (None: CovCon's JSON
    cmd key): when the agent's link changes a new outlet takes over and the old one gets its
    final holds. ``topics``: the keys or ROS topics it sends on; ``pose_topic``: where its
    vehicle's poses come from (None: the JSON pose key)."""

    key: Any = None
    topics: tuple[str, ...] = ()
    pose_topic: str | None = None

    def send(self, cmd: S.ZCmd, pose: PoseSample | None, agent: sim.AgentParams,
             run: LiveRun, last: bool) -> int:
        """Send ``cmd`` (``last``: the final hold before the outlet closes) given the
        vehicle's newest pose; the number of samples put (0: not due yet)."""
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError
