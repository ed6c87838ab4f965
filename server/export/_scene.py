"""Foxglove messages of a run: the 3D scene of one frame, the density / maps grids, the
map -> field transform and the events as logs.

Everything here is a pure function of its inputs (no store, no live run), so the export and
the live channel build the same messages. A scene frame is anything shaped like the replay
core's ``ReplayFrame`` (:class:`SceneFrame`): the state model of ``GET /state`` and each
agent's exact cell polygon, in the agents' order.

The scene is drawn in the ``field`` frame (the engine's: x, y in the plane, z up);
:func:`frame_transforms` places it in the lab's map frame (the run's ``frame`` spec).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any, Protocol

import mapbox_earcut as earcut
import numpy as np
import shapely
from foxglove import messages as M

from covcon import sim

from .. import _schemas as S
from ..ros2._frames import MapFrame

__all__ = ["FIELD_FRAME", "SceneFrame", "frame_transforms", "grid", "log_message",
           "scene_update"]

FIELD_FRAME = "field"
"""The frame the scene and the grids are drawn in (the engine's own)."""

#: one colour per agent, in turn (matplotlib's tab10)
_PALETTE = ((0.12, 0.47, 0.71), (1.0, 0.50, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16),
            (0.58, 0.40, 0.74), (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.50, 0.50, 0.50),
            (0.74, 0.74, 0.13), (0.09, 0.75, 0.81))

AGENT_RADIUS = 0.15  #: m, the sphere drawn for an agent without a body radius
CELL_Z = 0.0  #: m, the height the cells, fills and discs are drawn at


class SceneFrame(Protocol):
    """What a scene is drawn from (the replay core's ``ReplayFrame`` has these)."""

    @property
    def t(self) -> float: ...

    @property
    def state(self) -> S.StateOut: ...

    @property
    def cells(self) -> Sequence[np.ndarray]: ...


def _stamp(ns: int) -> M.Timestamp:
    return M.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def _color(i: int, a: float = 1.0) -> M.Color:
    r, g, b = _PALETTE[i % len(_PALETTE)]
    return M.Color(r=r, g=g, b=b, a=a)


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, yaw: float = 0.0) -> M.Pose:
    return M.Pose(position=M.Vector3(x=x, y=y, z=z),
                  orientation=M.Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw),
                                           w=math.cos(0.5 * yaw)))


def _points(xy: np.ndarray, z: float = CELL_Z) -> list[M.Point3]:
    return [M.Point3(x=float(x), y=float(y), z=z) for x, y in xy.tolist()]


FILL_TOLERANCE = 1e-3  #: a fill's ring is simplified to within this share of its size


