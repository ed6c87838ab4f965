"""The operator's 3D view: one Viser server that follows a live run.

A view thread polls the followed run's ``version`` (up to ``rate`` Hz) and redraws the scene
from its published ``snapshot`` and ``obs`` in one atomic batch. It never touches engine
state: every operator edit made in the view (peak drags, sliders, buttons) goes through the
run's commands on its worker (``run.submit(lambda: run.cmd_xxx(..., source="viser"))``), so
it is recorded as an event and every other operator, REST or view, sees it. Values the view
writes into its own controls while syncing them from the snapshot are not sent back as edits.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import Any

import numpy as np

import sim
from sim._grid import field_coverage

from ..runs import LiveRun, RunManager
from ..store import LIVE as LIVE_STATUSES

__all__ = ["View"]

log = logging.getLogger("covcon.view")

NEWEST = "newest"
SPEEDS = ("0.5", "1", "2", "5", "10", "max")
UAV_MODELS = {"quadrotor", "qball"}
# the console's palette (web_assets/console.js), so an agent has one colour everywhere
PALETTE = np.array([[0x25, 0x63, 0xEB], [0xDC, 0x26, 0x26], [0x16, 0xA3, 0x4A],
                    [0x93, 0x33, 0xEA], [0xEA, 0x58, 0x0C], [0x08, 0x91, 0xB2],
                    [0xCA, 0x8A, 0x04], [0xDB, 0x27, 0x77], [0x4B, 0x55, 0x63],
                    [0x65, 0xA3, 0x0D], [0x7C, 0x3A, 0xED], [0x0D, 0x94, 0x88]], dtype=np.uint8)
NEUTRAL = (156, 163, 175)
RED = (220, 38, 38)
CELL_PIXELS = 192  # label raster down-sampled to this many pixels along its longer side
DENSITY_PIXELS = 128
TRAIL_SAMPLES = 60


def colours(n: int) -> np.ndarray:
    return PALETTE[np.arange(n) % len(PALETTE)]


def yaw_wxyz(yaw: np.ndarray) -> np.ndarray:
    """Quaternions (w, x, y, z) of rotations by ``yaw`` about +z."""
    yaw = np.asarray(yaw, dtype=float)
    return np.column_stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw),
                            np.sin(yaw / 2)])


def circles(centres: np.ndarray, radii: np.ndarray, k: int = 24) -> np.ndarray:
    """Line segments ``(M * k, 2, 3)`` of horizontal circles."""
    if len(radii) == 0:
        return np.zeros((0, 2, 3))
    a = np.linspace(0, 2 * np.pi, k + 1)
    ring = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)  # (k+1, 3)
    pts = centres[:, None, :] + radii[:, None, None] * ring[None]      # (M, k+1, 3)
    return np.stack([pts[:, :-1], pts[:, 1:]], axis=2).reshape(-1, 2, 3)


def polyline(points: np.ndarray, closed: bool = False) -> np.ndarray:
    """Segments ``(S, 2, D)`` joining consecutive points (and the last to the first)."""
    points = np.asarray(points, dtype=float)
    ends = np.roll(points, -1, axis=0) if closed else points[1:]
    starts = points if closed else points[:-1]
    return np.stack([starts, ends], axis=1)


def lift(seg2: np.ndarray, z: float) -> np.ndarray:
    """2D segments ``(S, 2, 2)`` at height ``z``."""
    return np.concatenate([seg2, np.full(seg2.shape[:2] + (1,), z)], axis=2)


def raster_boundaries(lab: np.ndarray, extent: tuple[float, float, float, float]
                      ) -> np.ndarray:
    """Pixel edges between pixels of different owners (one an agent), merged along runs:
    segments ``(S, 2, 2)``; the curved mw / gv / gmw boundaries show as fine staircases."""
    x0, y0, x1, y1 = extent
    ny, nx = lab.shape
    xe = np.linspace(x0, x1, nx + 1)
    ye = np.linspace(y0, y1, ny + 1)
    out = []
    v = (lab[:, 1:] != lab[:, :-1]) & ((lab[:, 1:] >= 0) | (lab[:, :-1] >= 0))  # (ny, nx-1)
    for ix in np.flatnonzero(v.any(axis=0)):  # runs along each column edge
        col = np.concatenate([[False], v[:, ix], [False]]).astype(np.int8)
        d = np.diff(col)
        for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True):
            out.append(((xe[ix + 1], ye[a]), (xe[ix + 1], ye[b])))
    h = (lab[1:, :] != lab[:-1, :]) & ((lab[1:, :] >= 0) | (lab[:-1, :] >= 0))  # (ny-1, nx)
    for iy in np.flatnonzero(h.any(axis=1)):
        row = np.concatenate([[False], h[iy], [False]]).astype(np.int8)
        d = np.diff(row)
        for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True):
            out.append(((xe[a], ye[iy + 1]), (xe[b], ye[iy + 1])))
    return np.array(out, dtype=float).reshape(-1, 2, 2)


def fan(polygon: np.ndarray, z: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and faces of a convex polygon (a Voronoi cell) as a triangle fan."""
    k = len(polygon)
    verts = np.column_stack([polygon, np.full(k, z)])
    faces = np.column_stack([np.zeros(k - 2, int), np.arange(1, k - 1), np.arange(2, k)])
    return verts, faces


