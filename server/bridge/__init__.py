"""Vehicles on the wire: the Zenoh bridge of the live runs (``ZenohBridge``), its session
configuration, the generated key-space document (``covcon.server.bridge.doc``) and the
experimental ROS 2 pose bridge (``server.bridge.ros2``, needs the ``ros2`` extra)."""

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
