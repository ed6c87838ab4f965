"""The operator's 3D view: one Viser server that follows a live run, or a replayed frame of
any stored run (the console's time slider).

``View`` owns the Viser server's lifecycle, which run is drawn (the newest live run, or the
one ``follow`` names) and the view thread: it polls the drawn run's ``version`` (up to
``rate`` Hz) and redraws from its published ``snapshot`` and ``obs`` in one atomic batch.
``show_frame`` hands it a replayed frame instead (pickled ``ReplayFrame``, computed by the
replay service's worker process, unpickled and drawn on the view thread): it is drawn once
and stays until ``follow`` (or a newer frame) replaces it; meanwhile the panel offers no
edits.
It composes the scene (``_scene``), the control panel (``_gui``) and the edit path
(``_edits``). It never touches engine state: every operator edit made in the view goes
through the run's commands on its worker, so it is recorded as an event and every other
operator, REST or view, sees it.
"""

from __future__ import annotations

import logging
import pickle
import threading
import time
from typing import Any

import numpy as np

from covcon import sim

from .._vocab import LIVE_STATUSES
from ..replay import ReplayFrame
from ..runs import LiveRun, RunManager
from ._edits import Edits
from ._geometry import Camera, Extent
from ._gui import NEWEST, Panel
from ._scene import Scene

__all__ = ["View"]

log = logging.getLogger("covcon.view")


