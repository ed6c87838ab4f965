"""Vehicles on the wire: the Zenoh bridge of the live runs (``ZenohBridge``), its session
configuration, the generated key-space document (``covcon.server.bridge.doc``) and the
ROS 2 side (``_ros2``: agents whose vehicles speak ROS 2 topics, docs/ros2.md)."""

from ._zenoh import (
    HOLD_BURST,
    HOLD_BURST_S,
    LEASE_MS,
    SKEW_TOLERANCE,
    ZenohBridge,
    endpoint_is_local,
    require_secure,
    session_config,
)

__all__ = ["HOLD_BURST", "HOLD_BURST_S", "LEASE_MS", "SKEW_TOLERANCE", "ZenohBridge",
           "endpoint_is_local", "require_secure", "session_config"]
