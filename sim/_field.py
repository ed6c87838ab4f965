"""The mission area: a convex polygon with optional polygon obstacles removed from it.

Bodies (docs/model.md A12): an agent of body radius r is a disc, so its centre must keep r
from every obstacle. :meth:`Field.obstacle_distances` gives the distances a body's clearance is
measured from and :meth:`Field.free_points` the configuration space of such a body (the free
area minus the obstacles inflated by r and a margin), where chapter 5's navigation function puts
its goal.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np
import shapely
from shapely.geometry import Polygon

__all__ = ["Field"]

Vertices = tuple[tuple[float, float], ...]

#: segments per quarter circle of an inflated obstacle's rounded corners: the chords lie
#: inside the true offset curve by at most c (1 - cos(pi / 128)), 0.03 % of the inflation c
_QUAD_SEGS = 32


def _as_vertices(points: object, what: str) -> Vertices:
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what}: vertices must be a sequence of (x, y) numbers") from exc
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"{what}: vertices must have shape (V, 2), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what}: vertices contain NaN or infinity")
    if len(arr) > 1 and np.array_equal(arr[0], arr[-1]):
        arr = arr[:-1]  # accept an explicitly closed ring
    if len(arr) < 3:
        raise ValueError(f"{what}: a polygon needs at least 3 distinct vertices, got {len(arr)}")
    return tuple((float(x), float(y)) for x, y in arr)


def _signed_area(v: np.ndarray) -> float:
    x, y = v[:, 0], v[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _ccw(v: Vertices) -> Vertices:
    """Counter-clockwise, starting at the lowest (x, y) vertex, so equal rings compare equal."""
    v = v if _signed_area(np.asarray(v)) > 0 else v[::-1]
    k = min(range(len(v)), key=v.__getitem__)
    return v[k:] + v[:k]


@dataclass(frozen=True)
class Field:
    """A convex polygonal field with polygon obstacles removed from it.

    Parameters
    ----------
    polygon:
        Outer boundary vertices ``(V, 2)`` in metres, either orientation (stored
        counter-clockwise). Must be convex, simple, with at least 3 vertices.
    obstacles:
        Obstacle polygons ``[(V_k, 2), ...]`` in metres, each simple (not necessarily
        convex), strictly inside the field and pairwise disjoint. They carry no density
        and no agent may stand inside one.

    The value is immutable and hashable, so caches keyed on a field are safe.
    """

    polygon: Vertices
    obstacles: tuple[Vertices, ...] = field(default=())

    def __post_init__(self) -> None:
        raw = _as_vertices(self.polygon, "field polygon")
        v = np.asarray(raw)
        sv = np.linalg.svd(v - v.mean(axis=0), compute_uv=False)
        if sv[1] <= 1e-12 * sv[0]:
            raise ValueError("field polygon: zero area (degenerate or collinear vertices)")
        if not Polygon(v).is_valid:
            raise ValueError("field polygon: self-intersecting boundary")
        outer = _ccw(raw)
        v = np.asarray(outer)
        # Convexity: every turn has the same sign (collinear vertices allowed).
        e = np.roll(v, -1, axis=0) - v
        cross = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
        scale = float(np.max(np.hypot(e[:, 0], e[:, 1]))) ** 2
        if np.any(cross < -1e-12 * scale):
            raise ValueError("field polygon: the outer boundary must be convex")
        object.__setattr__(self, "polygon", outer)

        outer_poly = Polygon(v)
        obstacles: list[Vertices] = []
        for k, ob in enumerate(self.obstacles):
            ov = _ccw(_as_vertices(ob, f"obstacle {k}"))
            p = Polygon(ov)
            if not p.is_valid or p.area <= 0:
                raise ValueError(f"obstacle {k}: self-intersecting or zero-area polygon")
            if not outer_poly.contains(p):
                raise ValueError(f"obstacle {k}: must lie inside the field")
            for j, other in enumerate(obstacles):
                if Polygon(other).intersects(p):
                    raise ValueError(f"obstacle {k}: overlaps obstacle {j}")
            obstacles.append(ov)
        object.__setattr__(self, "obstacles", tuple(obstacles))

    @classmethod
    def rectangle(cls, x0: float, y0: float, x1: float, y1: float,
                  obstacles: tuple | list = ()) -> Field:
        """Axis-aligned rectangle ``[x0, x1] x [y0, y1]`` (metres)."""
        vals = np.array([x0, y0, x1, y1], dtype=np.float64)
        if not np.all(np.isfinite(vals)):
            raise ValueError("field rectangle: bounds contain NaN or infinity")
        if not (x1 > x0 and y1 > y0):
            raise ValueError("field rectangle: need x1 > x0 and y1 > y0")
        return cls(polygon=((x0, y0), (x1, y0), (x1, y1), (x0, y1)), obstacles=tuple(obstacles))

    # --- geometry -------------------------------------------------------------
    @property
    def vertices(self) -> np.ndarray:
        """Outer boundary ``(V, 2)``, counter-clockwise (a fresh array)."""
        return np.array(self.polygon, dtype=np.float64)

    @property
    def obstacle_vertices(self) -> list[np.ndarray]:
        """Obstacle polygons ``[(V_k, 2)]``, counter-clockwise (fresh arrays)."""
        return [np.array(o, dtype=np.float64) for o in self.obstacles]

    @cached_property
    def outer_shape(self) -> Polygon:
        """The outer polygon as a shapely geometry (obstacles not removed)."""
        return Polygon(self.polygon)

    @cached_property
    def shape(self) -> Polygon:
        """The free area (outer polygon minus obstacles) as a shapely geometry."""
        return Polygon(self.polygon, holes=list(self.obstacles))

    @cached_property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(x0, y0, x1, y1)`` of the outer polygon, metres."""
        return tuple(float(b) for b in self.outer_shape.bounds)  # type: ignore[return-value]

    @property
    def area(self) -> float:
        """Free area in square metres (obstacles removed)."""
        return float(self.shape.area)

    @cached_property
    def diameter(self) -> float:
        """Largest distance between two vertices of the outer polygon, metres."""
        v = self.vertices
        return float(np.max(np.linalg.norm(v[:, None, :] - v[None, :, :], axis=-1)))

    @property
    def has_obstacles(self) -> bool:
        return bool(self.obstacles)

    @cached_property
    def _prepared(self) -> Polygon:
        shape = self.shape
        shapely.prepare(shape)
        return shape

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Whether each point ``(M, 2)`` lies in the free area (boundary counts as inside)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        return shapely.intersects_xy(self._prepared, pts[:, 0], pts[:, 1])

    def in_obstacle(self, points: np.ndarray) -> np.ndarray:
        """Index of the obstacle containing each point ``(M, 2)`` (interior), else -1."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        out = np.full(len(pts), -1, dtype=np.int64)
        for k, ob in enumerate(self.obstacles):
            inside = shapely.contains_xy(Polygon(ob), pts[:, 0], pts[:, 1])
            out[inside & (out < 0)] = k
        return out

    def validate_positions(self, positions: np.ndarray, what: str = "positions") -> None:
        """Raise ``ValueError`` naming the first agent outside the field or inside an obstacle."""
        pts = np.asarray(positions, dtype=np.float64)
        tol = 1e-9 * max(1.0, self.diameter)
        outer = self.outer_shape
        d = shapely.distance(outer, shapely.points(pts)) if len(pts) else np.zeros(0)
        bad = np.flatnonzero(d > tol)
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"{what}[{i}] = {pts[i].tolist()} lies outside the field")
        if self.obstacles:
            ob = self.in_obstacle(pts)
            bad = np.flatnonzero(ob >= 0)
            if bad.size:
                i = int(bad[0])
                raise ValueError(
                    f"{what}[{i}] = {pts[i].tolist()} lies inside obstacle {int(ob[i])}")

    # --- bodies and configuration space (docs/model.md A12) ---------------------------------
    @cached_property
    def _obstacle_shapes(self) -> tuple[Polygon, ...]:
        shapes = tuple(Polygon(ob) for ob in self.obstacles)
        for sh in shapes:
            shapely.prepare(sh)
        return shapes

    def obstacle_distances(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance from each point ``(M, 2)`` to each obstacle and the nearest point on it.

        Returns ``dist (K, M)`` m (0 for a point inside the obstacle) and ``nearest
        (K, M, 2)``, the obstacle's closest point (the point itself when inside). A body of
        radius r at p overlaps obstacle k exactly when ``dist[k] < r``.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        k, m = len(self.obstacles), len(pts)
        dist = np.zeros((k, m))
        nearest = np.zeros((k, m, 2))
        if k == 0 or m == 0:
            return dist, nearest
        geoms = shapely.points(pts)
        for j, sh in enumerate(self._obstacle_shapes):
            dist[j] = shapely.distance(sh, geoms)
            lines = shapely.shortest_line(sh, geoms)
            nearest[j] = shapely.get_coordinates(lines).reshape(-1, 2, 2)[:, 0]
        return dist, nearest

    def free_points(self, points: np.ndarray, clearance: np.ndarray) -> np.ndarray:
        """The nearest point of each body's configuration space ``(M, 2)``.

        ``clearance (M,)`` m: each point must keep this distance from every obstacle (a
        body's radius plus a margin). A point that does is returned unchanged; one that
        does not goes to the nearest point of the outer polygon outside the obstacles
        inflated by its clearance (the rounded offsets drawn with chords, so within 0.03 %
        of the clearance). Where the inflated obstacles fill the field the point stays.
        """
        pts = np.array(points, dtype=np.float64).reshape(-1, 2)
        c = np.broadcast_to(np.asarray(clearance, dtype=np.float64), (len(pts),))
        if not self.obstacles or len(pts) == 0:
            return pts
        dist, _ = self.obstacle_distances(pts)
        bad = np.flatnonzero((dist < c[None]).any(axis=0))
        for ci in np.unique(c[bad]):
            rows = bad[c[bad] == ci]
            free = self.free_space(float(ci))
            if free.is_empty:
                continue
            lines = shapely.shortest_line(free, shapely.points(pts[rows]))
            pts[rows] = shapely.get_coordinates(lines).reshape(-1, 2, 2)[:, 0]
        return pts

    def free_space(self, clearance: float) -> shapely.Geometry:
        """The configuration space of a body that must keep ``clearance`` m from every
        obstacle: the outer polygon minus the obstacles inflated by it (rounded offsets
        drawn with chords); the free area itself for clearance 0. Cached per field."""
        return _configuration_space(self, float(clearance))


@lru_cache(maxsize=64)
def _configuration_space(f: Field, clearance: float) -> shapely.Geometry:
    """The outer polygon minus the obstacles inflated by ``clearance`` m (cached per field:
    the engine asks for it every step with the same few clearances)."""
    if clearance <= 0 or not f.obstacles:
        return f.shape
    grown = shapely.union_all([sh.buffer(clearance, quad_segs=_QUAD_SEGS)
                               for sh in f._obstacle_shapes])
    free = f.outer_shape.difference(grown)
    shapely.prepare(free)
    return free