class View:
    """A Viser server drawing one live run (the newest, or the one ``follow`` names).

    ``sync()`` draws the followed run once if it changed (the view thread calls it; tests may
    call it directly after ``start(thread=False)``). Scene handles stay reachable for tests
    as ``view.nodes`` (name -> handle) and the GUI's as ``view.gui``; ``message`` is the
    last edit's error ("" after a successful one).
    """

    def __init__(self, runs: RunManager, host: str = "127.0.0.1", port: int = 8080,
                 rate: float = 50.0, trail_s: float = 10.0, read_only: bool = False) -> None:
        self.runs = runs
        self.host = host
        self.requested_port = port
        self.rate = rate
        self.trail_s = trail_s
        self.server: Any = None
        self.port: int | None = None
        self.pushes = 0  # scene updates sent
        self.last_push: tuple[int, float] = (-1, 0.0)  # (run version drawn, perf_counter)
        self.message = ""
        self._follow: str | None = None  # None: the newest live run
        # the replayed frame asked for (run id, epoch, step, t), its pickle until the view
        # thread takes it, the frame drawn; and the newest request applied (a PUT /view
        # whose frame comes back after a newer request does not replace it)
        self._shown: tuple[str, int, int, float] | None = None
        self._pending: bytes | None = None
        self._frame: ReplayFrame | None = None
        self._ticket = 0
        self._applied = 0
        self._ask_lock = threading.Lock()
        self.frame_draw_s: list[float] = []  # per replayed frame drawn: unpickle + draw, s
        self._run: LiveRun | None = None
        self._seen = -1
        self._scene: Scene | None = None  # the drawn run's
        self._framed: Camera | None = None  # the camera the open views were framed with
        self._panel: Panel | None = None  # once started
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.RLock()  # one sync at a time
        self._edits = Edits(self._say, read_only)  # read-only: no controls, no edits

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
        self.server.on_client_connect(self._connected)
        self._panel = Panel(self.server, self._edits, self._set_follow)
        # the console embeds the view in a small frame: the panel starts as a bar, one
        # click opens it (replayed to every client that connects)
        self.server.gui.main_panel.minimize()
        if thread:
            self._thread = threading.Thread(target=self._loop, name="covcon-view", daemon=True)
            self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._edits.close()
        if self.server is not None:
            self.server.stop()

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

    # --- which run -----------------------------------------------------------------------
    def ticket(self) -> int:
        """A number for a request about to change what is drawn: of two requests, the one
        that took the later ticket wins, whichever is applied last."""
        with self._ask_lock:
            self._ticket += 1
            return self._ticket

    def follow(self, run_id: str | None, ticket: int | None = None) -> None:
        """Draw this live run from now on (None: always the newest live run), leaving a
        replayed frame."""
        if run_id is not None:
            self.runs.get(run_id)  # NotFound for unknown / stored-only runs
        ticket = self.ticket() if ticket is None else ticket
        with self._ask_lock:
            if ticket < self._applied:
                return
            self._applied = ticket
            self._follow = run_id
            self._shown = self._pending = None
        with self._lock:
            self._show_runs()

    def show_frame(self, run_id: str, meta: tuple[int, int, float], data: bytes,
                   ticket: int | None = None) -> bool:
        """Draw this replayed frame of ``run_id`` (``meta``: its epoch, step and t; ``data``
        the pickled ``ReplayFrame``) until ``follow`` or a newer frame; False (nothing
        changes) when a request with a later ticket was applied meanwhile. Cheap: the view
        thread unpickles and draws it."""
        ticket = self.ticket() if ticket is None else ticket
        with self._ask_lock:
            if ticket < self._applied:
                return False
            self._applied = ticket
            self._follow = run_id
            self._shown = (run_id, int(meta[0]), int(meta[1]), float(meta[2]))
            self._pending = data
        return True

    @property
    def shown(self) -> tuple[str, int, int, float] | None:
        """The replayed frame asked for: (run id, epoch, step, t s); None: live."""
        return self._shown

    def _set_follow(self, run_id: str | None) -> None:
        """The operator picked a run in the panel (one of those it offers; its menu is off
        while a replayed frame is shown: the console leads)."""
        if self._shown is None:
            self._follow = run_id

    @property
    def following(self) -> str | None:
        """The run asked for (None: the newest live run)."""
        return self._follow

    @property
    def run_id(self) -> str | None:
        """The run drawn now (a replayed frame's, while one is shown)."""
        shown = self._shown
        if shown is not None:
            return shown[0]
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
        pool = active or runs
        return pool[-1] if pool else None

    def _show_runs(self) -> None:
        """Offer the live runs (and the followed one) in the panel's run dropdown."""
        if self._panel is None or self._panel.replaying:
            return
        ids = (NEWEST, *[r.id for r in self.runs.live.values() if r.status in LIVE_STATUSES])
        if self._follow is not None and self._follow not in ids:
            ids = (*ids, self._follow)
        self._panel.show_runs(ids, self._follow)

    # --- drawing -----------------------------------------------------------------------
    def sync(self, force: bool = False) -> bool:
        """Draw the followed run if it changed since the last call (or the replayed frame
        asked for, once); True if it drew."""
        with self._lock:
            with self._ask_lock:
                data, self._pending = self._pending, None
                replaying = self._shown is not None
            if data is not None:
                return self._draw_frame(data)
            if replaying:
                return False  # (the frame drawn stays)
            if self._frame is not None:  # back from a replay: the live run again
                self._frame = None
                if self._panel is not None:
                    self._panel.show(self._run)
                if self._scene is not None:
                    with self.server.atomic():
                        self._scene.clear_trails()
                force = True
            run = self._target()
            if run is not self._run:
                self._switch(run)
                force = True
            if run is None:
                self._show_runs()
                return False
            version = run.version
            if version == self._seen and not force:
                return False
            scene, panel = self._scene, self._panel
            assert scene is not None and panel is not None  # (started, drawing a run)
            snap, obs, params = run.snapshot, run.obs, run.obs_params
            with self._edits.quiet():
                with self.server.atomic():
                    scene.draw(snap, obs, params)
                self._show_runs()
                panel.sync(run, snap)
            self.server.flush()
            self._seen = version
            self.pushes += 1
            self.last_push = (version, time.perf_counter())
            return True

    def _draw_frame(self, data: bytes) -> bool:
        """Draw a replayed frame (its run's scene kept when it is the one drawn)."""
        t0 = time.perf_counter()
        frame: ReplayFrame = pickle.loads(data)
        snap = frame.state.model_dump(mode="json")
        field = sim.Field(polygon=tuple(map(tuple, snap["field"]["polygon"])),
                          obstacles=tuple(tuple(map(tuple, ob))
                                          for ob in snap["field"]["obstacles"]))
        run_id = frame.state.run_id
        if self._scene is None or self._scene.run_id != run_id or self._scene.field != field:
            self._new_scene(run_id, field, snap, self.runs.live.get(run_id))
        self._run = None  # (back live, the run is switched to again: its scene kept)
        scene, panel = self._scene, self._panel
        assert scene is not None and panel is not None
        with self._edits.quiet():
            with self.server.atomic():
                if self._frame is None:  # (from the live run)
                    scene.clear_trails()
                scene.draw_frame(frame, snap)
            panel.show_frame(frame, snap)
        self.server.flush()
        self._frame = frame
        self._seen = -1
        self.pushes += 1
        self.last_push = (-1, time.perf_counter())
        self.frame_draw_s.append(self.last_push[1] - t0)
        del self.frame_draw_s[:-1000]
        return True

    def _switch(self, run: LiveRun | None) -> None:
        """A new run: clear its predecessor's scene and draw the static parts (the scene
        kept when it is this run's, drawn for a replayed frame of it)."""
        self._run = run
        self._seen = -1
        if self._panel is not None:
            self._panel.show(run)
        if run is None:
            if self._scene is not None:
                self._scene.remove()
            self._scene = None
        elif self._scene is None or self._scene.run_id != run.id or \
                self._scene.field != run.params.field:
            self._new_scene(run.id, run.params.field, run.snapshot, run)
        else:
            self._scene.run = run
        self._show_runs()

    def _new_scene(self, run_id: str, field: sim.Field, snap: dict,
                   run: LiveRun | None) -> None:
        """Clear the scene drawn, start this run's and draw its static parts."""
        if self._scene is not None:
            self._scene.remove()
        self._scene = Scene(self.server, run_id, field, self._edits, self.trail_s, run)
        self._scene.draw_field(snap)
        cam = self._scene.camera
        if cam is not None and cam != self._framed:
            # a new field (or new heights): every open view frames it. The initial
            # camera (draw_field) only moves clients that connect from now on.
            self._framed = cam
            for client in self.server.get_clients().values():
                _frame(client.camera, cam)

    def _connected(self, client: Any) -> None:
        """A new client: the initial camera placed it; let it dolly out as far as the
        framed field's clipping allows."""
        cam = self._framed
        if cam is not None:
            client.camera.max_orbit_distance = cam.max_orbit

    # --- for tests and the API -----------------------------------------------------------
    @property
    def nodes(self) -> dict[str, Any]:
        """The scene's handles by name ({} while no run is drawn)."""
        return {} if self._scene is None else self._scene.nodes

    @property
    def gui(self) -> dict[str, Any]:
        """The control panel's handles by name ({} before ``start``)."""
        return {} if self._panel is None else self._panel.handles

    @property
    def density(self) -> np.ndarray | None:
        """The density as drawn ``(ny, nx)``, row 0 at y0, over ``density_extent``."""
        return None if self._scene is None else self._scene.density

    @property
    def density_extent(self) -> Extent | None:
        return None if self._scene is None else self._scene.density_extent

    @property
    def boundaries(self) -> sim.Boundaries | None:
        """The drawn cells' exact outlines (``sim.Boundaries``), None without cells."""
        return None if self._scene is None else self._scene.boundaries

    @property
    def cell_owner(self) -> np.ndarray | None:
        """Raster cells: per drawn pixel an index into the snapshot's agents, -1, -2."""
        return None if self._scene is None else self._scene.cell_owner

    @property
    def cell_area(self) -> np.ndarray | None:
        """Raster cells: the area ``(N,)`` m^2 each agent owns as drawn."""
        return None if self._scene is None else self._scene.cell_area

    def wait_edits(self, timeout: float = 30.0) -> None:
        """Block until every edit made in the view so far has been applied (tests)."""
        self._edits.wait(timeout)

    def _say(self, text: str) -> None:
        self.message = text
        if self._panel is not None:
            self._panel.say(text)


def _frame(camera: Any, cam: Camera) -> None:
    """Put a client's camera (a Viser ``CameraHandle``) where ``cam`` frames the field."""
    camera.fov = cam.fov
    camera.near, camera.far = cam.near, cam.far
    camera.max_orbit_distance = max(cam.max_orbit, camera.min_orbit_distance)
    camera.up_direction = cam.up
    camera.position = cam.position  # (moves look_at along: set it after)
    camera.look_at = cam.look_at
