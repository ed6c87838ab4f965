"""zenoh-bridge-ros2dds's wire conventions (eclipse-zenoh/zenoh-plugin-ros2dds).

The bridge sits next to a robot's DDS graph and routes each ROS topic to one Zenoh key:

- **Key**: the topic's fully qualified name without its leading slash, ``/cf1/pose`` ->
  ``cf1/pose``; no domain id, type name or type hash in the key (the bridge's DDS domain is its
  ``domain`` option, the type travels in its admin space).
- **namespace**: the bridge's optional ``namespace`` option (default ``/``) "is added to all
  discovered interfaces when routed to Zenoh (i.e. a "cmd_vel" topic in the robot will be
  seen as "namespace/cmd_vel" outside the robot). Note that this also applies to topics with
  absolute path such as "/rosout", "/tf" and "/tf_static"" (its ``DEFAULT_CONFIG.json5``): with
  ``namespace: "/bot1"``, ``/cf1/pose`` is ``bot1/cf1/pose``.
- **Payload**: the DDS sample as is: CDR with its 4-byte encapsulation header
  (``00 01 00 00`` little-endian), and no attachment.
"""

from __future__ import annotations

from typing import Final

__all__ = ["CDR_LE_HEADER", "data_key", "split_key"]

#: The encapsulation header of a little-endian plain CDR sample (what ROS 2 writes).
CDR_LE_HEADER: Final = b"\x00\x01\x00\x00"


def _check_name(what: str, name: str) -> str:
    if not name.startswith("/") or "//" in name or (name != "/" and name.endswith("/")):
        raise ValueError(f"{what} must be a fully qualified ROS name: {name!r}")
    if any(c in name for c in "*$?#%"):
        raise ValueError(f"{what} with a character Zenoh keys reserve: {name!r}")
    return name


def data_key(topic: str, bridge_namespace: str | None = None) -> str:
    """The Zenoh key zenoh-bridge-ros2dds routes ``topic`` to: ``/cf1/pose`` -> ``cf1/pose``;
    with the bridge's ``namespace`` option ``/bot1`` (or ``bot1``) -> ``bot1/cf1/pose``.
    ``None``, ``""`` and ``/`` are the bridge's default (no prefix)."""
    _check_name("topic", topic)
    if topic == "/":
        raise ValueError("topic '/' has no name")
    ns = bridge_namespace or "/"
    if not ns.startswith("/"):
        ns = "/" + ns
    ns = _check_name("bridge namespace", ns.rstrip("/") or "/")
    return (ns.rstrip("/") + topic)[1:]


def split_key(key: str, bridge_namespace: str | None = None) -> str:
    """The inverse of :func:`data_key`: the ROS topic a bridge key stands for (the bridge's
    namespace removed). A key outside that namespace raises ``ValueError``."""
    prefix = data_key("/x", bridge_namespace)[:-1]  # "" or "bot1/"
    if not key or key.startswith("/") or not key.startswith(prefix) or key == prefix:
        raise ValueError(f"key {key!r} is not under bridge namespace {bridge_namespace!r}")
    return "/" + key[len(prefix):]
