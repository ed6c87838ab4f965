"""The 3D view following a replay: ``python -m bench.view_replay``.

Serves the app in this process (its Viser view on, no Zenoh; so that the view's own timings
can be read), steps bench.server's 100-agent team 40 steps with Voronoi cells and again
with gv's curved ones, then asks the view for replayed frames (``PUT /api/view {"run_id",
"step"}``: steps 0, 2, ..., 40, then 40, 20, 0) and reports, per partition kind:
- the live redraw (``Scene.draw``) while the run was stepped, for comparison;
- the replayed redraw: ``Scene.draw_frame``, and the view thread's whole frame (unpickle,
  scene, panel);
- ``PUT /view`` until the view has drawn the frame (the replay worker's re-simulation and
  cells included; the first one starts the worker process and builds the replay).
"""

from __future__ import annotations

import tempfile
import threading
import time
from pathlib import Path

import httpx

from bench._util import free_port, machine_header, report, run_main
from bench.server import SCENARIO, pct


def _ms(values: list[float]) -> str:
    v = [x * 1e3 for x in values]
    return (f"median {pct(v, 50):6.1f} ms, p90 {pct(v, 90):6.1f} ms, max {max(v):6.1f} ms "
            f"(n = {len(v)})")


def main() -> int:
    import uvicorn

    from covcon.server._settings import Settings
    from covcon.server.api import create_app
    from covcon.server.view import _scene

    live: list[float] = []
    frames: list[float] = []
    draw, draw_frame = _scene.Scene.draw, _scene.Scene.draw_frame

    def timed_draw(self, *a, **k):  # type: ignore[no-untyped-def]
        t = time.perf_counter()
        draw(self, *a, **k)
        live.append(time.perf_counter() - t)

    def timed_frame(self, *a, **k):  # type: ignore[no-untyped-def]
        t = time.perf_counter()
        draw_frame(self, *a, **k)
        frames.append(time.perf_counter() - t)

    _scene.Scene.draw, _scene.Scene.draw_frame = timed_draw, timed_frame  # type: ignore
    print(machine_header(("viser", "numpy", "shapely")))
    checks = []
    with tempfile.TemporaryDirectory() as tmp:
        app = create_app(Settings(db=Path(tmp) / "bench.sqlite", viser=True,
                                  viser_port=free_port(), zenoh=False, default_preset=None))
        server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=free_port(),
                                               log_level="warning"))
        th = threading.Thread(target=server.run, daemon=True)
        th.start()
        try:
            while not server.started:
                time.sleep(0.05)
            view = app.state.covcon.view
            api = f"http://127.0.0.1:{server.config.port}/api"
            for kind in ("voronoi", "gv"):
                sc = {**SCENARIO, "partition": {"kind": kind}}
                rid = httpx.post(f"{api}/runs", json={"scenario": sc, "speed": "max"},
                                 timeout=60).json()["id"]
                httpx.put(f"{api}/view", json={"run_id": rid}, timeout=60).raise_for_status()
                live.clear()
                for _ in range(8):
                    httpx.post(f"{api}/runs/{rid}/step", json={"steps": 5},
                               timeout=120).raise_for_status()
                    time.sleep(0.3)  # (the view redraws the paused run)
                seen = list(live)
                frames.clear()
                view.frame_draw_s.clear()
                put = []
                for k in [*range(0, 41, 2), 40, 20, 0]:
                    t = time.perf_counter()
                    r = httpx.put(f"{api}/view", json={"run_id": rid, "step": k}, timeout=120)
                    r.raise_for_status()
                    end = time.monotonic() + 60
                    while not (view._frame is not None and view._frame.step == k
                               and view._frame.state.run_id == rid):
                        if time.monotonic() > end:
                            raise TimeoutError(f"frame {k} not drawn")
                        time.sleep(0.002)
                    put.append(time.perf_counter() - t)
                n = len(SCENARIO["agents"])
                print(f"\n{kind}, {n} agents:")
                print(f"  live Scene.draw              {_ms(seen)}")
                print(f"  replayed Scene.draw_frame    {_ms(frames)}")
                print(f"  replayed frame on the view   {_ms(view.frame_draw_s)}")
                print(f"  PUT /view -> frame drawn     {_ms(put)}")
                checks.append((f"{kind}: a replayed frame drawn in <= 100 ms (median)",
                               pct(view.frame_draw_s, 50) <= 0.1))
                httpx.put(f"{api}/view", json={"run_id": rid}, timeout=60).raise_for_status()
                httpx.post(f"{api}/runs/{rid}/stop", timeout=60).raise_for_status()
        finally:
            server.should_exit = True
            th.join(60)
    report(checks)
    return 0 if all(ok for _, ok in checks) else 1


if __name__ == "__main__":
    run_main(main)
