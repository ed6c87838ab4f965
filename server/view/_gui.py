"""The view's control panel: its GUI handles (run, partition, density, agent, link, plots),
their callbacks turned into run commands through the view's edit path, and the syncing of
their values from the drawn run's snapshot.

Values written while syncing are written quietly (``Edits.quiet``), so they are not sent
back as edits; a control is rewritten only when the run's value changed, so an operator's
half-done drag is not fought.

While the view shows a replayed frame (the console's time slider) the panel says so
("replay: step k, t = ... s") and offers no edits: every control is disabled (an edit of the
frame shown would change the run's newest state, not what is seen), and so is the run menu
(the console leads); leaving the replay in the console gives them back.

A read-only panel (``Edits.read_only``) has the run's status and the plots only: no
controls, no run menu. Viser's share button (any client could ask it for a public tunnel
to the view) is hidden and its request ignored in every case.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from covcon import sim

from ..runs import LiveRun
from ._edits import Edit, Edits
from ._labels import link_text

__all__ = ["NEWEST", "Panel"]

NEWEST = "newest"  # the run dropdown's entry for "always the newest live run"
SPEEDS = ("0.5", "1", "2", "5", "10", "max")
BUTTONS = {"play", "pause", "step", "reset", "add_peak", "remove_peak", "hold", "link_set",
           "link_clear"}
PLOT_PERIOD = 0.5  # s between plot updates
PLOT_SAMPLES = 3000  # then every other sample is dropped
REPLAYING = ("*Replaying a stored frame: no edits here meanwhile (leave the replay in the "
             "console to edit the run's newest state).*")
READ_ONLY = ("*Read-only view: a token guards the edits (or the server listens beyond "
             "loopback); change the run in the console.*")


class Panel:
    """The GUI of one view; ``handles`` maps control names to Viser handles.

    ``follow(run_id)`` is called when the operator picks a run (None: the newest); every
    other control edits ``run``, the run drawn now (``show`` sets it).
    """

    def __init__(self, server: Any, edits: Edits,
                 follow: Callable[[str | None], None]) -> None:
        self.edits = edits
        self.run: LiveRun | None = None
        self.replaying = False  # a replayed frame is shown: no edits
        self.handles: dict[str, Any] = {}
        self._follow = follow
        self._reset()
        _no_share(server)
        self._build(server.gui)
        if not edits.read_only:
            self._wire()

    def _reset(self) -> None:
        self._hist: dict[str, list[float]] = {"t": [], "H": [], "d": []}
        self._plot_at = 0.0
        self._synced: dict[str, Any] = {}

    def show(self, run: LiveRun | None) -> None:
        """Edit this run from now on, forgetting its predecessor's plots and values."""
        self.run = run
        self._reset()
        if self.replaying:
            self.replaying = False
            self._enable(True)
            self.say("")

    def show_frame(self, frame: Any, snap: dict) -> None:
        """Show a replayed frame (a ``ReplayFrame``, its state as ``snap``): its step and
        time, no edits (call inside ``edits.quiet()``)."""
        if not self.replaying:
            self.replaying = True
            self.run = None  # (edits go nowhere)
            self._reset()
            self._enable(False)
            self.handles["message"].content = REPLAYING
        h, d = snap.get("H"), snap["metrics"].get("min_pairwise_distance")
        self.handles["status"].content = (
            f"**replay: step {frame.step}, t = {frame.t:.2f} s**  \n{snap['run_id']} "
            f"(epoch {frame.epoch}, {snap['status']})  \n"
            f"H = {'-' if h is None else f'{h:.5g}'}, min distance "
            f"{'-' if d is None else f'{d:.3g}'} m")

    def _enable(self, on: bool) -> None:
        """Enable (or disable) every control."""
        for name, h in self.handles.items():
            if name in ("status", "message") or name.startswith("plot_"):
                continue
            if hasattr(h, "disabled") and h.disabled == on:
                h.disabled = not on

    def say(self, text: str) -> None:
        """Show the outcome of the last edit ("" for success)."""
        self.handles["message"].content = f"**{text}**" if text else (
            READ_ONLY if self.edits.read_only else REPLAYING if self.replaying else "")

    def show_runs(self, ids: tuple[str, ...], following: str | None) -> None:
        """The run dropdown offers ``ids`` and shows ``following`` (None: ``NEWEST``)."""
        h = self.handles.get("run")
        if h is None:  # read-only: no run menu
            return
        with self.edits.quiet():
            if tuple(h.options) != ids:
                h.options = ids
            if h.value != (following or NEWEST):
                h.value = following or NEWEST

    # --- building and wiring --------------------------------------------------------
    def _build(self, gui: Any) -> None:
        g = self.handles
        editable = not self.edits.read_only
        with gui.add_folder("Run"):
            if editable:
                g["run"] = gui.add_dropdown("run", (NEWEST,), initial_value=NEWEST)
            g["status"] = gui.add_markdown("no live run")
            if editable:
                g["play"] = gui.add_button("play")
                g["pause"] = gui.add_button("pause")
                g["step"] = gui.add_button("step")
                g["reset"] = gui.add_button("reset")
                g["speed"] = gui.add_dropdown("speed", SPEEDS, initial_value="1")
            g["message"] = gui.add_markdown("" if editable else READ_ONLY)
        if editable:
            self._build_edits(gui)
        with gui.add_folder("Plots"):
            empty = (np.zeros(2), np.zeros(2))
            g["plot_H"] = gui.add_uplot(empty, ({"label": "t (s)"},
                                                {"label": "H", "stroke": "#2563eb"}),
                                        title="H(t)", aspect=2.0)
            g["plot_d"] = gui.add_uplot(empty, ({"label": "t (s)"},
                                                {"label": "min distance (m)",
                                                 "stroke": "#dc2626"}),
                                        title="minimum distance", aspect=2.0)

    def _build_edits(self, gui: Any) -> None:
        g = self.handles
        with gui.add_folder("Partition"):
            g["kind"] = gui.add_dropdown("kind", sim.PARTITION_KINDS)
            g["law"] = gui.add_dropdown("law", sim.LAW_KINDS)  # PUT /controller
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
            g["agent_link"] = gui.add_markdown("")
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

    def _edit(self, fn: Edit, quick: bool = False) -> None:
        self.edits.submit(self.run, fn, quick)

    def _edit_peaks(self, change: Callable[[list[dict]], list[dict]]) -> None:
        self._edit(lambda r: r.cmd_density(change([dict(p) for p in r.snapshot["peaks"]]),
                                           source="viser"))

    def _wire(self) -> None:
        g = self.handles

        def on(name: str, fn: Callable[[], None]) -> None:
            handle = g[name]
            hook = handle.on_click if name in BUTTONS else handle.on_update

            def cb(_: Any) -> None:
                if not self.edits.is_quiet:
                    fn()
            hook(cb)

        def follow() -> None:
            value = g["run"].value
            self._follow(None if value == NEWEST else value)

        on("run", follow)
        on("play", lambda: self._edit(lambda r: r.cmd_start(source="viser"), quick=True))
        on("pause", lambda: self._edit(lambda r: r.cmd_pause(source="viser"), quick=True))
        on("step", lambda: self._edit(lambda r: r.cmd_step(1)))
        on("reset", lambda: self._edit(lambda r: r.cmd_reset(source="viser")))

        def speed() -> None:
            v = g["speed"].value  # read now, applied on the run's worker
            self._edit(lambda r: r.cmd_speed(v if v == "max" else float(v), source="viser"),
                       quick=True)
        on("speed", speed)

        def kind() -> None:
            v = g["kind"].value
            self._edit(lambda r: r.cmd_partition({"kind": v}, source="viser"))
        on("kind", kind)

        def law() -> None:
            v = g["law"].value
            self._edit(lambda r: r.cmd_controller(v, source="viser"))
        on("law", law)

        def comm() -> None:
            body = ({"comm_range": float(g["comm_range"].value)} if g["limit"].value
                    else {"clear_comm_range": True})
            self._edit(lambda r: r.cmd_partition(body, source="viser"))
        on("limit", comm)

        def comm_range() -> None:
            if g["limit"].value:
                comm()
        on("comm_range", comm_range)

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
            run = self.run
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
                self._edit(lambda r: r.cmd_agent(aid, body, source="viser"))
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
            self._edit(lambda r: r.cmd_mode(aid, mode, source="viser"), quick=True)
        on("hold", hold)
        on("agent", lambda: self._sync_agent(force=True))
        on("peak", lambda: self._sync_peak(force=True))

        def link(delay: Callable[[], float | None]) -> Callable[[], None]:
            def fn() -> None:
                s, t, d = g["link_src"].value, g["link_dst"].value, delay()
                self._edit(lambda r: r.cmd_link(s, t, d, source="viser"))
            return fn
        on("link_set", link(lambda: float(g["link_delay"].value)))
        on("link_clear", link(lambda: None))

    # --- syncing from the run ---------------------------------------------------------
    def _agent(self, aid: str) -> dict | None:
        run = self.run
        if run is None:
            return None
        return next((a for a in run.snapshot["agents"] if a["id"] == aid), None)

    def _sync_value(self, name: str, value: Any, force: bool = False) -> None:
        """Write a control only when the run's value changed (or on ``force``)."""
        if force or self._synced.get(name, object()) != value:
            self._synced[name] = value
            with self.edits.quiet():
                self.handles[name].value = value

    def sync(self, run: LiveRun, snap: dict) -> None:
        """Show this snapshot of ``run`` (call inside ``edits.quiet()``)."""
        g = self.handles
        h, d = snap.get("H"), snap["metrics"].get("min_pairwise_distance")
        g["status"].content = (
            f"**{run.id}** {snap['status']}  \nt = {snap['t']:.2f} s, step {snap['step']}  \n"
            f"H = {'-' if h is None else f'{h:.5g}'}, min distance "
            f"{'-' if d is None else f'{d:.3g}'} m")
        if self.edits.read_only:  # no controls to sync
            self._plots(snap)
            return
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
        self._sync_value("law", snap["controller"]["law"])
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
        a = self._agent(self.handles["agent"].value)
        if a is None:
            return
        text = link_text(a)
        if self.handles["agent_link"].content != text:
            self.handles["agent_link"].content = text
        for key, value in (("health", a["health"]), ("alpha", a["alpha"]),
                           ("faulty", a["faulty"]), ("delay", a["delay"]),
                           ("k1", a["gains"]["k1"]), ("k2", a["gains"]["k2"])):
            h = self.handles[key]
            if isinstance(value, float) and hasattr(h, "max") and value > h.max:
                h.max = value
            self._sync_value(key, value, force)

    def _sync_peak(self, force: bool = False) -> None:
        run = self.run
        if run is None:
            return
        peaks = run.snapshot["peaks"]
        k = int(self.handles["peak"].value) if self.handles["peak"].value.isdigit() else 0
        if k < len(peaks):
            for key in ("sigma", "weight"):
                h, v = self.handles[key], float(peaks[k][key])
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
            if len(hist["t"]) > PLOT_SAMPLES:
                for v in hist.values():
                    del v[::2]
        now = time.monotonic()
        if now - self._plot_at < PLOT_PERIOD or len(hist["t"]) < 2:
            return
        self._plot_at = now
        ts = np.array(hist["t"])
        self.handles["plot_H"].data = (ts, np.array(hist["H"]))
        self.handles["plot_d"].data = (ts, np.array(hist["d"]))


def _no_share(server: Any) -> None:
    """No public share link: Viser opens a tunnel to share.viser.studio for any client that
    asks (its button, or the message from any page that reaches the view's WebSocket)."""
    server.gui.configure_theme(show_share_button=False)
    server.request_share_url = lambda *args, **kwargs: None  # what its handler calls
