"""What the ROS 2 end-to-end tests share: a `covcon serve` with its Zenoh endpoint, client
sessions on loopback, the runs' REST helpers, the test frame and a raw sample collector."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator

import httpx
import zenoh

from covcon.server.bridge import session_config

from .conftest import free_port, start_server, stop_server

#: one client with a generous timeout: a busy machine makes a request slow, not a failure
http = httpx.Client(timeout=60.0)
#: the field in the lab's map: 2 m east, 1 m south of the map origin, turned 90 degrees
FRAME = {"x": 2.0, "y": -1.0, "yaw": math.pi / 2, "convention": "enu", "frame_id": "map"}


def serve(tmp_path_factory, name: str) -> Iterator[tuple[str, str]]:
    """A module's `covcon serve` (no 3D view, no default run): (base URL, Zenoh endpoint)."""
    tmp = tmp_path_factory.mktemp(name)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc, base = start_server(tmp / f"{name}.sqlite", free_port(), "--no-viser",
                              "--no-default-run", "--zenoh-listen", endpoint)
    yield base, endpoint
    stop_server(proc)


def open_session(endpoint: str) -> zenoh.Session:
    return zenoh.open(session_config(connect=[endpoint], mode="client"))


def to_map(x, y):
    c, s = math.cos(FRAME["yaw"]), math.sin(FRAME["yaw"])
    return FRAME["x"] + c * x - s * y, FRAME["y"] + s * x + c * y


def to_field(X, Y):
    c, s = math.cos(FRAME["yaw"]), math.sin(FRAME["yaw"])
    dx, dy = X - FRAME["x"], Y - FRAME["y"]
    return c * dx + s * dy, -s * dx + c * dy


def to_field_vec(vx, vy):
    c, s = math.cos(FRAME["yaw"]), math.sin(FRAME["yaw"])
    return c * vx + s * vy, -s * vx + c * vy


def scenario(agents, **extra):
    """A 10 m square with two peaks in :data:`FRAME`, for ``agents``."""
    return {"name": "ros2", "field": {"rectangle": [0, 0, 10, 10]},
            "density": {"peaks": [{"mean": [3, 3], "sigma": 1.5},
                                  {"mean": [7, 7], "sigma": 1.5}]},
            "agents": agents, "gains": {"k1": 3, "k2": 2}, "dt": 0.05, "t_final": 600,
            "frame": FRAME, **extra}


def make_run(base, fleet, sc, start=True):
    r = http.post(base + "/api/runs", json={"scenario": sc, "fleet": fleet, "start": start})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def state(base, rid):
    return http.get(f"{base}/api/runs/{rid}/state").json()


def agent(base, rid, aid):
    return next(a for a in state(base, rid)["agents"] if a["id"] == aid)


def config(base):
    return http.get(base + "/api/config").json()["zenoh"]


def ros_links(base):
    return config(base)["ros2"]["links"]


class Samples:
    """Raw samples on a key expression: (arrival time, key, payload, attachment)."""

    def __init__(self, session, key):
        self.lock = threading.Lock()
        self.items: list[tuple[float, str, bytes, bytes | None]] = []
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample):
        att = sample.attachment
        item = (time.time(), str(sample.key_expr), sample.payload.to_bytes(),
                None if att is None else att.to_bytes())
        with self.lock:
            self.items.append(item)

    def since(self, t):
        with self.lock:
            return [x for x in self.items if x[0] > t]

    def last(self):
        with self.lock:
            return self.items[-1] if self.items else None

    def keys(self):
        with self.lock:
            return {k for _, k, _, _ in self.items}