def triangles(ring: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangles filling the simple polygon ``ring`` ``(K, 2)`` (a cell's outline as
    :func:`_simplified` leaves it): ``(points (P, 2), indices (T, 3))``, the points being
    ``ring`` itself (ear clipping, mapbox's earcut) where it is a valid polygon, otherwise
    the corners of a constrained Delaunay triangulation (shapely) of it made valid."""
    none = (np.zeros((0, 2)), np.zeros((0, 3), dtype=np.int64))
    if len(ring) < 3:
        return none
    poly = shapely.Polygon(ring)
    if poly.is_valid:
        xy = np.require(ring, dtype=np.float64, requirements=["C", "W"])  # (earcut's)
        idx = earcut.triangulate_float64(xy, np.array([len(xy)], dtype=np.uint32))
        return xy, idx.astype(np.int64).reshape(-1, 3)
    tris = shapely.get_parts(shapely.constrained_delaunay_triangles(shapely.make_valid(poly)))
    if len(tris) == 0:
        return none
    xy = shapely.get_coordinates(shapely.get_exterior_ring(tris)).reshape(len(tris), 4, 2)
    pts, inv = np.unique(xy[:, :3].reshape(-1, 2), axis=0, return_inverse=True)
    return pts, inv.reshape(-1, 3).astype(np.int64)


def _simplified(ring: np.ndarray) -> np.ndarray:
    """``ring`` ``(K, 2)`` with the vertices that lie within ``FILL_TOLERANCE`` of its size
    of the outline through the others left out (Douglas-Peucker: the rest are its own exact
    vertices; where that would not leave a simple ring, shapely's topology-preserving
    variant, and where that fails too the ring whole)."""
    if len(ring) <= 8:
        return ring
    tol = FILL_TOLERANCE * float(np.ptp(ring, axis=0).max())
    poly = shapely.Polygon(ring)
    for keep in (False, True):
        simple = shapely.simplify(poly, tol, preserve_topology=keep)
        if (not simple.is_empty and simple.geom_type == "Polygon"
                and (keep or simple.is_valid)):
            out = shapely.get_coordinates(simple.exterior)[:-1]
            if len(out) >= 3:
                return out
    return ring


class _Entities(list[M.SceneEntity]):
    """The entities of one update, with their ids (a ``SceneEntity`` does not show its
    own)."""

    def __init__(self, ts: M.Timestamp) -> None:
        super().__init__()
        self.ts = ts
        self.ids: set[str] = set()

    def add(self, eid: str, **kw: Any) -> None:
        self.ids.add(eid)
        self.append(M.SceneEntity(timestamp=self.ts, frame_id=FIELD_FRAME, id=eid, **kw))


def scene_update(frame: SceneFrame, stamp_ns: int, prefix: str = "",
                 previous: set[str] | None = None) -> tuple[M.SceneUpdate, set[str]]:
    """The scene of ``frame`` as one ``foxglove.SceneUpdate``, a full replacement: with
    ``previous`` None it deletes every entity of the topic first (``SceneEntityDeletion``
    ``All``), otherwise the ``previous`` ids no longer drawn (``MatchingId``: what the live
    channel sends, where several runs share the topic). Entities (ids ``prefix`` + ...):
    ``agent/<id>`` (a sphere at the agent and its label), ``cell/<id>`` (the exact outline
    and a translucent fill), ``centroid/<id>`` (a small cube and a line from the agent),
    ``disc/<id>`` (the uncertainty disc, when its radius is > 0) and ``peak/<k>`` (the
    density's peaks: a ring at one sigma). Returns the update and the ids it drew."""
    ts = _stamp(stamp_ns)
    st = frame.state
    ents = _Entities(ts)
    for i, (a, ring) in enumerate(zip(st.agents, frame.cells, strict=False)):
        _cell(ents, prefix, i, a, np.asarray(ring, dtype=float))
    for i, a in enumerate(st.agents):
        _agent(ents, prefix, i, a)
    peaks: list[Any] = list(st.peaks)  # sim.PeakSpec's fields (S.PeakOut)
    for k, pk in enumerate(peaks):
        ring = _circle(pk.mean[0], pk.mean[1], pk.sigma)
        ents.add(f"{prefix}peak/{k}", metadata=[
            M.KeyValuePair(key="sigma", value=f"{pk.sigma:g}"),
            M.KeyValuePair(key="weight", value=f"{pk.weight:g}")],
            lines=[M.LinePrimitive(type=M.LinePrimitiveLineType.LineLoop, thickness=0.04,
                                   points=_points(ring, 0.02),
                                   color=M.Color(r=0.9, g=0.1, b=0.1, a=0.9))],
            spheres=[M.SpherePrimitive(pose=_pose(pk.mean[0], pk.mean[1], 0.02),
                                       size=M.Vector3(x=0.12, y=0.12, z=0.12),
                                       color=M.Color(r=0.9, g=0.1, b=0.1, a=1.0))])
    ids = ents.ids
    if previous is None:
        dels = [M.SceneEntityDeletion(timestamp=ts, type=M.SceneEntityDeletionType.All)]
    else:
        dels = [M.SceneEntityDeletion(timestamp=ts, type=M.SceneEntityDeletionType.MatchingId,
                                      id=eid) for eid in sorted(previous - ids)]
    return M.SceneUpdate(deletions=dels, entities=ents), ids


def _cell(ents: _Entities, prefix: str, i: int, a: S.AgentOut, ring: np.ndarray) -> None:
    if len(ring) < 3:
        return
    ring = np.require(_simplified(ring), dtype=np.float64, requirements=["C", "W"])
    outline = _points(ring, 0.01)
    fill_xy, tris = triangles(ring)
    fill = outline if fill_xy is ring else _points(fill_xy, 0.01)
    ents.add(
        f"{prefix}cell/{a.id}", metadata=[M.KeyValuePair(key="mass", value=f"{a.mass:g}")],
        lines=[M.LinePrimitive(type=M.LinePrimitiveLineType.LineLoop, thickness=0.03,
                               points=outline, color=_color(i))],
        triangles=[M.TriangleListPrimitive(points=fill, indices=tris.ravel().tolist(),
                                           color=_color(i, 0.18))])


def _agent(ents: _Entities, prefix: str, i: int, a: S.AgentOut) -> None:
    r = a.body_radius if a.body_radius > 0 else AGENT_RADIUS
    (x, y), (cx, cy) = a.p, a.centroid
    meta = [M.KeyValuePair(key=k, value=str(v)) for k, v in
            (("mode", a.mode), ("source", a.source), ("model", a.model),
             ("health", f"{a.health:g}"))]
    ents.add(
        f"{prefix}agent/{a.id}", metadata=meta,
        spheres=[M.SpherePrimitive(pose=_pose(x, y, a.z, a.yaw),
                                   size=M.Vector3(x=2 * r, y=2 * r, z=2 * r),
                                   color=_color(i))],
        arrows=[M.ArrowPrimitive(pose=_pose(x, y, a.z, a.yaw), shaft_length=2 * r,
                                 shaft_diameter=0.3 * r, head_length=0.8 * r,
                                 head_diameter=0.8 * r, color=_color(i))],
        texts=[M.TextPrimitive(pose=_pose(x, y, a.z + 2 * r), billboard=True, font_size=14,
                               scale_invariant=True, color=M.Color(r=1, g=1, b=1, a=1),
                               text=a.id)])
    ents.add(
        f"{prefix}centroid/{a.id}",
        cubes=[M.CubePrimitive(pose=_pose(cx, cy, 0.02), size=M.Vector3(x=0.1, y=0.1, z=0.02),
                               color=_color(i))],
        lines=[M.LinePrimitive(type=M.LinePrimitiveLineType.LineStrip, thickness=0.02,
                               points=[M.Point3(x=x, y=y, z=0.02),
                                       M.Point3(x=cx, y=cy, z=0.02)],
                               color=_color(i, 0.8))])
    if a.uncertainty > 0 and math.isfinite(a.uncertainty):
        d = 2 * a.uncertainty
        ents.add(
            f"{prefix}disc/{a.id}",
            cylinders=[M.CylinderPrimitive(pose=_pose(x, y, 0.005),
                                           size=M.Vector3(x=d, y=d, z=0.01), bottom_scale=1,
                                           top_scale=1, color=_color(i, 0.25))])


def _circle(x: float, y: float, r: float, n: int = 48) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([x + r * np.cos(a), y + r * np.sin(a)])


def grid(values: np.ndarray, extent: Sequence[float], stamp_ns: int,
         name: str = "value") -> M.Grid:
    """A ``foxglove.Grid`` in the field frame of ``values`` ``(ny, nx)`` (row 0 at y0, as
    ``GET /density`` and ``GET /maps``) over ``extent`` ``(x0, y0, x1, y1)`` m: one float32
    field ``name`` per cell (NaN outside the field), rows along y from the origin corner."""
    v = np.ascontiguousarray(values, dtype=np.float32)
    ny, nx = v.shape
    x0, y0, x1, y1 = (float(e) for e in extent)
    return M.Grid(timestamp=_stamp(stamp_ns), frame_id=FIELD_FRAME, pose=_pose(x0, y0),
                  column_count=nx, cell_size=M.Vector2(x=(x1 - x0) / nx, y=(y1 - y0) / ny),
                  row_stride=4 * nx, cell_stride=4,
                  fields=[M.PackedElementField(name=name, offset=0,
                                               type=M.PackedElementFieldNumericType.Float32)],
                  data=v.tobytes())


def frame_transforms(spec: sim.FrameSpec, stamp_ns: int) -> M.FrameTransforms:
    """``foxglove.FrameTransforms``: the map frame (``spec.frame_id``) to the field, as
    ``sim.FrameSpec`` places it (an NED map's field has its z down: the field is rotated
    half a turn about the ENU/NED diagonal, as :class:`MapFrame` converts)."""
    mf = MapFrame.from_spec(spec)
    x, y, z, _ = mf.to_map(0.0, 0.0, 0.0, 0.0)
    h = 0.5 * mf.heading
    qx, qy, qz, qw = 0.0, 0.0, math.sin(h), math.cos(h)  # ENU map: the field's heading
    if spec.convention == "ned":  # ENU -> NED: a half turn about (1, 1, 0) / sqrt 2
        s = math.sqrt(0.5)
        ax, ay, az, aw = s, s, 0.0, 0.0  # q_ned_enu, then the field's ENU rotation
        qx, qy, qz, qw = (aw * qx + ax * qw + ay * qz - az * qy,
                          aw * qy - ax * qz + ay * qw + az * qx,
                          aw * qz + ax * qy - ay * qx + az * qw,
                          aw * qw - ax * qx - ay * qy - az * qz)
    tf = M.FrameTransform(timestamp=_stamp(stamp_ns), parent_frame_id=spec.frame_id,
                          child_frame_id=FIELD_FRAME, translation=M.Vector3(x=x, y=y, z=z),
                          rotation=M.Quaternion(x=qx, y=qy, z=qz, w=qw))
    return M.FrameTransforms(transforms=[tf])


_WARN = {"hold", "link_lost", "pause", "stop", "faulty"}
_ERROR = {"error", "died", "failed", "fault"}


def log_message(event: dict[str, Any] | S.EventOut, stamp_ns: int, fleet: str) -> M.Log:
    """One stored event (``GET /events``' row) as a ``foxglove.Log``: ``name`` the fleet
    and the event's source, ``message`` its kind and body; errors (the engine failed)
    are ``Error``, holds, link losses, faults, pauses and stops ``Warning``, the rest
    (operator edits, starts, steps) ``Info``."""
    ev = event.model_dump() if isinstance(event, S.EventOut) else event
    kind, body = str(ev["kind"]), ev.get("body") or {}
    fault = kind == "agent" and (body.get("faulty") or body.get("health") == 0)
    level = (M.LogLevel.Error if kind in _ERROR else
             M.LogLevel.Warning if kind in _WARN or fault else M.LogLevel.Info)
    text = f"{kind} {json.dumps(body, separators=(',', ':'))}" if body else kind
    return M.Log(timestamp=_stamp(stamp_ns), level=level, message=text,
                 name=f"{fleet}/{ev['source']}", file="", line=int(ev.get("seq") or 0))
