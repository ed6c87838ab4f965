"""Zenoh bridge benchmark: ``python -m bench.zenoh``.

Starts ``covcon serve`` on free loopback ports with a 100-agent run (dt = 0.02 s, speed 1:
50 states per agent per second) whose agents are all external, then this process plays
100 vehicles: 50 Hz poses in (5000 / s), every agent's ``state`` and ``cmd`` subscribed.
Measured over ``SECONDS``:
- server CPU (process user + system time / wall) against the same run with its agents
  simulated and no vehicle traffic, measured first in the same server;
- cmd latency (console timestamp -> arrival here, one clock) p50 / p99, against a bare
  Zenoh put -> callback on loopback measured in this process;
- lost commands (gaps in each agent's cmd sequence numbers), and states received / s;
- then the vehicles go silent: how long after the hold timeout (``HOLD_S`` from each
  agent's newest pose) the console holds it (its ``hold`` event; target: one tick plus
  the watchdog's period, which tests/server/test_zenoh.py does not time).
"""

from __future__ import annotations

import json
import os
import time
from typing import Any

import httpx
import zenoh

from bench._util import covcon_server, cpu_share, free_port, machine_header, report, run_main
from bench._vehicles import Cmd, Drive, Fleet, PosePut
from bench.server import SCENARIO, pct
from covcon.server.bridge import session_config

SECONDS = 10.0
N = 100
HOLD_S = 2.0  #: the server's default hold timeout


def json_fleet(name: str, n: int = N) -> Fleet:
    """``n`` external agents on CovCon's JSON keys (docs/zenoh.md): a pose is one small
    JSON text, a cmd's ``t`` its console timestamp and ``seq`` its number per agent."""

    def make_puts(s: zenoh.Session, ids: list[str], keep: list[Any]) -> list[PosePut]:
        def put_of(pub: zenoh.Publisher) -> PosePut:
            return lambda k, now, x, y: pub.put(
                f'{{"seq":{k},"t":{now},"p":[{x},{y},0.0],"yaw":0.0}}')

        pubs = [s.declare_publisher(f"covcon/{name}/agents/{a}/pose",
                                    congestion_control=zenoh.CongestionControl.DROP)
                for a in ids]
        keep.extend(pubs)
        return [put_of(p) for p in pubs]

    def parse_cmd(sample: zenoh.Sample) -> Cmd:
        m = json.loads(sample.payload.to_bytes())
        return Cmd(publisher=str(sample.key_expr).split("/")[3], seq=m["seq"], t=m["t"])

    sc = {**SCENARIO, "agents": [{"model": "double", "source": "external"}] * n}
    return Fleet(name=name, scenario=sc, cmd_key=f"covcon/{name}/agents/*/cmd",
                 make_puts=make_puts, parse_cmd=parse_cmd)


def _hold_lateness(base: str, rid: str, last_pose: float, timeout: float = 30.0
                   ) -> list[float]:
    """s past ``last_pose + HOLD_S`` (this process's clock, the console's too on loopback)
    at which each agent's zenoh ``hold`` event was written, once all N are held."""
    end = time.monotonic() + timeout
    while True:
        evs = httpx.get(f"{base}/api/runs/{rid}/events", params={"limit": 10_000}).json()
        held = [e for e in evs if e["kind"] == "hold" and e["source"] == "zenoh"]
        if len(held) >= N or time.monotonic() > end:
            return [e["wall"] - last_pose - HOLD_S for e in held]
        time.sleep(0.1)


def _bare_latency(endpoint: str) -> list[float]:
    """put -> subscriber callback through the console's peer (a router hop), ms."""
    a = zenoh.open(session_config(connect=[endpoint], mode="client"))
    got: list[float] = []
    sub = a.declare_subscriber("bench/echo", lambda s: got.append(
        (time.time() - float(s.payload.to_string())) * 1e3))
    time.sleep(0.3)
    pub = a.declare_publisher("bench/echo", congestion_control=zenoh.CongestionControl.BLOCK,
                              reliability=zenoh.Reliability.RELIABLE)
    for _ in range(500):
        pub.put(repr(time.time()))
        time.sleep(0.002)
    time.sleep(0.3)
    sub.undeclare()
    a.close()
    return got


def main() -> int:
    print(machine_header(("numpy", "eclipse-zenoh", "fastapi")))
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with covcon_server("--no-viser", "--zenoh-listen", endpoint) as (proc, base):
        # reference: the same run, simulated agents, no vehicles
        ref = httpx.post(base + "/api/runs", json={"scenario": SCENARIO, "fleet": "ref",
                                                    "start": True}).json()["id"]
        time.sleep(2.0)
        cpu_ref = cpu_share(proc.pid, 5.0)
        steps0 = httpx.get(f"{base}/api/runs/{ref}").json()["steps"]
        httpx.post(f"{base}/api/runs/{ref}/stop")
        print(f"reference run: {steps0} steps; server CPU {cpu_ref:.2f} cores")
        bare = _bare_latency(endpoint)

        s = zenoh.open(session_config(connect=[endpoint], mode="client"))
        drive = Drive(proc, base, s, json_fleet("bench"))
        m = drive.measure(SECONDS)
        counters = httpx.get(base + "/api/config").json()["zenoh"]["counters"]
        late = _hold_lateness(base, drive.rid, m.last_pose)
        drive.finish(m)
        s.close()

    lat_a, wall, cpu = m.lat, m.wall, m.cpu
    print(f"\nbare Zenoh put -> callback via the console peer: p50 {pct(bare, 50):.2f} ms, "
          f"p99 {pct(bare, 99):.2f} ms ({len(bare)} samples)")
    print(f"vehicles: {m.poses / wall:.0f} poses/s sent ({N} agents, 50 Hz target); server "
          f"accepted {counters['accepted']} in total, rejected "
          f"{sum(v for k, v in counters.items() if k.startswith('rejected'))}")
    print(f"run: {m.steps / wall:.1f} steps/s (50 target); states received "
          f"{m.states / wall:.0f}/s ({m.states / wall / N:.1f} per agent)")
    print(f"server CPU {cpu:.2f} cores (reference, same run simulated without traffic: "
          f"{cpu_ref:.2f}; ratio {cpu / max(cpu_ref, 1e-9):.2f})")
    print(f"cmd latency p50 {pct(lat_a, 50):.2f} ms, p99 {pct(lat_a, 99):.2f} ms "
          f"({len(lat_a)} cmds, {len(lat_a) / wall / N:.1f} Hz per agent; bare p99 ratio "
          f"{pct(lat_a, 99) / max(pct(bare, 99), 1e-9):.1f}); lost {m.lost}; held {m.held}")
    print(f"hold after the vehicles went silent: {len(late)} of {N} held, "
          f"{max(late, default=float('nan')) * 1e3:.0f} ms at most past the {HOLD_S:g} s hold "
          f"timeout (target: one tick {SCENARIO['dt'] * 1e3:.0f} ms + 100 ms)")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    report([
        ("server <= 1 core with 100 agents x 50 Hz in and states out", cpu <= 1.0),
        ("cmd latency p99 <= 20 ms on loopback", pct(lat_a, 99) <= 20.0),
        ("zero lost commands", m.lost == 0 and len(lat_a) > 0),
        ("cmds >= 10 Hz per agent", len(lat_a) / wall / N >= 10.0),
        ("held within the hold timeout + one tick + 100 ms of the newest pose",
         len(late) == N and max(late) <= SCENARIO["dt"] + 0.1),
    ])
    return 0


if __name__ == "__main__":
    run_main(main)
