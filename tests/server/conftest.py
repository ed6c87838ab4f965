import socket
import time

import pytest
from fastapi.testclient import TestClient

from server._app import create_app
from server._settings import Settings

SMALL = {
    "name": "small",
    "field": {"rectangle": [0, 0, 10, 10]},
    "density": {"peaks": [{"mean": [3, 3], "sigma": 1.5}, {"mean": [7, 7], "sigma": 1.5}]},
    "agents": [{"id": f"a{i}", "model": "double", "p": [1 + 2 * i, 1 + i]} for i in range(4)],
    "gains": {"k1": 3, "k2": 2},
    "dt": 0.05,
    "t_final": 20,
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def settings(tmp_path, **kw) -> Settings:
    base = {"db": tmp_path / "covcon.sqlite", "viser": False, "zenoh": False,
            "default_preset": None}
    return Settings(**{**base, **kw})


@pytest.fixture
def client(tmp_path):
    with TestClient(create_app(settings(tmp_path))) as c:
        yield c


def wait_for(fn, timeout=10.0, interval=0.02):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = fn()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError("condition not met in time")
