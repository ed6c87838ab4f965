import copy
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient

from covcon import sim
from covcon.server._settings import Settings
from covcon.server.api import create_app

#: the small test scenario most server tests run: four double integrators on a 10 m
#: square, two peaks, dt 0.05 s, t_final 20 s. Tests take it from the ``small`` fixture (a
#: fresh copy each); helpers and module constants that build on it read SMALL itself.
SMALL = {
    "name": "small",
    "field": {"rectangle": [0, 0, 10, 10]},
    "density": {"peaks": [{"mean": [3, 3], "sigma": 1.5}, {"mean": [7, 7], "sigma": 1.5}]},
    "agents": [{"id": f"a{i}", "model": "double", "p": [1 + 2 * i, 1 + i]} for i in range(4)],
    "gains": {"k1": 3, "k2": 2},
    "dt": 0.05,
    "t_final": 20,
}


@pytest.fixture(scope="session", autouse=True)
def warm_kernels() -> None:
    """The engine's kernels compiled once, here: the servers the tests start (and every app's
    lifespan, sim.warm_up) then load them from numba's disk cache in well under a second,
    not compile them for a minute on a fresh checkout, past ``start_server``'s timeout."""
    sim.warm_up()


@pytest.fixture
def small() -> dict:
    """A fresh deep copy of :data:`SMALL`, the shared small test scenario: a test may
    change it (``small["t_final"] = 1``, ``{**small, ...}``) without touching others."""
    return copy.deepcopy(SMALL)


@pytest.fixture(scope="session")
def rclpy_ref():
    """rclpy's own serialisation in a worker process (tests/server/_ros2_ref.py); skips
    naming what is missing, and fails instead under CI=true."""
    from ._ros2_ref import RclpyReference

    ref = RclpyReference.start_or_skip()
    yield ref
    ref.close()


def keep_shot(src: Path, name: str | None = None) -> None:
    """Copy a screenshot to ``$COVCON_SHOTS_DIR`` (as ``name``, else its own name) when that
    is set: the browser tests' pictures, to look at."""
    out = os.environ.get("COVCON_SHOTS_DIR")
    if out:
        Path(out).mkdir(parents=True, exist_ok=True)
        shutil.copy(src, Path(out) / (name or src.name))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def settings(tmp_path, **kw) -> Settings:
    base = {"db": tmp_path / "covcon.sqlite", "viser": False, "zenoh": False,
            "default_preset": None, "trusted_hosts": ["testserver"]}  # TestClient's Host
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


def answered(fn, timeout: float = 60.0):
    """``fn()``'s result, called on a thread; fails if it has not returned in ``timeout`` s
    (an upper bound for "never answers", far above any machine's slowness)."""
    box: dict = {}
    th = threading.Thread(target=lambda: box.update(out=fn()), daemon=True)
    th.start()
    th.join(timeout)
    assert "out" in box, f"no answer in {timeout} s"
    return box["out"]


ROOT = Path(__file__).resolve().parents[2]


def start_server(db: Path, port: int, *flags: str, timeout: float = 60.0
                 ) -> tuple[subprocess.Popen, str]:
    """A real ``covcon serve`` on ``127.0.0.1:port`` with ``flags``; ``(process, base URL)``
    once it answers (its output, if it dies first, fails the test)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "covcon", "serve", "--port", str(port), "--db", str(db),
         *flags], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"}, cwd=ROOT)
    base = f"http://127.0.0.1:{port}"

    def up():
        try:
            return httpx.get(base + "/api/health", timeout=0.5).status_code == 200
        except httpx.HTTPError:
            return proc.poll() is not None and pytest.fail(proc.stdout.read())

    wait_for(up, timeout=timeout)
    return proc, base


def console_server(tmp_path_factory, name: str):
    """A module's `covcon serve` for the browser tests (no 3D view, no Zenoh, no default
    run): yields its base URL, stops it after."""
    tmp = tmp_path_factory.mktemp(name)
    proc, base = start_server(tmp / f"{name}.sqlite", free_port(), "--no-viser", "--no-zenoh",
                              "--no-default-run")
    try:
        yield base
    finally:
        stop_server(proc)


def stop_server(proc: subprocess.Popen) -> None:
    """SIGTERM, then SIGKILL if it has not exited within 30 s."""
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
