"""3D view benchmark: ``python -m bench.view``.

Starts ``covcon serve`` (with its Viser view) on free loopback ports with a 100-agent run
stepping at 50 Hz (dt = 0.02 s, speed 1), connects a real Viser WebSocket client (the wire
protocol the browser speaks: zstd-compressed msgpack frames) and measures:
- scene updates per second the client receives (one per redraw of the agents), against the
  run's own step rate measured in the same run;
- a peak drag sent by the client as Viser's transform-controls message, until the client
  receives the redrawn scene: the density layer and, in the same atomic batch, the cells;
- the console page load on loopback: Chromium's navigation timing (load event, the 3D view's
  iframe included) where Debian's Chromium is installed, and the HTTP fetch of the console's
  own assets either way.
"""

from __future__ import annotations

import asyncio
import math
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import httpx

from bench._util import covcon_server, free_port, machine_header, report, run_main
from bench.server import SCENARIO, pct

CHROMIUM = "/usr/bin/chromium"
ASSETS = ("/", "/assets/console.css", "/assets/console.js", "/assets/favicon.svg")


def decode(raw: bytes) -> list[dict]:
    """One Viser frame: [8 B size][8 B compressed size][zstd msgpack][binary buffers]."""
    import msgspec
    import zstandard

    n, c = int.from_bytes(raw[:8], "little"), int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(raw[16:16 + c], max_output_size=n)
    return msgspec.msgpack.decode(inner)["messages"]


def names(frame: list[dict]) -> set[str]:
    """The scene nodes a frame creates or changes."""
    return {m.get("name", "") for m in frame}


async def view_client(url: str, seconds: float = 5.0, trials: int = 20
                      ) -> tuple[float, list[float], list[float]]:
    """Scene updates/s received; then per peak drag, ms until the client has the redrawn
    density (the edit's own redraw) and until it has cells re-formed after it (exact
    Voronoi cells move with the agents, at the run's next step)."""
    import msgspec
    import viser
    import websockets
    from viser import _messages

    ws_url = url.replace("http://", "ws://")
    async with websockets.connect(ws_url, subprotocols=[f"viser-v{viser.__version__}"],
                                  max_size=None) as ws:
        # the scene replay first: wait until the run is drawn
        end = time.monotonic() + 30
        while time.monotonic() < end and "/peaks/0" not in {
                m.get("name") for m in decode(await ws.recv())}:
            pass
        updates = 0
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            try:
                frame = decode(await asyncio.wait_for(ws.recv(), 0.5))
            except TimeoutError:
                continue
            updates += "/centroids" in names(frame)  # one per redraw
        rate = updates / (time.monotonic() - t0)

        shown, reformed = [], []
        for k in range(trials):
            x, y = (6.0, 14.0) if k % 2 else (14.0, 6.0)
            msg = _messages.TransformControlsUpdateMessage("/peaks/0", (1.0, 0.0, 0.0, 0.0),
                                                           (x, y, 0.0))
            while True:  # drain what is already in flight
                try:
                    await asyncio.wait_for(ws.recv(), 0.001)
                except TimeoutError:
                    break
            t = time.perf_counter()
            await ws.send(msgspec.msgpack.encode(msg.as_serializable_dict()))
            seen_density = False
            while True:
                if time.perf_counter() - t > 5:  # counted as lost, shown in the report
                    shown.append(math.inf) if not seen_density else None
                    reformed.append(math.inf)
                    break
                got = names(decode(await asyncio.wait_for(ws.recv(), 5)))
                ms = (time.perf_counter() - t) * 1e3
                if "/density" in got and not seen_density:
                    seen_density = True
                    shown.append(ms)  # the edit's own redraw: density, centroids, ...
                if seen_density and any(n.startswith("/cells/") for n in got):
                    reformed.append(ms)  # cells re-formed around the moved peak
                    break
            await asyncio.sleep(0.15)
        return rate, shown, reformed


def page_load(base: str) -> tuple[float | None, float]:
    """(Chromium load event in ms or None, HTTP fetch of the console's assets in ms)."""
    with httpx.Client() as c:
        for path in ASSETS:  # warm
            c.get(base + path)
        times = []
        for _ in range(20):
            t = time.perf_counter()
            for path in ASSETS:
                assert c.get(base + path).status_code == 200, path
            times.append((time.perf_counter() - t) * 1e3)
    fetch = statistics.median(times)
    if not Path(CHROMIUM).exists():
        return None, fetch
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        return None, fetch
    profile = tempfile.mkdtemp(prefix="covcon-bench-chromium-")
    loads = []
    try:
        with sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(
                profile, executable_path=CHROMIUM, headless=True,
                args=["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                      "--no-first-run", "--disable-background-networking",
                      "--disable-component-update", "--disable-sync",
                      "--enable-unsafe-swiftshader", "--use-angle=swiftshader"])
            page = ctx.new_page()
            for _ in range(4):
                page.goto(base + "/", wait_until="load")
                loads.append(page.evaluate(
                    "() => performance.getEntriesByType('navigation')[0].loadEventEnd"))
            ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)
    return statistics.median(loads[1:]), fetch  # the first load fills the caches


def main() -> int:
    print(machine_header(("numpy", "fastapi", "viser", "playwright")))
    print(f"load average: {os.getloadavg()[0]:.2f} (1 min)")
    checks = []
    with covcon_server("--viser-port", str(free_port()), "--no-zenoh") as (_, base):
        url = httpx.get(base + "/api/config").json()["viser_url"]
        rid = httpx.post(base + "/api/runs", json={"scenario": SCENARIO, "start": True},
                         timeout=60).json()["id"]
        time.sleep(1.0)
        s0, w0 = httpx.get(f"{base}/api/runs/{rid}").json()["steps"], time.monotonic()
        rate, shown, reformed = asyncio.run(view_client(url))
        steps = (httpx.get(f"{base}/api/runs/{rid}").json()["steps"] - s0) / (
            time.monotonic() - w0)
        print(f"\n100 agents, exact Voronoi cells: {rate:.1f} scene updates/s received by a "
              f"Viser client; the run meanwhile at {steps:.1f} steps/s (target 50; the view "
              f"redraws at most once per new state, at most 50 Hz)")
        checks.append(("100 agents: >= 30 scene updates/s", rate >= 30))
        for label, lat in (("redrawn density + centroids", shown),
                           ("re-formed cells (the next step)", reformed)):
            ok = [v for v in lat if math.isfinite(v)]
            print(f"peak drag -> {label} at the client: median {statistics.median(lat):.1f} "
                  f"ms, p90 {pct(ok, 90):.1f} ms, max {max(ok):.1f} ms over {len(ok)} "
                  f"drags, {len(lat) - len(ok)} not shown within 5 s (one engine step: 20 ms)")
        checks.append(("peak drag -> re-formed cells at the browser <= 50 ms (median)",
                       statistics.median(reformed) <= 50))
        load, fetch = page_load(base)
        print(f"console assets over HTTP: {fetch:.1f} ms; Chromium load event (3D view "
              f"iframe included): {'n/a (no Chromium)' if load is None else f'{load:.0f} ms'}")
        checks.append(("console page load <= 1 s on loopback",
                       (load if load is not None else fetch) <= 1000))
    report(checks)
    return 0 if all(ok for _, ok in checks) else 1


if __name__ == "__main__":
    run_main(main)
