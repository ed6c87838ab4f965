"""ROS 2 side of the export: ``geometry_msgs/msg/PoseStamped`` in CDR, many at once, and the
``ros2msg`` schema text MCAP files carry for a ROS 2 type.

The encoding is :mod:`server.ros2._msgs`' own (``encode``), laid out here for whole arrays
of poses with one numpy record per message: a PoseStamped's layout is fixed once its
``frame_id`` is known (the stamp, the string, padding to 8, seven float64).
:func:`pose_stamped_batch` is checked against ``_msgs.encode`` in the tests.
"""

from __future__ import annotations

import numpy as np

from ..ros2 import _msgs

__all__ = ["POSE_STAMPED", "pose_stamped_batch", "ros2msg_schema"]

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"

_RULE = "=" * 80


def ros2msg_schema(name: str) -> bytes:
    """The ``ros2msg`` schema of the type ``name`` as rosbag2 writes it into MCAP: the
    type's ``.msg`` text, then for each type it uses (depth first, each once) a line of
    80 ``=``, ``MSG: pkg/Type`` and that type's text."""
    reg = _msgs.registry()
    top = reg.get(name)
    parts = [_msg_text(top.name)]
    seen = {top.name}
    order: list[str] = []

    def visit(type_name: str) -> None:
        for f in reg.get(type_name).fields:
            base = f.type.base
            if f.type.is_nested and base not in seen:
                seen.add(base)
                order.append(base)
                visit(base)

    visit(top.name)
    for dep in order:
        pkg, _, short = dep.split("/")
        parts.append(f"{_RULE}\nMSG: {pkg}/{short}\n{_msg_text(dep)}")
    return "\n".join(p.rstrip("\n") + "\n" for p in parts).encode()


def _msg_text(name: str) -> str:
    pkg, _, short = name.split("/")
    return (_msgs.MSG_DIR / pkg / f"{short}.msg").read_text(encoding="utf-8")


def _layout(frame_id: str) -> tuple[np.dtype, bytes]:
    """The numpy record of one PoseStamped with this ``frame_id``, and the bytes of the
    string (length, UTF-8, NUL) and padding that sit between the stamp and the pose."""
    raw = frame_id.encode() + b"\x00"
    text = np.uint32(len(raw)).tobytes() + raw
    body_off = 4 + 8 + len(text)  # encapsulation header, stamp, string
    pad = (-(body_off - 4)) % 8  # aligned from the first byte after the header
    pose_off = body_off + pad
    dt = np.dtype({"names": ["enc", "sec", "nsec", "text", "pose"],
                   "formats": ["V4", "<i4", "<u4", f"V{len(text) + pad}", ("<f8", 7)],
                   "offsets": [0, 4, 8, 12, pose_off], "itemsize": pose_off + 56})
    return dt, text + b"\x00" * pad


def pose_stamped_batch(stamp_ns: np.ndarray, xyz: np.ndarray, quat: np.ndarray,
                       frame_id: str) -> tuple[bytes, int]:
    """CDR (little-endian) PoseStamped messages, one per row: ``stamp_ns`` ``(M,)`` int64
    ns since the epoch, ``xyz`` ``(M, 3)`` m, ``quat`` ``(M, 4)`` x, y, z, w. Returns the
    messages back to back and the size of each (all the same)."""
    dt, text = _layout(frame_id)
    rec = np.zeros(len(stamp_ns), dtype=dt)
    rec["enc"] = np.void(_msgs.CDR_LE)
    stamp = np.asarray(stamp_ns, dtype=np.int64)
    rec["sec"] = stamp // 1_000_000_000
    rec["nsec"] = stamp % 1_000_000_000
    rec["text"] = np.void(text)
    rec["pose"][:, :3] = xyz
    rec["pose"][:, 3:] = quat
    return rec.tobytes(), dt.itemsize
