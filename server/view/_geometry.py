"""The view's geometry: pure functions from field, cells and snapshot values to the arrays
the scene draws (colours, segments, meshes, textures); no Viser here.

Conventions: lengths in metres, field coordinates (x, y) with +z up. A raster is ``(ny, nx)``
with row 0 at the lowest y (the engine's :class:`sim.RasterGrid`). Viser lays an image flat
with its row 0 at the node's -y side (its plane is turned by pi about x, as a camera image),
so a raster goes to Viser as it is, unflipped. An extent is ``(x0, y0, x1, y1)``.
Segments are ``(S, 2, D)``: S segments of two D-dimensional end points. A mesh is vertices
``(V, 3)`` and faces ``(F, 3)`` of vertex indices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from covcon import sim

__all__ = ["NEUTRAL", "PALETTE", "RED", "Camera", "camera", "cell_areas", "circles",
           "colour", "colours", "comm_links", "density_raster", "density_texture",
           "downsample", "fan", "flat_image", "framing", "glyph", "heat", "lift",
           "map_texture", "owner_texture", "owners", "polyline", "prism", "rectangle",
           "trail_segments", "yaw_wxyz"]

Extent = tuple[float, float, float, float]
RGB = tuple[int, int, int]

# the console's palette (web_assets/console.js), so an agent has one colour everywhere
PALETTE = np.array([[0x25, 0x63, 0xEB], [0xDC, 0x26, 0x26], [0x16, 0xA3, 0x4A],
                    [0x93, 0x33, 0xEA], [0xEA, 0x58, 0x0C], [0x08, 0x91, 0xB2],
                    [0xCA, 0x8A, 0x04], [0xDB, 0x27, 0x77], [0x4B, 0x55, 0x63],
                    [0x65, 0xA3, 0x0D], [0x7C, 0x3A, 0xED], [0x0D, 0x94, 0x88]], dtype=np.uint8)
NEUTRAL: RGB = (156, 163, 175)
RED: RGB = (220, 38, 38)
# a light yellow-to-red ramp for the priority density
HEAT_STOPS = np.array([[255, 255, 229], [254, 227, 145], [254, 153, 41], [217, 72, 1],
                       [127, 39, 4]], dtype=float)


# --- colours ---------------------------------------------------------------------------
def colours(n: int) -> np.ndarray:
    """The colours ``(n, 3)`` uint8 of agents 0..n-1 (the palette repeats after 12)."""
    return PALETTE[np.arange(n) % len(PALETTE)]


def colour(i: int) -> RGB:
    """Agent ``i``'s colour, as ``colours`` gives it."""
    r, g, b = (int(x) for x in PALETTE[i % len(PALETTE)])
    return r, g, b


def heat(v: np.ndarray) -> np.ndarray:
    """Values ``(...)`` in [0, 1] (clipped) on the density ramp: ``(..., 3)`` uint8."""
    x = np.clip(v, 0, 1) * (len(HEAT_STOPS) - 1)
    i = np.minimum(x.astype(int), len(HEAT_STOPS) - 2)
    f = (x - i)[..., None]
    return ((1 - f) * HEAT_STOPS[i] + f * HEAT_STOPS[i + 1]).astype(np.uint8)


# --- poses and segments ------------------------------------------------------------------
@dataclass(frozen=True)
class Camera:
    """A camera that frames a scene: where it is, the point it looks at and orbits, its up
    direction, vertical field of view (rad), clipping planes and how far out the operator
    may dolly it (m)."""

    position: tuple[float, float, float]
    look_at: tuple[float, float, float]
    up: tuple[float, float, float]
    fov: float
    near: float
    far: float
    max_orbit: float


def framing(extent: Extent, fov: float, elevation: float, aspect: float = 1.2,
            heights: tuple[float, float] = (0.0, 0.0)
            ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """A camera position and the point it looks at (the box's centre, which the operator
    orbits: a team flying high over a small field is centred, not left in the top half of
    the view with the field small below it) that frame the whole box ``extent`` x
    ``heights`` (z from, to) from the -y side, ``elevation`` rad above its plane: the
    nearest distance at which every corner is within 5 % of the edges of a view of vertical
    field of view ``fov`` rad and width / height at least ``aspect``. Scale-free: a box k
    times larger is framed from k times farther."""
    x0, y0, x1, y1 = extent
    z0, z1 = heights
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2])
    back = np.array([0.0, -np.cos(elevation), np.sin(elevation)])  # towards the camera
    up = np.array([0.0, np.sin(elevation), np.cos(elevation)])  # the view's up
    corners = np.array([[x, y, z] for x in (x0, x1) for y in (y0, y1)
                        for z in (z0, z1)]) - centre
    t = 0.95 * np.tan(fov / 2)

    def fits(d: float) -> bool:
        depth = d - corners @ back
        return bool(np.all(depth > 0) and np.all(np.abs(corners @ up) <= t * depth)
                    and np.all(np.abs(corners[:, 0]) <= t * aspect * depth))

    diag = float(np.linalg.norm([x1 - x0, y1 - y0, z1 - z0]))
    # from 2 diag / sin(fov / 2) the box's bounding sphere is well inside the view
    lo, hi = 0.0, 2.0 * diag / np.sin(fov / 2)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if fits(mid) else (mid, hi)
    pos = centre + hi * back
    return ((float(pos[0]), float(pos[1]), float(pos[2])),
            (float(centre[0]), float(centre[1]), float(centre[2])))


