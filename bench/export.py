"""MCAP export of the 30-minute ``demo`` run: ``python -m bench.export``.

The run (36,000 steps of 0.05 s, ten agents) is taken by the server itself (``POST /step``
at speed max, so what is stored is what a console stores), into ``--db`` (kept: a second
run of the bench reuses it). Then:

- reference: reading the stored trajectory back (``Store.trajectory``, a dict per agent
  per step: what ``GET /trajectory`` pages serve) and the raw rows alone
  (``Store.trajectory_steps``), median of ``--reps``;
- ``export_mcap`` to a file with the scene at ``--scene-hz`` (the replay core's frames from
  the stored poses, in worker processes: ``server/replay/_stored.py``; once), and without
  it (poses, metrics, events, transform; median of ``--reps``); ``export_path`` to a
  directory (the rosbag2 bag and the Foxglove file, no scene); with ``--rest``, ``GET
  /export.mcap`` streamed through the app (its own process);
- the scene encoding of one frame of the run (its cells, agents, centroids, discs, peaks;
  the density grid apart), times the frames at ``--scene-hz``: the encoding share of a
  scene export (the frames' partitions are the replay core's).

Figures are printed as measured, with ratios to the trajectory read of the same session.
Target (issue 30): the export <= 30 s, its size in MB.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from bench._util import machine_header, report, run_main

STEPS = 36_000


def _record(db: Path) -> str:
    """The id of the demo run in ``db`` that has taken its 36,000 steps (taken now when
    the database has none)."""
    from fastapi.testclient import TestClient

    from covcon.server._settings import Settings
    from covcon.server.api import create_app
    from covcon.server.store import Store

    if db.exists():
        store = Store(db)
        try:
            for row in store.runs():
                if row["preset"] == "demo" and row["steps"] >= STEPS:
                    return str(row["id"])
        finally:
            store.close()
    s = Settings(db=db, viser=False, zenoh=False, default_preset=None,
                 trusted_hosts=["testserver"])
    t0 = time.perf_counter()
    with TestClient(create_app(s)) as c:
        rid = c.post("/api/runs", json={"preset": "demo", "speed": "max"}).json()["id"]
        assert c.post(f"/api/runs/{rid}/step", json={"steps": STEPS}).status_code == 200
        while c.get(f"/api/runs/{rid}").json()["steps"] < STEPS:
            time.sleep(0.5)
    print(f"recorded the demo run {rid} ({STEPS} steps) in {time.perf_counter() - t0:.0f} s")
    return rid


def _median_s(fn, reps: int) -> float:
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _scene_frame_ms(db: Path, rid: str, reps: int = 200) -> tuple[float, int, int]:
    """ms to encode one scene frame of the demo (100 steps in), its size and the density
    grid's in bytes."""
    from fastapi.testclient import TestClient

    from covcon.server._grids import sample_density
    from covcon.server._settings import Settings
    from covcon.server.api import create_app
    from covcon.server.export import grid, scene_update
    from covcon.server.export._live import DENSITY_PIXELS, _Frame, live_cells

    s = Settings(db=db.with_name("scene.sqlite"), viser=False, zenoh=False,
                 default_preset=None, trusted_hosts=["testserver"])
    with TestClient(create_app(s)) as c:
        r = c.post("/api/runs", json={"preset": "demo"}).json()["id"]
        c.post(f"/api/runs/{r}/step", json={"steps": 100})
        run = c.app.state.covcon.runs.live[r]
        while run.state_out.step < 100:
            time.sleep(0.05)
        st = run.state_out
        frame = _Frame(t=st.t, state=st, cells=live_cells(run.obs.cells, run.obs_params))
        dens = sample_density(run.priority_density()[1], run.params.field, DENSITY_PIXELS)

        def one() -> int:
            upd, _ = scene_update(frame, 0)
            return len(upd.encode())

        size = one()
        grid_b = len(grid(*dens, 0).encode())  # sent only when the density changes
        return _median_s(one, reps) * 1e3, size, grid_b


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--db", type=Path, default=Path(tempfile.gettempdir()) /
                    "covcon-bench-export.sqlite", help="the database (kept; reused)")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--rest", action="store_true", help="also GET /export.mcap (with the "
                    "scene: the frames once more)")
    ap.add_argument("--scene-hz", type=float, default=None,
                    help="scene frames per run second (default: the export's)")
    args = ap.parse_args()
    print(machine_header(("numpy", "foxglove-sdk", "mcap")))
    from fastapi.testclient import TestClient

    from covcon.server._settings import Settings
    from covcon.server.api import create_app
    from covcon.server.export import DEFAULT_SCENE_HZ, export_mcap, export_path
    from covcon.server.store import Store

    if args.scene_hz is None:
        args.scene_hz = DEFAULT_SCENE_HZ
    rid = _record(args.db)
    store = Store(args.db)
    out = Path(tempfile.mkdtemp(prefix="covcon-bench-export-"))
    try:
        n_rows = len(store.trajectory(rid, 0))
        read = _median_s(lambda: store.trajectory(rid, 0), args.reps)
        raw = _median_s(lambda: store.trajectory_steps(rid, 0, limit=10**9), args.reps)
        path = out / "demo.mcap"
        t0 = time.perf_counter()  # once: the scene's frames are a partition each
        summary = export_mcap(store, rid, path, scene_hz=args.scene_hz)
        exp = time.perf_counter() - t0
        mb = path.stat().st_size / 1e6
        bare = out / "poses.mcap"
        plain = _median_s(lambda: export_mcap(store, rid, bare, frames=[]), args.reps)
        plain_mb = bare.stat().st_size / 1e6
        bag = _median_s(lambda: export_path(store, rid, f"{out}/bag/", frames=[]), 1)
    finally:
        store.close()
    rest_s = float("nan")
    if args.rest:
        s = Settings(db=args.db, viser=False, zenoh=False, default_preset=None,
                     trusted_hosts=["testserver"])
        with TestClient(create_app(s)) as c:
            def rest() -> int:
                with c.stream("GET", f"/api/runs/{rid}/export.mcap") as r:
                    return sum(len(b) for b in r.iter_bytes())

            rest_s = _median_s(rest, 1)
    frame_ms, frame_b, grid_b = _scene_frame_ms(args.db, rid)
    frames = round(STEPS * 0.05 * args.scene_hz)
    total = sum(summary.messages.values())
    print(f"\nrun {rid}: {STEPS} steps, {n_rows:,} trajectory rows, {total:,} messages "
          f"({summary.messages.get('/covcon/scene', 0):,} scene frames: "
          f"{'; '.join(summary.notes)})")
    print(f"  trajectory read (Store.trajectory)     {read:7.2f} s   1.00x  (reference)")
    print(f"  raw rows (Store.trajectory_steps)      {raw:7.2f} s   {raw / read:.2f}x")
    print(f"  export_mcap, with the scene            {exp:7.2f} s   {exp / read:.2f}x   "
          f"{mb:.1f} MB")
    print(f"  export_mcap, no scene (poses, metrics) {plain:7.2f} s   {plain / read:.2f}x   "
          f"{plain_mb:.1f} MB")
    print(f"  export_path DIR/ (bag + file, no scene) {bag:6.2f} s   {bag / read:.2f}x")
    print(f"  GET /export.mcap streamed (--rest)     {rest_s:7.2f} s   {rest_s / read:.2f}x")
    print(f"  scene frame encoding                   {frame_ms:7.2f} ms  ({frame_b / 1e3:.1f} "
          f"kB; a density grid {grid_b / 1e3:.1f} kB); x {frames:,} frames at "
          f"{args.scene_hz:g} Hz = {frame_ms * frames / 1e3:.1f} s")
    report([(f"export <= 30 s ({exp:.1f} s, {mb:.1f} MB)", exp <= 30.0),
            (f"export without the scene <= 30 s ({plain:.1f} s, {plain_mb:.1f} MB)",
             plain <= 30.0)])
    return 0 if exp <= 30.0 else 1


if __name__ == "__main__":
    run_main(main)