def prism(polygon: np.ndarray, height: float) -> tuple[np.ndarray, np.ndarray]:
    """An extruded (possibly non-convex) polygon: vertices and faces."""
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
        ids = [index.get(tuple(p)) for p in c]
        if None in ids:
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
    """A vehicle glyph pointing along +x: a flat arrowhead for UAVs, a wedge for UGVs."""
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


class View:
    """A Viser server drawing one live run (the newest, or the one ``follow`` names).

    ``sync()`` draws the followed run once if it changed (the view thread calls it; tests
    may call it directly after ``start(thread=False)``). Scene handles stay reachable for
    tests as ``view.nodes`` (name -> handle) and the GUI's as ``view.gui``.
    """

    def __init__(self, runs: RunManager, host: str = "127.0.0.1", port: int = 8080,
                 rate: float = 50.0, trail_s: float = 10.0) -> None:
        self.runs = runs
        self.host = host
        self.requested_port = port
        self.rate = rate
        self.trail_s = trail_s
        self.server: Any = None
        self.port: int | None = None
        self.nodes: dict[str, Any] = {}
        self.gui: dict[str, Any] = {}
        self.pushes = 0  # scene updates sent
        self.last_push: tuple[int, float] = (-1, 0.0)  # (run version drawn, perf_counter)
        self.message = ""  # the last edit error, also shown in the GUI
        self._follow: str | None = None  # None: the newest live run
        self._run: LiveRun | None = None
        self._seen = -1
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.RLock()  # one sync at a time
        self._local = threading.local()  # .syncing: GUI values written by sync itself
        self._edits = ThreadPoolExecutor(max_workers=1, thread_name_prefix="view-edit")
        self._peak_edit: tuple[LiveRun, list[dict]] | None = None
        self._peak_lock = threading.Lock()
        self._dragging: set[int] = set()
        self._reset_run_state()

    # --- lifecycle ---------------------------------------------------------------------
    @property
    def url(self) -> str | None:
        return None if self.port is None else f"http://{self.host}:{self.port}"

    def start(self, thread: bool = True) -> View:
        import viser

        self.server = viser.ViserServer(host=self.host, port=self.requested_port,
                                        label="CovCon 3D view", verbose=False)
        self.port = self.server.get_port()  # Viser moves on silently when a port is busy
        self.server.scene.set_up_direction("+z")
        self._build_gui()
        if thread:
            self._thread = threading.Thread(target=self._loop, name="covcon-view", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._edits.shutdown(wait=True, cancel_futures=True)
        if self.server is not None:
            self.server.stop()

    def follow(self, run_id: str | None) -> None:
        """Draw this live run from now on (None: always the newest live run)."""
        if run_id is not None:
            self.runs.get(run_id)  # NotFound for unknown / stored-only runs
        with self._lock:
            self._follow = run_id
            self._update_runs_dropdown()

    @property
    def following(self) -> str | None:
        """The run asked for (None: the newest live run)."""
        return self._follow

    @property
    def run_id(self) -> str | None:
        """The run drawn now."""
        run = self._target()
        return None if run is None else run.id

    def _target(self) -> LiveRun | None:
        live = self.runs.live
        if self._follow is not None:
            run = live.get(self._follow)
            if run is not None:
                return run
        runs = list(live.values())
        active = [r for r in runs if r.status in LIVE_STATUSES]
        return (active or runs or [None])[-1]

    def _loop(self) -> None:
        period = 1.0 / self.rate
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                self.sync()
            except Exception:  # a drawing failure must not end the view
                log.exception("view update failed")
            next_t = max(next_t + period, time.monotonic())
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def wait_edits(self, timeout: float = 30.0) -> None:
        """Block until every edit made in the view so far has been applied (tests)."""
        self._edits.submit(lambda: None).result(timeout=timeout)

    # --- drawing -----------------------------------------------------------------------
    def _reset_run_state(self) -> None:
        self._peaks_drawn: list | None = None
        self._map_version: Any = None
        self._trail_t: deque[float] = deque(maxlen=TRAIL_SAMPLES)
        self._trail_p: deque[np.ndarray] = deque(maxlen=TRAIL_SAMPLES)
        self._hist: dict[str, list[float]] = {"t": [], "H": [], "d": []}
        self._plot_at = 0.0
        self._synced: dict[str, Any] = {}
        self._glyph_kinds: tuple | None = None
        self._cell_count = 0
        self._last_t = -math.inf
        self._peak_pos: dict[int, tuple] = {}

    def sync(self, force: bool = False) -> bool:
        """Draw the followed run if it changed since the last call; True if it drew."""
        with self._lock:
            run = self._target()
            if run is not self._run:
                self._switch(run)
                force = True
            if run is None:
                self._update_runs_dropdown()
                return False
            version = run.version
            if version == self._seen and not force:
                return False
            snap, obs, params = run.snapshot, run.obs, run.obs_params
            with self._quiet():
                with self.server.atomic():
                    self._draw(run, snap, obs, params)
                self._sync_gui(run, snap)
            self.server.flush()
            self._seen = version
            self.pushes += 1
            self.last_push = (version, time.perf_counter())
            return True

    def _switch(self, run: LiveRun | None) -> None:
        """A new run: clear its predecessor's scene and draw the static parts."""
        for h in self.nodes.values():
            h.remove()
        self.nodes.clear()
        self._run = run
        self._seen = -1
        self._reset_run_state()
        self._update_runs_dropdown()
        if run is None:
            return
        params = run.params
        x0, y0, x1, y1 = params.field.bounds
        self.L = max(x1 - x0, y1 - y0)
        self.z_eps = 0.002 * self.L
        sc = self.server.scene
        outline = lift(polyline(np.array(params.field.polygon), closed=True), 0.0)
        self.nodes["field"] = sc.add_line_segments("/field/outline", outline, (17, 24, 39),
                                                   thickness=0.004 * self.L)
        for k, ob in enumerate(params.field.obstacles):
            v, f = prism(np.array(ob), 0.04 * self.L)
            self.nodes[f"obstacle{k}"] = sc.add_mesh_simple(f"/field/obstacle{k}", v, f,
                                                            color=(75, 85, 99))
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        self.server.initial_camera.look_at = (cx, cy, 0.0)
        self.server.initial_camera.position = (cx, cy - 0.75 * self.L, 0.7 * self.L)

    def _draw(self, run: LiveRun, snap: dict, obs: sim.Observation,
              params: sim.Params) -> None:
        agents = snap["agents"]
        n = len(agents)
        p = np.array([a["p"] for a in agents], dtype=float).reshape(n, 2)
        z = np.array([a["z"] for a in agents], dtype=float)
        p3 = np.column_stack([p, z])
        cols = colours(n)
        self._draw_density(snap, params)
        self._draw_cells(obs, params, agents)
        self._draw_agents(agents, p3, cols)
        self._draw_trails(snap, p3, cols)
        self._draw_links(snap, agents, p3)
        self._draw_badges(agents, p3)
        self._draw_search(run, snap)
        self._draw_peaks(snap)

    def _put(self, name: str, make: Callable[[], Any], **props: Any) -> Any:
        """Create a node once, then only assign the props that change."""
        h = self.nodes.get(name)
        if h is None:
            h = self.nodes[name] = make()
            return h
        for k, v in props.items():
            setattr(h, k, v)
        return h

    def _drop(self, name: str) -> None:
        h = self.nodes.pop(name, None)
        if h is not None:
            h.remove()

    def _segments(self, name: str, segs: np.ndarray, colour: Any, thickness: float) -> None:
        if len(segs) == 0:
            self._drop(name)
            return
        segs = np.asarray(segs, dtype=np.float32)
        col = np.asarray(colour, dtype=np.uint8)
        self._put(name, lambda: self.server.scene.add_line_segments(
            f"/{name}", segs, col, thickness=thickness), points=segs, colors=col)

    def _draw_density(self, snap: dict, params: sim.Params) -> None:
        if snap["peaks"] == self._peaks_drawn and "density" in self.nodes:
            return
        x0, y0, x1, y1 = params.field.bounds
        grid = sim.RasterGrid.for_field(params.field, DENSITY_PIXELS)
        xc, yc = grid.centers()
        X, Y = np.meshgrid(xc, yc)
        val = np.asarray(params.density(np.column_stack([X.ravel(), Y.ravel()])),
                         dtype=float).reshape(grid.shape)
        frac, _, _ = field_coverage(params.field, grid)
        top = float(val.max()) or 1.0
        rgb = _heat(val / top)
        rgba = np.concatenate([rgb, np.where(frac > 0, 255, 0)[..., None]], axis=2)
        img = np.flipud(rgba).astype(np.uint8)  # image row 0 is the top (largest y)
        ex0, ey0, ex1, ey1 = grid.extent
        w, h = ex1 - ex0, ey1 - ey0
        self.density = val  # for tests: the field's density as drawn (row 0 at y0)
        self.density_extent = grid.extent
        self._put("density", lambda: self.server.scene.add_image(
            "/density", img, w, h, format="png", position=((ex0 + ex1) / 2, (ey0 + ey1) / 2,
                                                           0.0)), image=img)
        self._peaks_drawn = snap["peaks"]  # only once drawn: a failed draw is retried

    def _draw_cells(self, obs: sim.Observation, params: sim.Params, agents: list) -> None:
        c = obs.cells
        active = [i for i, a in enumerate(params.agents) if a.active]
        if c is None or c.n != len(active):
            for name in [k for k in self.nodes if k.startswith("cells")]:
                self._drop(name)
            self.cell_owner = None
            return
        z = self.z_eps
        if c.polygons is not None:
            self._drop("cells/raster")
            for k, poly in enumerate(c.polygons):
                name = f"cells/{k}"
                if len(poly) < 3:
                    self._drop(name)
                    continue
                v, f = fan(poly, z)
                col = tuple(int(x) for x in PALETTE[active[k] % len(PALETTE)])
                h = self.nodes.get(name)
                if h is None:
                    self.nodes[name] = self.server.scene.add_mesh_simple(
                        f"/{name}", v, f, color=col, opacity=0.45, side="double",
                        material="toon3")
                    continue
                # only what changed: each assignment is a message to every client
                if len(h.vertices) != len(v):
                    h.faces = f.astype(np.uint32)
                h.vertices = v.astype(np.float32)
                if h.color != col:
                    h.color = col
            for k in range(len(c.polygons), self._cell_count):
                self._drop(f"cells/{k}")
            self._cell_count = len(c.polygons)
            self.cell_owner = None
            self.cell_area = None  # (raster cells only)
            segs = c.boundary_segments()
        else:
            for k in range(self._cell_count):
                self._drop(f"cells/{k}")
            self._cell_count = 0
            g = c.grid
            step = max(1, -(-max(g.nx, g.ny) // CELL_PIXELS))
            lab = np.asarray(c.labels[step // 2::step, step // 2::step])
            ny, nx = lab.shape
            x0, y0 = g.x0, g.y0
            extent = (x0, y0, x0 + nx * step * g.dx, y0 + ny * step * g.dx)
            owner = np.where(lab >= 0, np.asarray(active)[np.clip(lab, 0, None)], lab)
            self.cell_owner = owner  # per pixel: index into snapshot agents, -1, -2
            self.cell_area = np.bincount(owner[owner >= 0].ravel(),
                                         minlength=len(agents)) * (step * g.dx) ** 2
            rgba = np.zeros((ny, nx, 4), dtype=np.uint8)
            own = owner >= 0
            rgba[own, :3] = colours(len(agents))[owner[own]]
            rgba[own, 3] = 115
            rgba[owner == -1] = (*NEUTRAL, 170)  # neutral: nobody's
            img = np.flipud(rgba)
            w, h = extent[2] - extent[0], extent[3] - extent[1]
            pos = ((extent[0] + extent[2]) / 2, (extent[1] + extent[3]) / 2, z)
            self._put("cells/raster", lambda: self.server.scene.add_image(
                "/cells/raster", img, w, h, format="png", position=pos), image=img,
                position=pos)
            segs = raster_boundaries(lab, extent)
        self._segments("cells/boundary", lift(segs, 2 * z), (55, 65, 81), 0.0025 * self.L)

    def _draw_agents(self, agents: list, p3: np.ndarray, cols: np.ndarray) -> None:
        kinds = np.array(["uav" if a["model"] in UAV_MODELS else "ugv" for a in agents])
        yaw = np.array([a["yaw"] for a in agents], dtype=float)
        held = np.array([a["mode"] == "hold" or a["health"] == 0 for a in agents], dtype=bool)
        col = cols.copy()
        col[held] = NEUTRAL
        for kind in ("uav", "ugv"):
            sel = kinds == kind
            name = f"agents/{kind}"
            if not sel.any():
                self._drop(name)
                continue
            pos = (p3[sel] + [0, 0, self.z_eps * 3]).astype(np.float32)
            wxyz = yaw_wxyz(yaw[sel]).astype(np.float32)
            if self._glyph_kinds is not None and self._glyph_kinds[kind] != int(sel.sum()):
                self._drop(name)  # the team changed size: a new batch
            v, f = glyph(kind, 0.025 * self.L)
            self._put(name, lambda v=v, f=f, pos=pos, wxyz=wxyz, c=col[sel], name=name:
                      self.server.scene.add_batched_meshes_simple(
                          f"/{name}", v, f, batched_wxyzs=wxyz, batched_positions=pos,
                          batched_colors=c, lod="off"),
                      batched_positions=pos, batched_wxyzs=wxyz, batched_colors=col[sel])
        self._glyph_kinds = {k: int((kinds == k).sum()) for k in ("uav", "ugv")}
        c3 = np.array([[*a["centroid"], 0.0] for a in agents], dtype=float).reshape(-1, 3)
        c3[:, 2] = 3 * self.z_eps
        self._put("centroids", lambda: self.server.scene.add_point_cloud(
            "/centroids", c3.astype(np.float32), cols, point_size=0.012 * self.L,
            point_shape="diamond", precision="float32"),
            points=c3.astype(np.float32), colors=cols)
        ground = np.column_stack([p3[:, :2], np.full(len(p3), 2.5 * self.z_eps)])
        # the collision radius of each body (dotted grey), and uncertainty discs (red) of
        # the agents the others see late: r = v_max * age
        body = np.array([a["body_radius"] for a in agents], dtype=float)
        self._segments("collision", circles(ground[body > 0], body[body > 0], 20),
                       (107, 114, 128), 0.002 * self.L)
        unc = np.array([a["uncertainty"] for a in agents], dtype=float)
        self._segments("uncertainty", circles(ground[unc > 0], unc[unc > 0], 32), RED,
                       0.003 * self.L)

    def _draw_trails(self, snap: dict, p3: np.ndarray, cols: np.ndarray) -> None:
        t = snap["t"]
        if t < self._last_t or (self._trail_p and self._trail_p[-1].shape != p3.shape):
            self._trail_t.clear()
            self._trail_p.clear()
        self._last_t = t
        if self._trail_t and t - self._trail_t[-1] < self.trail_s / TRAIL_SAMPLES:
            return
        self._trail_t.append(t)
        self._trail_p.append(p3.copy())
        while self._trail_t and self._trail_t[0] < t - self.trail_s:
            self._trail_t.popleft()
            self._trail_p.popleft()
        if len(self._trail_p) < 2:
            return
        h = np.stack(self._trail_p)  # (K, N, 3)
        segs = np.stack([h[:-1], h[1:]], axis=2).reshape(-1, 2, 3)
        col = np.broadcast_to(cols[None, :, None, :], (len(h) - 1, len(cols), 2, 3))
        self._segments("trails", segs, col.reshape(-1, 2, 3), 0.002 * self.L)

    def _draw_links(self, snap: dict, agents: list, p3: np.ndarray) -> None:
        index = {a["id"]: i for i, a in enumerate(agents)}
        rc = snap["partition"].get("comm_range")
        grey, red, labels = [], [], []
        faulty = [i for i, a in enumerate(agents) if a["faulty"]]
        if rc is not None and len(p3) > 1:
            d = np.linalg.norm(p3[:, None, :2] - p3[None, :, :2], axis=2)
            i, j = np.nonzero(np.triu(d <= rc, 1))
            bad = np.isin(i, faulty) | np.isin(j, faulty)
            seg = np.stack([p3[i], p3[j]], axis=1)
            grey.append(seg[~bad])
            red.append(seg[bad])
        for link in snap["links"]:
            a, b = index.get(link["source"]), index.get(link["target"])
            if a is None or b is None:
                continue
            red.append(np.stack([p3[a], p3[b]])[None])
            labels.append((f"{link['source']}->{link['target']} {link['delay']:.2f} s",
                           (p3[a] + p3[b]) / 2))
        for i in faulty:  # every link of a faulty agent is delayed
            labels.append((f"{agents[i]['id']} faulty {agents[i]['delay']:.2f} s",
                           p3[i] + [0, 0, 0.03 * self.L]))
        self._segments("links/ok", np.concatenate(grey) if grey else np.zeros((0, 2, 3)),
                       (148, 163, 184), 0.0015 * self.L)
        self._segments("links/faulty", np.concatenate(red) if red else np.zeros((0, 2, 3)),
                       RED, 0.004 * self.L)
        self._labels("links/label", labels[:40])

    def _labels(self, prefix: str, items: list[tuple[str, np.ndarray]]) -> None:
        for k, (text, pos) in enumerate(items):
            name = f"{prefix}{k}"
            pos = tuple(float(x) for x in pos)
            self._put(name, lambda text=text, pos=pos, name=name: self.server.scene.add_label(
                f"/{name}", text, position=pos, font_screen_scale=0.7), text=text,
                position=pos)
        k = len(items)
        while f"{prefix}{k}" in self.nodes:
            self._drop(f"{prefix}{k}")
            k += 1

    def _draw_badges(self, agents: list, p3: np.ndarray) -> None:
        items = []
        for i, a in enumerate(agents):
            tags = []
            if a["mode"] == "hold":
                tags.append("HOLD")
            if a["source"] == "external":
                tags.append("EXT")
            if a["health"] < 1:
                tags.append(f"h {a['health']:.2f}")
            if tags or len(agents) <= 12:
                items.append((" ".join([a["id"], *tags]), p3[i] + [0, 0, 0.04 * self.L]))
        self._labels("badges/", items[:60])

    def _draw_search(self, run: LiveRun, snap: dict) -> None:
        search = snap.get("search")
        if not search:
            for name in [k for k in self.nodes if k.startswith("search")]:
                self._drop(name)
            return
        veh = search.get("vehicles") or []
        z = 0.08 * self.L
        if veh:
            pos = np.array([[*v["p"], z] for v in veh], dtype=np.float32)
            wxyz = yaw_wxyz([v.get("yaw", 0.0) for v in veh]).astype(np.float32)
            if "search/vehicles" in self.nodes and len(
                    self.nodes["search/vehicles"].batched_positions) != len(veh):
                self._drop("search/vehicles")
            g, f = glyph("uav", 0.035 * self.L)
            self._put("search/vehicles", lambda: self.server.scene.add_batched_meshes_simple(
                "/search/vehicles", g, f, batched_wxyzs=wxyz, batched_positions=pos,
                batched_colors=(217, 70, 239), lod="off"),
                batched_positions=pos, batched_wxyzs=wxyz)
        # a plan starts at its vehicle (SearchVehicleOut.plan)
        plans = [polyline(np.array(v["plan"], dtype=float))
                 for v in veh if len(v.get("plan") or ()) >= 2]
        segs = lift(np.concatenate(plans), z) if plans else np.zeros((0, 2, 3))
        self._segments("search/plans", segs, (217, 70, 239), 0.004 * self.L)
        targets = search.get("targets") or []
        if targets:
            det = search.get("detected") or [False] * len(targets)
            t3 = np.array([[*t, 4 * self.z_eps] for t in targets], dtype=np.float32)
            col = np.array([(22, 163, 74) if d else RED for d in det], dtype=np.uint8)
            self._put("search/targets", lambda: self.server.scene.add_point_cloud(
                "/search/targets", t3, col, point_size=0.02 * self.L, point_shape="circle",
                precision="float32"), points=t3, colors=col)
        regions = [polyline(np.array([[r[0], r[1]], [r[2], r[1]], [r[2], r[3]],
                                      [r[0], r[3]]]), closed=True)
                   for r in search.get("regions") or []]
        self._segments("search/regions", lift(np.concatenate(regions), 3 * self.z_eps)
                       if regions else np.zeros((0, 2, 3)), (217, 70, 239), 0.003 * self.L)
        map_layer = getattr(run, "map_layer", None)
        if map_layer is None or search.get("version") == self._map_version:
            return
        self._map_version = search.get("version")
        layer = map_layer()
        if layer is None:
            return
        values, (x0, y0, x1, y1) = layer
        v = np.asarray(values, dtype=float)
        v = v / (v.max() or 1.0)
        rgba = np.zeros(v.shape + (4,), dtype=np.uint8)
        rgba[..., :3] = (217, 70, 239)
        rgba[..., 3] = np.clip(230 * v, 0, 230).astype(np.uint8)
        img = np.flipud(rgba)
        pos = ((x0 + x1) / 2, (y0 + y1) / 2, 1.5 * self.z_eps)
        self._put("search/map", lambda: self.server.scene.add_image(
            "/search/map", img, x1 - x0, y1 - y0, format="png", position=pos), image=img)

    def _draw_peaks(self, snap: dict) -> None:
        """One x-y transform control per priority peak (drag it: the density follows)."""
        peaks = snap["peaks"]
        for k, pk in enumerate(peaks):
            name = f"peaks/{k}"
            pos = (float(pk["mean"][0]), float(pk["mean"][1]), 6 * self.z_eps)
            if name not in self.nodes:
                h = self.server.scene.add_transform_controls(
                    f"/{name}", scale=0.12 * self.L, active_axes=(True, True, False),
                    disable_rotations=True, depth_test=False, position=pos)

                async def moved(ev: Any, k: int = k) -> None:
                    # on the event loop, at once: the pose is read before any redraw can
                    # move the control back to where the run had the peak
                    self._peak_moved(k, ev)
                h.on_update(moved)
                self.nodes[name] = h
                self._peak_pos[k] = pos
            elif k not in self._dragging and self._peak_pos.get(k) != pos:
                self.nodes[name].position = pos  # moved by someone else
                self._peak_pos[k] = pos
        k = len(peaks)
        while f"peaks/{k}" in self.nodes:
            self._drop(f"peaks/{k}")
            k += 1

    # --- operator edits ----------------------------------------------------------------
    def _syncing(self) -> bool:
        return getattr(self._local, "syncing", False)

    def edit(self, fn: Callable[[LiveRun], Any]) -> None:
        """Apply ``fn(run)`` to the drawn run on its worker, off the caller's thread."""
        run = self._run
        if run is None or self._syncing():
            return
        self._edits.submit(self._apply, run, fn)

    def _apply(self, run: LiveRun, fn: Callable[[LiveRun], Any]) -> None:
        try:
            run.submit(lambda: fn(run))
            self._say("")
        except Exception as exc:  # the operator sees why; the view goes on
            self._say(f"{type(exc).__name__}: {exc}")

    def _say(self, text: str) -> None:
        self.message = text
        h = self.gui.get("message")
        if h is not None:
            h.content = f"**{text}**" if text else ""

    def _peak_moved(self, k: int, event: Any) -> None:
        """A peak's control moved: apply the newest pose (drags send many; latest wins)."""
        run = self._run
        if run is None:
            return
        phase = getattr(event, "phase", "update")
        if phase == "start":
            self._dragging.add(k)
            return
        if phase == "end":
            self._dragging.discard(k)
        x, y = (float(v) for v in event.target.position[:2])
        peaks = [dict(pk) for pk in run.snapshot["peaks"]]
        if k >= len(peaks):
            return
        peaks[k]["mean"] = [x, y]
        with self._peak_lock:
            queued = self._peak_edit is not None
            self._peak_edit = (run, peaks)
        if not queued:
            self._edits.submit(self._apply_peaks)

    def _apply_peaks(self) -> None:
        with self._peak_lock:
            edit, self._peak_edit = self._peak_edit, None
        if edit is not None:
            run, peaks = edit
            self._apply(run, lambda r: r.cmd_density(peaks, source="viser"))

    def _edit_peaks(self, change: Callable[[list[dict]], list[dict]]) -> None:
        run = self._run
        if run is None or self._syncing():
            return
        self.edit(lambda r: r.cmd_density(change([dict(p) for p in r.snapshot["peaks"]]),
                                          source="viser"))

    # --- GUI -----------------------------------------------------------------------------
    @contextmanager
    def _quiet(self) -> Iterator[None]:
        """Controls written in here by this thread do not count as operator edits."""
        prev = getattr(self._local, "syncing", False)
        self._local.syncing = True
        try:
            yield
        finally:
            self._local.syncing = prev

    def _set_gui(self, name: str, value: Any) -> None:
        h = self.gui.get(name)
        if h is not None:
            with self._quiet():
                h.value = value

    def _build_gui(self) -> None:
        gui = self.server.gui
        g = self.gui
        with gui.add_folder("Run"):
            g["run"] = gui.add_dropdown("run", (NEWEST,), initial_value=NEWEST)
            g["status"] = gui.add_markdown("no live run")
            g["play"] = gui.add_button("play")
            g["pause"] = gui.add_button("pause")
            g["step"] = gui.add_button("step")
            g["reset"] = gui.add_button("reset")
            g["speed"] = gui.add_dropdown("speed", SPEEDS, initial_value="1")
            g["message"] = gui.add_markdown("")
        with gui.add_folder("Partition"):
            g["kind"] = gui.add_dropdown("kind", ("voronoi", "mw", "gv", "gmw"))
            g["limit"] = gui.add_checkbox("comm range on", False)
            g["comm_range"] = gui.add_slider("comm range (m)", 0.1, 100.0, 0.1, 10.0)
        with gui.add_folder("Density"):
            g["peak"] = gui.add_dropdown("peak", ("0",))
            g["sigma"] = gui.add_slider("sigma (m)", 0.05, 50.0, 0.05, 1.0)
            g["weight"] = gui.add_slider("weight", 0.05, 10.0, 0.05, 1.0)
            g["add_peak"] = gui.add_button("add peak")
            g["remove_peak"] = gui.add_button("remove peak")
        with gui.add_folder("Agent"):
            g["agent"] = gui.add_dropdown("agent", ("-",))
            g["health"] = gui.add_slider("health", 0.0, 1.0, 0.01, 1.0)
            g["alpha"] = gui.add_slider("alpha", 0.05, 5.0, 0.05, 1.0)
            g["faulty"] = gui.add_checkbox("faulty", False)
            g["delay"] = gui.add_slider("delay (s)", 0.0, 5.0, 0.05, 0.0)
            g["hold"] = gui.add_button("hold / resume")
            g["k1"] = gui.add_slider("gain k1", 0.1, 20.0, 0.1, 1.0)
            g["k2"] = gui.add_slider("gain k2", 0.1, 20.0, 0.1, 1.0)
        with gui.add_folder("Link", expand_by_default=False):
            g["link_src"] = gui.add_dropdown("from", ("-",))
            g["link_dst"] = gui.add_dropdown("to", ("-",))
            g["link_delay"] = gui.add_slider("link delay (s)", 0.0, 5.0, 0.05, 0.5)
            g["link_set"] = gui.add_button("set link delay")
            g["link_clear"] = gui.add_button("clear link")
        with gui.add_folder("Plots"):
            empty = (np.zeros(2), np.zeros(2))
            g["plot_H"] = gui.add_uplot(empty, ({"label": "t (s)"},
                                                {"label": "H", "stroke": "#2563eb"}),
                                        title="H(t)", aspect=2.0)
            g["plot_d"] = gui.add_uplot(empty, ({"label": "t (s)"},
                                                {"label": "min distance (m)",
                                                 "stroke": "#dc2626"}),
                                        title="minimum distance", aspect=2.0)
        self._wire_gui()

    def _wire_gui(self) -> None:
        g = self.gui

        def on(name: str, fn: Callable[[], None]) -> None:
            handle = g[name]
            hook = handle.on_click if name in _BUTTONS else handle.on_update

            def cb(_: Any) -> None:
                if not self._syncing():
                    fn()
            hook(cb)

        def follow() -> None:
            value = g["run"].value
            self._follow = None if value == NEWEST else value

        on("run", follow)
        on("play", lambda: self.edit(lambda r: r.cmd_start(source="viser")))
        on("pause", lambda: self.edit(lambda r: r.cmd_pause(source="viser")))
        on("step", lambda: self.edit(lambda r: r.cmd_step(1)))
        on("reset", lambda: self.edit(lambda r: r.cmd_reset(source="viser")))
        on("speed", lambda: self.edit(lambda r, v=g["speed"].value: r.cmd_speed(
            v if v == "max" else float(v), source="viser")))
        on("kind", lambda: self.edit(lambda r, v=g["kind"].value: r.cmd_partition(
            {"kind": v}, source="viser")))

        def comm() -> None:
            body = ({"comm_range": float(g["comm_range"].value)} if g["limit"].value
                    else {"clear_comm_range": True})
            self.edit(lambda r: r.cmd_partition(body, source="viser"))
        on("limit", comm)
        on("comm_range", lambda: g["limit"].value and comm())

        def peak(key: str) -> Callable[[], None]:
            def change(peaks: list[dict]) -> list[dict]:
                k = int(g["peak"].value)
                if k < len(peaks):
                    peaks[k][key] = float(g[key].value)
                return peaks
            return lambda: self._edit_peaks(change)
        on("sigma", peak("sigma"))
        on("weight", peak("weight"))

        def add_peak(peaks: list[dict]) -> list[dict]:
            run = self._run
            x0, y0, x1, y1 = run.params.field.bounds if run else (0, 0, 1, 1)
            c = run.params.field.outer_shape.representative_point() if run else None
            mean = [c.x, c.y] if c is not None else [(x0 + x1) / 2, (y0 + y1) / 2]
            return [*peaks, {"mean": mean, "sigma": 0.1 * max(x1 - x0, y1 - y0),
                             "weight": 1.0}]
        on("add_peak", lambda: self._edit_peaks(add_peak))

        def remove_peak(peaks: list[dict]) -> list[dict]:
            k = int(g["peak"].value)
            return [p for i, p in enumerate(peaks) if i != k] if len(peaks) > 1 else peaks
        on("remove_peak", lambda: self._edit_peaks(remove_peak))

        def agent(patch: Callable[[], dict]) -> Callable[[], None]:
            def fn() -> None:
                aid, body = g["agent"].value, patch()
                self.edit(lambda r: r.cmd_agent(aid, body, source="viser"))
            return fn
        on("health", agent(lambda: {"health": float(g["health"].value)}))
        on("alpha", agent(lambda: {"alpha": float(g["alpha"].value)}))
        on("faulty", agent(lambda: {"faulty": bool(g["faulty"].value),
                                    "delay": float(g["delay"].value)}))
        on("delay", agent(lambda: {"delay": float(g["delay"].value)}))
        on("k1", agent(lambda: {"gains": {"k1": float(g["k1"].value)}}))
        on("k2", agent(lambda: {"gains": {"k2": float(g["k2"].value)}}))

        def hold() -> None:
            aid = g["agent"].value
            a = self._agent(aid)
            mode = "track" if a is not None and a["mode"] == "hold" else "hold"
            self.edit(lambda r: r.cmd_mode(aid, mode, source="viser"))
        on("hold", hold)
        on("agent", lambda: self._sync_agent(force=True))
        on("peak", lambda: self._sync_peak(force=True))

        def link(delay: Callable[[], float | None]) -> Callable[[], None]:
            def fn() -> None:
                s, t, d = g["link_src"].value, g["link_dst"].value, delay()
                self.edit(lambda r: r.cmd_link(s, t, d, source="viser"))
            return fn
        on("link_set", link(lambda: float(g["link_delay"].value)))
        on("link_clear", link(lambda: None))

    def _agent(self, aid: str) -> dict | None:
        run = self._run
        if run is None:
            return None
        return next((a for a in run.snapshot["agents"] if a["id"] == aid), None)

    def _update_runs_dropdown(self) -> None:
        ids = (NEWEST, *[r.id for r in self.runs.live.values() if r.status in LIVE_STATUSES])
        if self._follow is not None and self._follow not in ids:
            ids = (*ids, self._follow)
        h = self.gui.get("run")
        if h is None:
            return
        with self._quiet():
            if tuple(h.options) != ids:
                h.options = ids
            if h.value != (self._follow or NEWEST):
                h.value = self._follow or NEWEST

    def _sync_value(self, name: str, value: Any, force: bool = False) -> None:
        """Write a control only when the run's value changed (so an operator's half-done
        drag is not fought) or on ``force``."""
        if force or self._synced.get(name, object()) != value:
            self._synced[name] = value
            self._set_gui(name, value)

    def _sync_gui(self, run: LiveRun, snap: dict) -> None:
        g = self.gui
        self._update_runs_dropdown()
        h, d = snap.get("H"), snap["metrics"].get("min_pairwise_distance")
        g["status"].content = (
            f"**{run.id}** {snap['status']}  \nt = {snap['t']:.2f} s, step {snap['step']}  \n"
            f"H = {'-' if h is None else f'{h:.5g}'}, min distance "
            f"{'-' if d is None else f'{d:.3g}'} m")
        ids = tuple(a["id"] for a in snap["agents"]) or ("-",)
        for name in ("agent", "link_src", "link_dst"):
            if tuple(g[name].options) != ids:
                keep = g[name].value if g[name].value in ids else ids[0 if name != "link_dst"
                                                                      else min(1, len(ids) - 1)]
                g[name].options = ids  # (sync runs quiet: no edit)
                g[name].value = keep
        pk = tuple(str(k) for k in range(len(snap["peaks"]))) or ("0",)
        if tuple(g["peak"].options) != pk:
            g["peak"].options = pk
        speed = "max" if run.speed == "max" else f"{float(run.speed):g}"
        if speed in SPEEDS:
            self._sync_value("speed", speed)
        part = snap["partition"]
        self._sync_value("kind", part["kind"])
        self._sync_value("limit", part["comm_range"] is not None)
        if part["comm_range"] is not None:
            rc = float(part["comm_range"])
            if rc > g["comm_range"].max:
                g["comm_range"].max = rc * 2
            self._sync_value("comm_range", rc)
        self._sync_agent()
        self._sync_peak()
        self._plots(snap)

    def _sync_agent(self, force: bool = False) -> None:
        a = self._agent(self.gui["agent"].value)
        if a is None:
            return
        for key, value in (("health", a["health"]), ("alpha", a["alpha"]),
                           ("faulty", a["faulty"]), ("delay", a["delay"]),
                           ("k1", a["gains"]["k1"]), ("k2", a["gains"]["k2"])):
            h = self.gui[key]
            if isinstance(value, float) and hasattr(h, "max") and value > h.max:
                h.max = value
            self._sync_value(key, value, force)

    def _sync_peak(self, force: bool = False) -> None:
        run = self._run
        if run is None:
            return
        peaks = run.snapshot["peaks"]
        k = int(self.gui["peak"].value) if self.gui["peak"].value.isdigit() else 0
        if k < len(peaks):
            for key in ("sigma", "weight"):
                h, v = self.gui[key], float(peaks[k][key])
                if v > h.max:
                    h.max = v * 2
                self._sync_value(key, v, force)

    def _plots(self, snap: dict) -> None:
        hist = self._hist
        t = snap["t"]
        if hist["t"] and t < hist["t"][-1]:
            for v in hist.values():
                v.clear()
        if not hist["t"] or t > hist["t"][-1]:
            hist["t"].append(t)
            hist["H"].append(np.nan if snap.get("H") is None else snap["H"])
            d = snap["metrics"].get("min_pairwise_distance")
            hist["d"].append(np.nan if d is None else d)
            if len(hist["t"]) > 3000:
                for v in hist.values():
                    del v[::2]
        now = time.monotonic()
        if now - self._plot_at < 0.5 or len(hist["t"]) < 2:
            return
        self._plot_at = now
        ts = np.array(hist["t"])
        self.gui["plot_H"].data = (ts, np.array(hist["H"]))
        self.gui["plot_d"].data = (ts, np.array(hist["d"]))


_BUTTONS = {"play", "pause", "step", "reset", "add_peak", "remove_peak", "hold", "link_set",
            "link_clear"}


def _heat(v: np.ndarray) -> np.ndarray:
    """A light yellow-to-red ramp for the priority density, ``(..., 3)`` uint8."""
    stops = np.array([[255, 255, 229], [254, 227, 145], [254, 153, 41], [217, 72, 1],
                      [127, 39, 4]], dtype=float)
    x = np.clip(v, 0, 1) * (len(stops) - 1)
    i = np.minimum(x.astype(int), len(stops) - 2)
    f = (x - i)[..., None]
    return ((1 - f) * stops[i] + f * stops[i + 1]).astype(np.uint8)