def camera(extent: Extent, fov: float, elevation: float, top: float = 0.0,
           aspect: float = 1.2) -> Camera:
    """The camera that frames the field ``extent`` and what stands on it up to ``top`` m
    (``framing``), its clipping planes scaled with its distance d to the field's centre (so
    a 1 km field is not cut by a fixed far plane and its layers, stacked a few mm per m of
    field apart, do not fight in the depth buffer): near d / 1000, far 20 d, and the
    operator may dolly out to 8 d (the whole field stays inside the far plane)."""
    pos, look = framing(extent, fov, elevation, aspect, (0.0, max(top, 0.0)))
    d = float(np.linalg.norm(np.subtract(pos, look)))
    return Camera(position=pos, look_at=look, up=(0.0, 0.0, 1.0), fov=float(fov),
                  near=d / 1000, far=20 * d, max_orbit=8 * d)


def yaw_wxyz(yaw: np.ndarray | list[float]) -> np.ndarray:
    """Quaternions ``(N, 4)`` (w, x, y, z) of rotations by ``yaw (N,)`` rad about +z."""
    yaw = np.asarray(yaw, dtype=float)
    return np.column_stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw),
                            np.sin(yaw / 2)])


def circles(centres: np.ndarray, radii: np.ndarray, k: int = 24) -> np.ndarray:
    """Horizontal circles about ``centres (M, 3)`` of ``radii (M,)``, ``k`` segments each:
    segments ``(M * k, 2, 3)``."""
    if len(radii) == 0:
        return np.zeros((0, 2, 3))
    a = np.linspace(0, 2 * np.pi, k + 1)
    ring = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)  # (k+1, 3)
    pts = centres[:, None, :] + radii[:, None, None] * ring[None]      # (M, k+1, 3)
    return np.stack([pts[:, :-1], pts[:, 1:]], axis=2).reshape(-1, 2, 3)


def polyline(points: np.ndarray, closed: bool = False) -> np.ndarray:
    """Segments ``(S, 2, D)`` joining consecutive ``points (P, D)`` (and, ``closed``, the
    last to the first: S = P, else S = P - 1)."""
    points = np.asarray(points, dtype=float)
    ends = np.roll(points, -1, axis=0) if closed else points[1:]
    starts = points if closed else points[:-1]
    return np.stack([starts, ends], axis=1)


def rectangle(extent: Extent) -> np.ndarray:
    """The corners ``(4, 2)`` of an axis-aligned box, counter-clockwise from (x0, y0)."""
    x0, y0, x1, y1 = extent
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=float)


def lift(seg2: np.ndarray, z: float) -> np.ndarray:
    """2D segments ``(S, 2, 2)`` at height ``z``: ``(S, 2, 3)``."""
    return np.concatenate([seg2, np.full(seg2.shape[:2] + (1,), z)], axis=2)


