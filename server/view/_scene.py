"""One run drawn into the Viser scene: its node handles by name and the per-layer updates
from each snapshot (field, density, cells, agents, trails, links, badges, search, peaks).

A snapshot comes either from a live run (``draw``: its snapshot dict, ``sim.Observation``
and params) or from a replayed frame (``draw_frame``: a ``ReplayFrame``'s state, cells
rings, exact boundaries, density grid and maps); both go through the same layers, only the
density, the cells and the maps differ in where they come from.

Every assignment to a handle is a message to every client, so a layer is created once and
then only the properties that change are assigned; layers whose inputs did not change (the
density, the search map) are not redrawn. The arrays come from ``_geometry``. Dragging a
peak's control is an operator edit: it goes through the view's edit path.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np

from covcon import sim

from ..replay import ReplayFrame
from ..runs import LiveRun
from . import _geometry as geo
from ._edits import Edits
from ._labels import link_tag

__all__ = ["Scene"]

#: models drawn as UAVs: the engine's rotorcraft (the others drive on the ground)
UAV_MODELS = frozenset(m for m in sim.MODEL_NAMES if sim.make_model(m).airborne)
CELL_PIXELS = 192  # label raster down-sampled to this many pixels along its longer side
# curved boundaries traced on a lattice this fine, drawn within a quarter of its step (their
# vertices exact: sim.Boundaries)
BOUNDARY_LATTICE = 192
CELL_PERIOD = 0.1  # s: traced cells redrawn at most this often while a run runs
DENSITY_PIXELS = 128
TRAIL_SAMPLES = 60
TRAIL_JUMP = 4  # replayed frames further apart than this many trail samples: a new trail
CAMERA_FOV = np.radians(50.0)  # the initial camera: vertical field of view,
CAMERA_ELEVATION = np.radians(55.0)  # and its angle above the field's plane
SEARCH = (217, 70, 239)  # the search team: vehicles, plans, regions, map


class Scene:
    """The scene of one run: ``draw_field`` once, ``draw`` each new snapshot of the live run
    (or ``draw_frame`` each replayed frame), ``remove`` when the view moves on to another run
    (or another field).

    ``field`` is the run's field; ``run`` the live run (None for a run known only from the
    store): its altitude set-points frame the camera, its maps are drawn live and its peaks
    can be dragged (an edit of that run).

    ``nodes`` maps names to Viser handles (at ``/name``; the field's under ``/field``). It
    also keeps what it drew last (for tests): ``density (ny, nx)`` (row 0 at y0) over
    ``density_extent``, for raster cells ``cell_owner (ny, nx)`` (an index into the
    snapshot's agents, -1 neutral, -2 outside) and ``cell_area (N,)`` m^2, and the cells'
    exact outlines ``boundaries`` (``sim.Boundaries``, owners indexing the active agents).
    """

    def __init__(self, server: Any, run_id: str, field: sim.Field, edits: Edits,
                 trail_s: float, run: LiveRun | None = None) -> None:
        self.server = server
        self.run_id = run_id
        self.field = field
        self.run = run
        self.edits = edits
        self.trail_s = trail_s
        self.nodes: dict[str, Any] = {}
        self.density: np.ndarray | None = None
        self.density_extent: geo.Extent | None = None
        self.cell_owner: np.ndarray | None = None
        self.cell_area: np.ndarray | None = None
        self.boundaries: sim.Boundaries | None = None
        self._peaks_drawn: Any = None  # the peaks (a frame: its density key) drawn
        self._map_version: Any = None
        self._trail_t: deque[float] = deque(maxlen=TRAIL_SAMPLES)
        self._trail_p: deque[np.ndarray] = deque(maxlen=TRAIL_SAMPLES)
        self._last_t = -np.inf
        self._frame_t: float | None = None  # the replayed frame drawn last, s
        self._glyph_kinds: dict[str, int] | None = None
        self._cell_count = 0
        self._cells_at = -np.inf  # time.monotonic() of the last cells drawn
        self._peak_pos: dict[int, tuple[float, float, float]] = {}
        self._dragging: set[int] = set()
        x0, y0, x1, y1 = field.bounds
        self.size = max(x1 - x0, y1 - y0)  # every size in the scene scales with the field
        self.z_eps = 0.002 * self.size  # layers stack this far apart
        # two vertices no face uses, at the field's corners a layer up, end each cell fill:
        # three.js draws translucent meshes far to near by their geometry's bounding
        # sphere, and a fill far from the camera was drawn before the density (centred on
        # the field) and hid it where it wrote its depth first; with these, every fill's
        # sphere is centred a layer above the density's, so the density goes first
        self.fill_anchors = np.array([[x0, y0, self.z_eps], [x1, y1, self.z_eps]])
        self.camera: geo.Camera | None = None  # the camera that frames it (draw_field)

    def clear_trails(self) -> None:
        """Forget the trails (between the live run and its replayed frames: neither's
        positions belong to the other's trail)."""
        self._trail_t.clear()
        self._trail_p.clear()
        self._last_t = -np.inf
        self._frame_t = None
        self._drop("trails")

    def remove(self) -> None:
        for h in self.nodes.values():
            h.remove()
        self.nodes.clear()

    def draw_field(self, snap: dict) -> None:
        """The static parts: the field's outline and obstacles, and the camera's start
        (framing the field and the heights of ``snap``)."""
        field = self.field
        sc = self.server.scene
        outline = geo.lift(geo.polyline(np.array(field.polygon), closed=True), 0.0)
        self.nodes["field"] = sc.add_line_segments("/field/outline", outline, (17, 24, 39),
                                                   thickness=0.004 * self.size)
        for k, ob in enumerate(field.obstacles):
            v, f = geo.prism(np.array(ob), 0.04 * self.size)
            self.nodes[f"obstacle{k}"] = sc.add_mesh_simple(f"/field/obstacle{k}", v, f,
                                                            color=(75, 85, 99))
        self.camera = geo.camera(field.bounds, CAMERA_FOV, CAMERA_ELEVATION, self._top(snap))
        cam = self.server.initial_camera  # new clients start (and "Reset View" returns) here
        cam.fov, cam.near, cam.far = self.camera.fov, self.camera.near, self.camera.far
        cam.position, cam.look_at = self.camera.position, self.camera.look_at

    def _top(self, snap: dict) -> float:
        """How high the scene reaches, m: the agents' altitudes (and a live run's altitude
        set-points), the search vehicles' layer, the obstacles."""
        heights = [a["z"] for a in snap["agents"]]
        state = getattr(self.run, "state", None)
        if state is not None:
            heights += np.asarray(state.altitude_setpoints, dtype=float).tolist()
        if snap.get("search"):
            heights.append(0.08 * self.size)
        if self.field.obstacles:
            heights.append(0.04 * self.size)
        return float(max(heights, default=0.0))

    def draw(self, snap: dict, obs: sim.Observation, params: sim.Params) -> None:
        """Bring every layer up to this snapshot of the live run (call inside
        ``server.atomic()``)."""
        agents = snap["agents"]
        self._draw_density(snap, params)
        # tracing curved cells costs about as much as the rest of a redraw: while the run
        # runs they follow at up to 1 / CELL_PERIOD Hz; a paused run's are always current
        now = time.monotonic()
        traced = obs.cells is not None and obs.cells.polygons is None
        if not traced or snap["status"] != "running" or now - self._cells_at >= CELL_PERIOD:
            self._draw_cells(obs, params, agents)
            self._cells_at = now
        map_layer = getattr(self.run, "map_layer", None)
        self._draw_rest(snap, map_layer, editable=True)

    def draw_frame(self, frame: ReplayFrame, snap: dict | None = None) -> None:
        """Bring every layer up to a replayed frame (``snap``: its state as a dict, by
        default ``frame.state``'s JSON); its peaks are not offered for dragging (call
        inside ``server.atomic()``)."""
        snap = frame.state.model_dump(mode="json") if snap is None else snap
        # a trail follows frames played forward; a jump (the slider moved, back or far on)
        # starts it again: a straight line across the jump is no path the agents took
        if self._frame_t is not None and not (
                0 <= frame.t - self._frame_t <= TRAIL_JUMP * self.trail_s / TRAIL_SAMPLES):
            self.clear_trails()
        self._frame_t = frame.t
        self._draw_density_grid(frame)
        self._draw_rings(frame, len(snap["agents"]))
        if frame.maps is None:  # (a frame before a mission's search began: no map yet)
            self._drop("search/map")
            self._map_version = None
        self._draw_rest(snap, (lambda: frame.maps), editable=False)

    def _draw_rest(self, snap: dict, map_layer: Callable[[], Any] | None,
                   editable: bool) -> None:
        """The layers drawn from the snapshot alone (and a mission's maps)."""
        agents = snap["agents"]
        n = len(agents)
        p = np.array([a["p"] for a in agents], dtype=float).reshape(n, 2)
        z = np.array([a["z"] for a in agents], dtype=float)
        p3 = np.column_stack([p, z])
        cols = geo.colours(n)
        self._draw_agents(agents, p3, cols)
        self._draw_trails(snap, p3, cols)
        self._draw_links(snap, agents, p3)
        self._draw_badges(agents, p3)
        self._draw_search(snap, map_layer)
        self._draw_peaks(snap, editable)

    # --- nodes -------------------------------------------------------------------------
    def _put(self, name: str, make: Callable[[], Any], **props: Any) -> Any:
        """Create a node once, then only assign the props that change."""
        h = self.nodes.get(name)
        if h is None:
            h = self.nodes[name] = make()
            return h
        for k, v in props.items():
            setattr(h, k, v)
        return h

    def _fill(self, name: str, v: np.ndarray, f: np.ndarray, col: Any) -> None:
        """A translucent cell fill of vertices ``v (K, 3)`` m and faces ``f (T, 3)`` (and
        the :attr:`fill_anchors` after them); a fill there is only updated."""
        verts = np.vstack([v, self.fill_anchors]).astype(np.float32)
        h = self.nodes.get(name)
        if h is None:
            self.nodes[name] = self.server.scene.add_mesh_simple(
                f"/{name}", verts, f, color=col, opacity=0.45, side="double",
                # (flat fills shadowing themselves turn grey: shadow acne of Viser's
                # default lights on a field about the origin)
                material="toon3", cast_shadow=False, receive_shadow=False)
            return
        # only what changed: each assignment is a message to every client
        if len(h.vertices) != len(verts):
            h.faces = f.astype(np.uint32)
        h.vertices = verts
        if h.color != col:
            h.color = col

    def _drop(self, name: str) -> None:
        h = self.nodes.pop(name, None)
        if h is not None:
            h.remove()

    def _drop_all(self, prefix: str) -> None:
        for name in [k for k in self.nodes if k.startswith(prefix)]:
            self._drop(name)

    def _segments(self, name: str, segs: np.ndarray, colour: Any, thickness: float) -> None:
        if len(segs) == 0:
            self._drop(name)
            return
        segs = np.asarray(segs, dtype=np.float32)
        col = np.asarray(colour, dtype=np.uint8)
        self._put(name, lambda: self.server.scene.add_line_segments(
            f"/{name}", segs, col, thickness=thickness), points=segs, colors=col)

    def _image(self, name: str, raster: np.ndarray, extent: geo.Extent, z: float) -> None:
        img, w, h, pos = geo.flat_image(raster, extent, z)
        self._put(name, lambda: self.server.scene.add_image(
            f"/{name}", img, w, h, format="png", position=pos), image=img, position=pos)

    def _labels(self, prefix: str, items: list[tuple[str, np.ndarray]]) -> None:
        for k, (text, at) in enumerate(items):
            name = f"{prefix}{k}"
            pos = tuple(float(x) for x in at)
            self._put(name, partial(self.server.scene.add_label, f"/{name}", text,
                                    position=pos, font_screen_scale=0.7),
                      text=text, position=pos)
        self._drop_from(prefix, len(items))

    def _drop_from(self, prefix: str, k: int) -> None:
        """Drop the numbered nodes ``prefix{k}``, ``prefix{k+1}``, ... there are."""
        while f"{prefix}{k}" in self.nodes:
            self._drop(f"{prefix}{k}")
            k += 1

    # --- layers ------------------------------------------------------------------------
    def _draw_density(self, snap: dict, params: sim.Params) -> None:
        if snap["peaks"] == self._peaks_drawn and "density" in self.nodes:
            return
        values, inside, extent = geo.density_raster(params, DENSITY_PIXELS)
        self.density, self.density_extent = values, extent
        self._image("density", geo.density_texture(values, inside), extent, 0.0)
        self._peaks_drawn = snap["peaks"]  # only once drawn: a failed draw is retried

    def _draw_density_grid(self, frame: ReplayFrame) -> None:
        """A frame's density grid (NaN outside the free area), redrawn when it changed."""
        if frame.density is None:
            self._drop("density")
            self.density = self.density_extent = None
            self._peaks_drawn = None
            return
        values, extent = frame.density
        key = ("frame", frame.state.density_version, extent)
        if key == self._peaks_drawn and "density" in self.nodes:
            return
        inside = np.isfinite(values)
        values = np.where(inside, values, 0.0)
        self.density, self.density_extent = values, extent
        self._image("density", geo.density_texture(values, inside), extent, 0.0)
        self._peaks_drawn = key

    def _draw_rings(self, frame: ReplayFrame, n: int) -> None:
        """A frame's cells: each agent's outer ring filled (triangulated: a curved cell
        need not be convex) in its colour, every exact boundary outlined."""
        z = self.z_eps
        self._drop("cells/raster")
        self.cell_owner = self.cell_area = None
        count = 0
        for i, ring in enumerate(frame.cells):
            name = f"cells/{i}"
            if len(ring) < 3:
                self._drop(name)
                continue
            count = i + 1
            self._fill(name, *geo.triangulate(ring, z), geo.colour(i))
        for k in range(count, max(self._cell_count, n)):
            self._drop(f"cells/{k}")
        self._cell_count = count
        b = self.boundaries = frame.boundaries
        if b is None:
            self._drop("cells/boundary")
            return
        segs = b.simplified(0.25 * self.size / BOUNDARY_LATTICE).segments()
        self._segments("cells/boundary", geo.lift(segs, 2 * z), (55, 65, 81),
                       0.0025 * self.size)

    def _draw_cells(self, obs: sim.Observation, params: sim.Params, agents: list) -> None:
        c = obs.cells
        active = [i for i, a in enumerate(params.agents) if a.active]
        if c is None or c.n != len(active):
            self._drop_all("cells")
            self.cell_owner = self.boundaries = None
            return
        z = self.z_eps
        if c.polygons is not None:
            self._drop("cells/raster")
            for k, poly in enumerate(c.polygons):
                name = f"cells/{k}"
                if len(poly) < 3:
                    self._drop(name)
                    continue
                self._fill(name, *geo.fan(poly, z), geo.colour(active[k]))
            for k in range(len(c.polygons), self._cell_count):
                self._drop(f"cells/{k}")
            self._cell_count = len(c.polygons)
            self.cell_owner = None
            self.cell_area = None  # (raster cells only)
            self.boundaries = c.boundaries()  # the polygons themselves
            segs = self.boundaries.segments()
        else:
            for k in range(self._cell_count):
                self._drop(f"cells/{k}")
            self._cell_count = 0
            assert c.labels is not None and c.grid is not None  # the raster method sets both
            lab, extent, pixel = geo.downsample(c.labels, c.grid, CELL_PIXELS)
            owner = geo.owners(lab, active)
            self.cell_owner = owner
            self.cell_area = geo.cell_areas(owner, len(agents), pixel)
            self._image("cells/raster", geo.owner_texture(owner, len(agents)), extent, z)
            # Apollonius circles, hyperbola branches and their weighted kin, exactly
            self.boundaries = c.boundaries(BOUNDARY_LATTICE)
            segs = self.boundaries.simplified(0.25 * self.size / BOUNDARY_LATTICE).segments()
        self._segments("cells/boundary", geo.lift(segs, 2 * z), (55, 65, 81),
                       0.0025 * self.size)

    def _draw_agents(self, agents: list, p3: np.ndarray, cols: np.ndarray) -> None:
        kinds = np.array(["uav" if a["model"] in UAV_MODELS else "ugv" for a in agents])
        yaw = np.array([a["yaw"] for a in agents], dtype=float)
        held = np.array([a["mode"] == "hold" or a["health"] == 0 for a in agents], dtype=bool)
        col = cols.copy()
        col[held] = geo.NEUTRAL
        for kind in ("uav", "ugv"):
            sel = kinds == kind
            name = f"agents/{kind}"
            if not sel.any():
                self._drop(name)
                continue
            pos = (p3[sel] + [0, 0, self.z_eps * 3]).astype(np.float32)
            wxyz = geo.yaw_wxyz(yaw[sel]).astype(np.float32)
            if self._glyph_kinds is not None and self._glyph_kinds[kind] != int(sel.sum()):
                self._drop(name)  # the team changed size: a new batch
            v, f = geo.glyph(kind, 0.025 * self.size)
            self._put(name, partial(self.server.scene.add_batched_meshes_simple,
                                    f"/{name}", v, f, batched_wxyzs=wxyz,
                                    batched_positions=pos, batched_colors=col[sel],
                                    lod="off"),
                      batched_positions=pos, batched_wxyzs=wxyz, batched_colors=col[sel])
        self._glyph_kinds = {k: int((kinds == k).sum()) for k in ("uav", "ugv")}
        c3 = np.array([[*a["centroid"], 0.0] for a in agents], dtype=float).reshape(-1, 3)
        c3[:, 2] = 3 * self.z_eps
        self._put("centroids", lambda: self.server.scene.add_point_cloud(
            "/centroids", c3.astype(np.float32), cols, point_size=0.012 * self.size,
            point_shape="diamond", precision="float32"),
            points=c3.astype(np.float32), colors=cols)
        ground = np.column_stack([p3[:, :2], np.full(len(p3), 2.5 * self.z_eps)])
        # the collision radius of each body (dotted grey), and uncertainty discs (red) of
        # the agents the others see late: r = v_max * age
        body = np.array([a["body_radius"] for a in agents], dtype=float)
        self._segments("collision", geo.circles(ground[body > 0], body[body > 0], 20),
                       (107, 114, 128), 0.002 * self.size)
        unc = np.array([a["uncertainty"] for a in agents], dtype=float)
        self._segments("uncertainty", geo.circles(ground[unc > 0], unc[unc > 0], 32),
                       geo.RED, 0.003 * self.size)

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
            self._drop("trails")  # (cleared: a reset, a replayed frame before the last)
            return
        segs, col = geo.trail_segments(np.stack(self._trail_p), cols)
        self._segments("trails", segs, col, 0.002 * self.size)

    def _draw_links(self, snap: dict, agents: list, p3: np.ndarray) -> None:
        index = {a["id"]: i for i, a in enumerate(agents)}
        rc = snap["partition"].get("comm_range")
        grey, red, labels = [], [], []
        faulty = [i for i, a in enumerate(agents) if a["faulty"]]
        if rc is not None and len(p3) > 1:
            ok, bad = geo.comm_links(p3, rc, faulty)
            grey.append(ok)
            red.append(bad)
        for link in snap["links"]:
            a, b = index.get(link["source"]), index.get(link["target"])
            if a is None or b is None:
                continue
            red.append(np.stack([p3[a], p3[b]])[None])
            labels.append((f"{link['source']}->{link['target']} {link['delay']:.2f} s",
                           (p3[a] + p3[b]) / 2))
        for i in faulty:  # every link of a faulty agent is delayed
            labels.append((f"{agents[i]['id']} faulty {agents[i]['delay']:.2f} s",
                           p3[i] + [0, 0, 0.03 * self.size]))
        self._segments("links/ok", np.concatenate(grey) if grey else np.zeros((0, 2, 3)),
                       (148, 163, 184), 0.0015 * self.size)
        self._segments("links/faulty", np.concatenate(red) if red else np.zeros((0, 2, 3)),
                       geo.RED, 0.004 * self.size)
        self._labels("links/label", labels[:40])

    def _draw_badges(self, agents: list, p3: np.ndarray) -> None:
        items = []
        for i, a in enumerate(agents):
            tags = []
            if a["mode"] == "hold":
                tags.append("HOLD")
            if tag := link_tag(a):
                tags.append(tag)
            if a["health"] < 1:
                tags.append(f"h {a['health']:.2f}")
            if tags or len(agents) <= 12:
                items.append((" ".join([a["id"], *tags]), p3[i] + [0, 0, 0.04 * self.size]))
        self._labels("badges/", items[:60])

    def _draw_search(self, snap: dict, map_layer: Callable[[], Any] | None) -> None:
        search = snap.get("search")
        if not search:
            self._drop_all("search")
            return
        veh = search.get("vehicles") or []
        z = 0.08 * self.size
        if veh:
            pos = np.array([[*v["p"], z] for v in veh], dtype=np.float32)
            wxyz = geo.yaw_wxyz([v.get("yaw", 0.0) for v in veh]).astype(np.float32)
            if "search/vehicles" in self.nodes and len(
                    self.nodes["search/vehicles"].batched_positions) != len(veh):
                self._drop("search/vehicles")
            g, f = geo.glyph("uav", 0.035 * self.size)
            self._put("search/vehicles", lambda: self.server.scene.add_batched_meshes_simple(
                "/search/vehicles", g, f, batched_wxyzs=wxyz, batched_positions=pos,
                batched_colors=SEARCH, lod="off"),
                batched_positions=pos, batched_wxyzs=wxyz)
        # a plan starts at its vehicle (SearchVehicleOut.plan)
        plans = [geo.polyline(np.array(v["plan"], dtype=float))
                 for v in veh if len(v.get("plan") or ()) >= 2]
        segs = geo.lift(np.concatenate(plans), z) if plans else np.zeros((0, 2, 3))
        self._segments("search/plans", segs, SEARCH, 0.004 * self.size)
        targets = search.get("targets") or []
        if targets:
            det = search.get("detected") or [False] * len(targets)
            t3 = np.array([[*t, 4 * self.z_eps] for t in targets], dtype=np.float32)
            col = np.array([(22, 163, 74) if d else geo.RED for d in det], dtype=np.uint8)
            self._put("search/targets", lambda: self.server.scene.add_point_cloud(
                "/search/targets", t3, col, point_size=0.02 * self.size, point_shape="circle",
                precision="float32"), points=t3, colors=col)
        regions = [geo.polyline(geo.rectangle(r), closed=True)
                   for r in search.get("regions") or []]
        self._segments("search/regions", geo.lift(np.concatenate(regions), 3 * self.z_eps)
                       if regions else np.zeros((0, 2, 3)), SEARCH, 0.003 * self.size)
        if map_layer is None or search.get("version") == self._map_version:
            return
        self._map_version = search.get("version")
        layer = map_layer()
        if layer is None:
            return
        values, extent = layer
        self._image("search/map", geo.map_texture(values, SEARCH), extent, 1.5 * self.z_eps)

    def _draw_peaks(self, snap: dict, editable: bool = True) -> None:
        """One x-y transform control per priority peak (drag it: the density follows); none
        in a read-only view, nor for a replayed frame."""
        live = editable and self.run is not None and not self.edits.read_only
        peaks = snap["peaks"] if live else []
        for k, pk in enumerate(peaks):
            name = f"peaks/{k}"
            pos = (float(pk["mean"][0]), float(pk["mean"][1]), 6 * self.z_eps)
            if name not in self.nodes:
                h = self.server.scene.add_transform_controls(
                    f"/{name}", scale=0.12 * self.size, active_axes=(True, True, False),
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
        self._drop_from("peaks/", len(peaks))

    def _peak_moved(self, k: int, event: Any) -> None:
        """A peak's control moved: apply the newest pose (drags send many; latest wins)."""
        phase = getattr(event, "phase", "update")
        if phase == "start":
            self._dragging.add(k)
            return
        if phase == "end":
            self._dragging.discard(k)
        x, y = (float(v) for v in event.target.position[:2])
        run = self.run
        if run is None:
            return
        peaks = [dict(pk) for pk in run.snapshot["peaks"]]
        if k >= len(peaks):
            return
        peaks[k]["mean"] = [x, y]
        self.edits.submit_latest(run, lambda r: r.cmd_density(peaks, source="viser"))
