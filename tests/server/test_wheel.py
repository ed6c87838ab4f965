"""A wheel install (not editable) works from any directory: ``covcon serve`` serves the
console, the presets and steps a run, and ``covcon run`` runs a preset.

The wheel is built from a copy of the sources (so the checkout gets no build/ or egg-info)
without network (``--no-build-isolation``: setuptools comes from the test environment) and
installed with ``--no-deps`` into a fresh venv that reuses this environment's dependencies
through a ``.pth`` line (a plain path: this environment's own ``.pth`` files, among them an
editable install's finder, are not run there), so the installed copy is the only ``covcon`` it
can import. The wheel installs that one top-level name and nothing else (no ``sim``,
``server``, ``bench`` or ``web_assets`` in site-packages).
"""

import json
import os
import shutil
import signal
import site
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import httpx
import pytest

from .conftest import ROOT, free_port, wait_for

pytestmark = pytest.mark.slow  # builds and installs the wheel (not in scripts/test --quick)

SOURCES = ("pyproject.toml", "README.md", "covcon", "sim", "server", "bench", "web_assets")


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """The bin/ of a fresh venv with the wheel installed."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    skip = shutil.ignore_patterns("__pycache__", "*.pyc")
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=skip, symlinks=True)  # covcon/ links
        else:
            shutil.copy2(path, src / name)
    dist = tmp / "dist"
    _ok([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
         "-w", str(dist), str(src)])
    wheel = next(dist.glob("covcon-*.whl"))
    names = zipfile.ZipFile(wheel).namelist()
    assert {"covcon/web_assets/index.html", "covcon/web_assets/console.js",
            "covcon/web_assets/console.css", "covcon/sim/presets/ch3-s1.yaml",
            "covcon/sim/py.typed", "covcon/server/ros2/msg/VERSIONS.md",
            "covcon/server/ros2/msg/px4_msgs/VehicleLocalPosition.msg"} <= set(names), names
    top = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert top == {"covcon"}, top  # one import namespace, no bench / tests / scripts

    venv = tmp / "venv"
    _ok([getattr(sys, "_base_executable", sys.executable), "-m", "venv", "--without-pip",
         str(venv)])
    py = venv / "bin" / "python"
    _ok([sys.executable, "-m", "pip", "--python", str(py), "install", "-q", "--no-deps",
         str(wheel)])
    purelib = subprocess.run([str(py), "-c", "import sysconfig; "
                              "print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    deps = [*site.getsitepackages(), sysconfig.get_paths()["purelib"]]
    Path(purelib, "_covcon_test_deps.pth").write_text("\n".join(dict.fromkeys(deps)) + "\n")
    where = _ok([str(py), "-c", "import covcon.server, covcon.sim, covcon.web_assets as w; "
                 "print(covcon.server.__file__); print(covcon.sim.__file__); print(w.__file__)"],
                cwd=tmp).splitlines()
    assert all(w.startswith(purelib) for w in where), where  # the installed copy, not ours
    assert sorted(p.name for p in Path(purelib).iterdir()
                  if not p.name.endswith((".dist-info", ".pth")) and p.name != "__pycache__"
                  ) == ["covcon"]
    # the ROS 2 message definitions are read from the installed package
    hashed = _ok([str(py), "-c", "from covcon.server.ros2 import _msgs as m; "
                  "print(len(m.known_types()), m.type_hash('geometry_msgs/msg/Twist'))"], cwd=tmp)
    assert hashed.split()[1].startswith("RIHS01_9c45bf16") and int(hashed.split()[0]) > 15
    generic = _ok([str(py), "-c", "import importlib.util as u; print([n for n in "
                   "('sim', 'server', 'bench', 'web_assets') if u.find_spec(n)])"], cwd=tmp)
    assert generic.strip() == "[]", generic
    return venv / "bin"


def _ok(cmd: list[str], cwd: Path | None = None) -> str:
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, env=_env(), timeout=300)
    assert res.returncode == 0, f"{cmd}: {res.stdout}\n{res.stderr}"
    return res.stdout


def _env() -> dict[str, str]:
    # nothing that would let the repository's sources in
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}


def test_covcon_run_from_an_unrelated_directory(installed, tmp_path):
    out = _ok([str(installed / "covcon"), "run", "ch3-s1", "--t-final", "1", "--out", "o"],
              cwd=tmp_path)
    assert "ch3-s1 seed" in out
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["steps"] == 20 and summary["H_final"] < summary["H_initial"]


def test_covcon_serve_from_an_unrelated_directory(installed, tmp_path):
    port = free_port()
    proc = subprocess.Popen(
        [str(installed / "covcon"), "serve", "--port", str(port), "--db", "w.sqlite",
         "--viser-port", str(free_port()), "--no-zenoh", "--no-default-run"],
        cwd=tmp_path, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    base = f"http://127.0.0.1:{port}"
    try:
        def up() -> bool:
            if proc.poll() is not None:
                pytest.fail(f"covcon serve exited: {proc.stdout.read() if proc.stdout else ''}")
            try:
                return httpx.get(base + "/api/health", timeout=0.5).status_code == 200
            except httpx.HTTPError:
                return False

        wait_for(up, timeout=90)
        page = httpx.get(base + "/")
        assert page.status_code == 200 and "/assets/console.js" in page.text
        js = httpx.get(base + "/assets/field.js")
        assert js.status_code == 200 and "drawField" in js.text
        presets = httpx.get(base + "/api/presets").json()
        assert "ch3-s1" in [p["id"] for p in presets]
        rid = httpx.post(base + "/api/runs", json={"preset": "ch3-s1"}).json()["id"]
        step = httpx.post(f"{base}/api/runs/{rid}/step", json={"steps": 3}, timeout=60)
        assert step.status_code == 200, step.text
        state = httpx.get(f"{base}/api/runs/{rid}/state").json()
        assert state["step"] == 3 and state["t"] > 0
        assert (tmp_path / "w.sqlite").exists()  # the database goes where it is told
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