def trail_segments(history: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Trails through ``history (K, N, 3)`` (K >= 2 samples of N positions) coloured per
    agent by ``cols (N, 3)``: segments and their end colours, both ``((K-1) * N, 2, 3)``."""
    segs = np.stack([history[:-1], history[1:]], axis=2).reshape(-1, 2, 3)
    col = np.broadcast_to(cols[None, :, None, :], (len(history) - 1, len(cols), 2, 3))
    return segs, col.reshape(-1, 2, 3)


def comm_links(p3: np.ndarray, comm_range: float, faulty: list[int]
               ) -> tuple[np.ndarray, np.ndarray]:
    """The pairs of ``p3 (N, 3)`` within ``comm_range`` in the plane, split into those of
    healthy agents and those touching a ``faulty`` agent index: two ``(S, 2, 3)``."""
    d = np.linalg.norm(p3[:, None, :2] - p3[None, :, :2], axis=2)
    i, j = np.nonzero(np.triu(d <= comm_range, 1))
    bad = np.isin(i, faulty) | np.isin(j, faulty)
    seg = np.stack([p3[i], p3[j]], axis=1)
    return seg[~bad], seg[bad]


# --- cells -----------------------------------------------------------------------------
def downsample(labels: np.ndarray, grid: sim.RasterGrid, pixels: int
               ) -> tuple[np.ndarray, Extent, float]:
    """A label raster ``(grid.ny, grid.nx)`` on ``grid`` sampled every s-th pixel from
    pixel s // 2 (s the smallest step giving at most ``pixels`` along the longer side): the
    samples ``(ny', nx')``, the extent of their s x s blocks and the blocks' size s * dx."""
    step = max(1, -(-max(grid.nx, grid.ny) // pixels))
    lab = np.asarray(labels[step // 2::step, step // 2::step])
    ny, nx = lab.shape
    size = step * grid.dx
    return lab, (grid.x0, grid.y0, grid.x0 + nx * size, grid.y0 + ny * size), size


def owners(labels: np.ndarray, active: list[int]) -> np.ndarray:
    """Cells' labels ``(ny, nx)`` (an index into the ``active`` agents; -1 neutral, -2
    outside the free area) as indices into all agents (-1 and -2 kept): ``(ny, nx)``."""
    return np.where(labels >= 0, np.asarray(active)[np.clip(labels, 0, None)], labels)


def cell_areas(owner: np.ndarray, n: int, pixel: float) -> np.ndarray:
    """The area ``(n,)`` m^2 each of n agents owns in ``owner (ny, nx)`` (pixels ``pixel``
    m wide)."""
    return np.bincount(owner[owner >= 0].ravel(), minlength=n) * pixel ** 2


def owner_texture(owner: np.ndarray, n: int) -> np.ndarray:
    """An RGBA raster ``(ny, nx, 4)`` uint8 of ``owner (ny, nx)``: agents translucent in
    their colours, neutral pixels (-1) grey, the rest (-2) clear."""
    rgba = np.zeros(owner.shape + (4,), dtype=np.uint8)
    own = owner >= 0
    rgba[own, :3] = colours(n)[owner[own]]
    rgba[own, 3] = 115
    rgba[owner == -1] = (*NEUTRAL, 170)
    return rgba


# --- meshes ----------------------------------------------------------------------------
def fan(polygon: np.ndarray, z: float) -> tuple[np.ndarray, np.ndarray]:
    """A convex polygon ``(k, 2)`` (a Voronoi cell) at height ``z`` as a triangle fan:
    vertices ``(k, 3)``, faces ``(k - 2, 3)``."""
    k = len(polygon)
    verts = np.column_stack([polygon, np.full(k, z)])
    faces = np.column_stack([np.zeros(k - 2, int), np.arange(1, k - 1), np.arange(2, k)])
    return verts, faces


def triangulate(ring: np.ndarray, z: float) -> tuple[np.ndarray, np.ndarray]:
    """A simple polygon ``(k, 2)`` (convex or not: a curved cell's ring) at height ``z`` as
    triangles (constrained Delaunay): vertices ``(3T, 3)``, faces ``(T, 3)``; a convex ring
    is a fan."""
    import shapely

    ring = np.asarray(ring, dtype=float)
    k = len(ring)
    x, y = ring[:, 0], ring[:, 1]
    cross = (np.roll(x, -1) - x) * (np.roll(y, -2) - np.roll(y, -1)) - \
        (np.roll(y, -1) - y) * (np.roll(x, -2) - np.roll(x, -1))
    if k >= 3 and (np.all(cross >= 0) or np.all(cross <= 0)):
        return fan(ring, z)
    poly = shapely.make_valid(shapely.Polygon(ring))
    tris = shapely.get_parts(shapely.constrained_delaunay_triangles(poly))
    tris = tris[shapely.get_type_id(tris) == 3]  # (polygons only)
    if len(tris) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=int)
    xy = shapely.get_coordinates(shapely.get_exterior_ring(tris)).reshape(len(tris), 4, 2)
    verts = np.column_stack([xy[:, :3].reshape(-1, 2), np.full(3 * len(tris), z)])
    return verts, np.arange(3 * len(tris)).reshape(-1, 3)


def prism(polygon: np.ndarray, height: float) -> tuple[np.ndarray, np.ndarray]:
    """A (possibly non-convex) polygon ``(k, 2)`` extruded from 0 to ``height``: vertices
    ``(2k, 3)`` (bottom ring, then top) and faces ``(F, 3)`` uint32: the caps' triangles
    (top and bottom in turn, wound counter-clockwise seen from outside; 2(k - 2) where the
    Delaunay triangulation of the vertices keeps the polygon's edges), then 2k walls."""
    import shapely
    from shapely.geometry import Polygon

    poly = np.asarray(polygon, dtype=float)
    shape = Polygon(poly)
    k = len(poly)
    tris = [t for t in shapely.get_parts(shapely.delaunay_triangles(shape))
            if shape.covers(t.centroid)]
    index = {tuple(p): i for i, p in enumerate(poly)}
    faces = []
    for t in tris:
        c = np.asarray(t.exterior.coords)[:3]
        ids = [i for i in (index.get(tuple(p)) for p in c) if i is not None]
        if len(ids) != 3:  # a corner that is not one of the polygon's vertices
            continue
        a, b, cc = ids
        u, w = poly[b] - poly[a], poly[cc] - poly[a]
        if u[0] * w[1] - u[1] * w[0] < 0:  # make every cap counter-clockwise
            b, cc = cc, b
        faces.append((a + k, b + k, cc + k))  # top
        faces.append((a, cc, b))  # bottom
    for i in range(k):  # walls
        j = (i + 1) % k
        faces += [(i, j, j + k), (i, j + k, i + k)]
    verts = np.vstack([np.column_stack([poly, np.zeros(k)]),
                       np.column_stack([poly, np.full(k, height)])])
    return verts, np.array(faces, dtype=np.uint32)


def glyph(kind: str, size: float) -> tuple[np.ndarray, np.ndarray]:
    """A vehicle glyph ``size`` m long pointing along +x: a flat arrowhead for ``"uav"``
    (5 vertices, 6 faces), a wedge for anything else (6 vertices, 8 faces)."""
    s = size
    if kind == "uav":
        v = np.array([[1.0, 0, 0], [-0.7, 0.7, 0], [-0.35, 0, 0], [-0.7, -0.7, 0],
                      [-0.35, 0, 0.25]]) * s
        f = [(0, 1, 4), (0, 4, 3), (1, 2, 4), (2, 3, 4), (0, 2, 1), (0, 3, 2)]
    else:
        h = 0.35
        base = np.array([[1.0, 0], [-0.6, 0.6], [-0.6, -0.6]])
        v = np.vstack([np.column_stack([base, np.zeros(3)]),
                       np.column_stack([base, np.full(3, h)])]) * s
        f = [(0, 2, 1), (3, 4, 5), (0, 1, 4), (0, 4, 3), (1, 2, 5), (1, 5, 4),
             (2, 0, 3), (2, 3, 5)]
    return v, np.array(f, dtype=np.uint32)


# --- textures and their place in the scene -----------------------------------------------
def density_raster(params: sim.Params, pixels: int) -> tuple[np.ndarray, np.ndarray, Extent]:
    """The priority density phi sampled at the pixel centres of a grid over the field,
    ``pixels`` along its longer side: values ``(ny, nx)``, which pixels touch the free area
    ``(ny, nx)`` bool, and the grid's extent."""
    grid = sim.RasterGrid.for_field(params.field, pixels)
    xc, yc = grid.centers()
    X, Y = np.meshgrid(xc, yc)
    values = np.asarray(params.density(np.column_stack([X.ravel(), Y.ravel()])),
                        dtype=float).reshape(grid.shape)
    frac, _, _ = sim.field_coverage(params.field, grid)
    return values, frac > 0, grid.extent


def density_texture(values: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """``values (ny, nx)`` on the heat ramp scaled to their maximum, opaque where ``inside
    (ny, nx)`` and clear elsewhere: an RGBA raster ``(ny, nx, 4)`` uint8."""
    rgb = heat(values / (float(values.max()) or 1.0))
    return np.concatenate([rgb, np.where(inside, 255, 0)[..., None]], axis=2).astype(np.uint8)


def map_texture(values: np.ndarray, rgb: RGB) -> np.ndarray:
    """Non-negative ``values (ny, nx)`` as one colour whose opacity grows with the value
    (up to 230 at the maximum): an RGBA raster ``(ny, nx, 4)`` uint8."""
    v = np.asarray(values, dtype=float)
    v = v / (v.max() or 1.0)
    rgba = np.zeros(v.shape + (4,), dtype=np.uint8)
    rgba[..., :3] = rgb
    rgba[..., 3] = np.clip(230 * v, 0, 230).astype(np.uint8)
    return rgba


def flat_image(raster: np.ndarray, extent: Extent, z: float
               ) -> tuple[np.ndarray, float, float, tuple[float, float, float]]:
    """A raster ``(ny, nx, ...)`` laid flat over ``extent`` at height ``z``: the image for
    Viser's ``add_image`` (the raster itself: Viser puts row 0 at the lowest y, column 0 at
    the lowest x; tests/server/test_view_colours.py checks it on screen), its width and height,
    and its centre."""
    x0, y0, x1, y1 = extent
    return np.ascontiguousarray(raster), x1 - x0, y1 - y0, ((x0 + x1) / 2, (y0 + y1) / 2, z)
