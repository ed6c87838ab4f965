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

The demo's team comes to rest within seconds and stays (the frames then show it at the
poses of the frame before: their partition and cells are the cached ones), so the bench
also records ``demo-moving`` (the demo with its operating costs swapped every 2 s: the team
in motion all along; recorded once, kept in ``--db``) and exports it with the scene.

Figures are printed as measured, with ratios to the trajectory read of the same session.
Target (issue 30): the export <= 30 s, its size in MB.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

from bench._util import machine_header, report, run_main

STEPS = 36_000


MOVING_EVERY_S = 2.0  #: s between two swaps of the moving run's operating costs


def _moving() -> dict:
    """The demo with its operating costs swapped end for end every ``MOVING_EVERY_S``
    (scheduled events): its cells change with them, so the team is in motion all along
    (the demo's own team comes to rest within seconds, and stays)."""
    from covcon import sim

    sc = sim.load_preset("demo")
    alpha = [a.alpha for a in sc.agents]
    n = int(sc.t_final / MOVING_EVERY_S)
    events = [{"t": k * MOVING_EVERY_S, "alpha": alpha[::-1] if k % 2 else alpha,
               "label": f"swap {k}"} for k in range(1, n)]
    body = sc.model_dump(mode="json", by_alias=True, exclude_none=True)
    return {**body, "name": "demo-moving", "events": events}


def _record(db: Path, name: str = "demo") -> str:
    """The id of run ``name`` ("demo", or "demo-moving": :func:`_moving`) in ``db`` that
    has taken its 36,000 steps (taken now when the database has none)."""
    from fastapi.testclient import TestClient

    from covcon.server._settings import Settings
    from covcon.server.api import create_app
    from covcon.server.store import Store

    if db.exists():
        store = Store(db)
        try:
            for row in store.runs():
                if row["name"] == name and row["steps"] >= STEPS:
                    return str(row["id"])
        finally:
            store.close()
    s = Settings(db=db, viser=False, zenoh=False, default_preset=None,
                 trusted_hosts=["testserver"])
    t0 = time.perf_counter()
    with TestClient(create_app(s)) as c:
        body = {"preset": "demo"} if name == "demo" else {"scenario": _moving()}
        r = c.post("/api/runs", json={**body, "speed": "max"})
        assert r.status_code == 201, r.text
        rid = r.json()["id"]
        assert c.post(f"/api/runs/{rid}/step", json={"steps": STEPS}).status_code == 200
        while c.get(f"/api/runs/{rid}").json()["steps"] < STEPS:
            time.sleep(0.5)
    print(f"recorded the {name} run {rid} ({STEPS} steps) in "
          f"{time.perf_counter() - t0:.0f} s")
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


def _at_rest(store: Any, rid: str, frames: int) -> int:
    """How many of an export's ``frames`` (one every 10 stored steps, 2 Hz) show the team
    at the very poses of the frame before (a team at rest: no partition to make)."""
    import numpy as np

    prev, same, since = None, 0, None
    while page := store.trajectory_steps(rid, 0, since_step=since, limit=5000):
        for k, _, _, rows in page:
            if k % 10 == 0:
                same += prev is not None and np.array_equal(rows[:, :2], prev)
                prev = np.asarray(rows[:, :2])
        since = page[-1][0]
    return min(same, frames)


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
        rest_frames = _at_rest(store, rid, summary.messages.get("/covcon/scene", 0))
        store.close()
        mid = _record(args.db, "demo-moving")
        store = Store(args.db)
        moving_path = out / "moving.mcap"
        t0 = time.perf_counter()
        moving = export_mcap(store, mid, moving_path, scene_hz=args.scene_hz)
        moving_s = time.perf_counter() - t0
        moving_mb = moving_path.stat().st_size / 1e6
        moving_rest = _at_rest(store, mid, moving.messages.get("/covcon/scene", 0))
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
    print(f"    of its frames, {rest_frames:,} show the team at the poses of the frame before "
          f"(at rest: the partition and cells of that frame serve)")
    print(f"  export_mcap, no scene (poses, metrics) {plain:7.2f} s   {plain / read:.2f}x   "
          f"{plain_mb:.1f} MB")
    print(f"  the same with the team moving (demo-moving: costs swapped every "
          f"{MOVING_EVERY_S:g} s), with the scene {moving_s:6.2f} s   {moving_s / read:.2f}x   "
          f"{moving_mb:.1f} MB; {moving_rest:,} of "
          f"{moving.messages.get('/covcon/scene', 0):,} frames at rest")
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
