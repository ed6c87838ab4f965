"""Reference implementations of ROS 2 CDR for the tests: rclpy in a worker process, and the
rule for a missing reference (skip locally, fail under CI).

rclpy (Kilted wheels) lives in a virtual environment of its own, :data:`ROS_PREFIX`
(``.venv-ros``, made by scripts/test from tests/ros2-reference.txt; ``COVCON_ROS_PREFIX``
overrides): its wheels install a start-up hook (``ros_wheels_bootstrapper.pth``) that
re-executes every Python process of their environment with another ``LD_LIBRARY_PATH``,
which the product's environment must not get. rclpy loads its C libraries from
``<ROS_PREFIX>/lib``, which must be on ``LD_LIBRARY_PATH`` when the process starts:
:class:`RclpyReference` starts this file with that environment's Python as a persistent
worker with it set, and talks JSON lines to it::

    {"op": "serialize", "type": "geometry_msgs/msg/Twist", "value": {...}}  -> {"hex": "..."}
    {"op": "deserialize", "type": "...", "hex": "..."}                      -> {"value": {...}}

with ``rclpy.serialization.serialize_message`` / ``deserialize_message`` on the messages of
the installed ROS 2 Python packages, filled from / read into plain dicts by hand (nested
messages as dicts, arrays as lists; NaN and infinities travel as JSON's ``NaN``/``Infinity``).

Use::

    from tests.server._ros2_ref import RclpyReference, require

    ref = RclpyReference.start_or_skip()   # skips (or fails under CI=true) without rclpy
    ref.serialize("geometry_msgs/msg/Twist", {"linear": {"x": 1.0}})
    ref.close()
"""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import threading
from pathlib import Path
from types import ModuleType
from typing import Any, NoReturn

CI = os.environ.get("CI", "").lower() in ("1", "true")
ROOT = Path(__file__).resolve().parents[2]
#: the virtual environment of ROS 2's own wheels (rclpy, the message packages)
ROS_PREFIX = Path(os.environ.get("COVCON_ROS_PREFIX") or ROOT / ".venv-ros")
#: their message definitions and type hashes (``<package>/msg/<Type>.json``)
ROS_SHARE = ROS_PREFIX / "share"


class ReferenceUnavailable(RuntimeError):
    """A reference implementation that cannot be imported or started here."""


def missing(what: str, why: object) -> NoReturn:
    """Skip the test for a missing reference ``what``; under ``CI=true`` fail it instead (CI
    must run every reference check)."""
    import pytest

    msg = f"{what} is not available ({why})"
    if CI:
        pytest.fail(msg + "; CI=true: a missing reference fails, it is not skipped",
                    pytrace=False)
    pytest.skip(msg)


def require(module: str) -> ModuleType:
    """Import ``module`` (e.g. ``"rosbags.typesys"``, ``"mcap_ros2._dynamic"``), or
    :func:`missing` naming its top-level package."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        missing(module.split(".")[0], exc)


class RclpyReference:
    """rclpy's serialize / deserialize in a worker process (one per instance)."""

    def __init__(self, timeout: float = 60.0) -> None:
        python = ROS_PREFIX / "bin" / "python"
        if not python.exists():
            raise ReferenceUnavailable(f"no ROS 2 environment at {ROS_PREFIX} (scripts/test "
                                       f"makes it from tests/ros2-reference.txt)")
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
        lib = str(ROS_PREFIX / "lib")
        env["LD_LIBRARY_PATH"] = lib + (os.pathsep + env["LD_LIBRARY_PATH"]
                                        if env.get("LD_LIBRARY_PATH") else "")
        # (its start-up hook then re-executes the worker once, adding the wheels' own
        # vendored library folders, site-packages/ros_*.libs)
        env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
        env.setdefault("ROS_LOG_DIR", os.path.join(os.environ.get("TMPDIR", "/tmp"),
                                                   "covcon-ros2-ref-logs"))
        self.timeout = timeout
        self._lock = threading.Lock()
        self._proc = subprocess.Popen(
            [str(python), "-u", os.path.abspath(__file__), "--worker"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            env=env, text=True, encoding="utf-8",
        )
        hello = self._read()
        if "error" in hello:
            self.close()
            raise ReferenceUnavailable(hello["error"])

    @classmethod
    def start_or_skip(cls) -> RclpyReference:
        """A started reference, or :func:`missing` (skip; fail under CI) saying why not."""
        try:
            return cls()
        except (ReferenceUnavailable, OSError) as exc:
            missing("rclpy (ros-rclpy and the message wheels)", exc)

    def _read(self) -> dict[str, Any]:
        assert self._proc.stdout is not None
        line = self._proc.stdout.readline()
        if not line:
            err = self._proc.stderr.read() if self._proc.stderr else ""
            raise ReferenceUnavailable(f"the rclpy worker exited: {err.strip()[-2000:]}")
        out: dict[str, Any] = json.loads(line)
        return out

    def _call(self, req: dict[str, Any]) -> dict[str, Any]:
        with self._lock:
            assert self._proc.stdin is not None
            self._proc.stdin.write(json.dumps(req) + "\n")
            self._proc.stdin.flush()
            resp = self._read()
        if "error" in resp:
            raise ValueError(f"rclpy: {resp['error']}")
        return resp

    def serialize(self, type_name: str, value: dict[str, Any]) -> bytes:
        """rclpy's CDR bytes of ``value`` as a message of ``type_name`` ("pkg/msg/Type")."""
        return bytes.fromhex(self._call({"op": "serialize", "type": type_name,
                                         "value": value})["hex"])

    def deserialize(self, type_name: str, data: bytes) -> dict[str, Any]:
        """rclpy's reading of the CDR bytes ``data``, as a dict."""
        out: dict[str, Any] = self._call({"op": "deserialize", "type": type_name,
                                          "hex": bytes(data).hex()})["value"]
        return out

    def close(self) -> None:
        """Stop the worker."""
        proc = self._proc
        if proc.poll() is None:
            try:
                assert proc.stdin is not None
                proc.stdin.close()
                proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired):
                proc.kill()
                proc.wait()
        for f in (proc.stdout, proc.stderr):
            if f is not None:
                f.close()

    def __enter__(self) -> RclpyReference:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# -- the worker ---------------------------------------------------------------------------------


def _msg_class(type_name: str) -> Any:
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def _fill(msg: Any, value: dict[str, Any]) -> Any:
    fields = list(msg.get_fields_and_field_types())
    slot_types = type(msg).SLOT_TYPES
    for key, v in value.items():
        if key not in fields:
            raise KeyError(f"{type(msg).__name__} has no field {key!r}")
        cur = getattr(msg, key)
        if hasattr(cur, "get_fields_and_field_types"):
            setattr(msg, key, _fill(type(cur)(), v))
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            vt = slot_types[fields.index(key)].value_type
            cls = getattr(importlib.import_module(".".join(vt.namespaces)), vt.name)
            setattr(msg, key, [_fill(cls(), x) for x in v])
        else:
            setattr(msg, key, v)
    return msg


def _plain(v: Any) -> Any:
    if hasattr(v, "get_fields_and_field_types"):
        return {k: _plain(getattr(v, k)) for k in v.get_fields_and_field_types()}
    if hasattr(v, "tolist"):  # numpy arrays, array.array
        return v.tolist()
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, bytes):
        return list(v)
    return v


def _worker() -> None:
    out = os.fdopen(os.dup(1), "w", encoding="utf-8")
    os.dup2(2, 1)  # anything the libraries print goes to stderr, not into the protocol
    try:
        from rclpy.serialization import deserialize_message, serialize_message
    except Exception as exc:  # noqa: BLE001 - reported to the parent, which skips or fails
        out.write(json.dumps({"error": f"cannot import rclpy: {exc!r}"}) + "\n")
        out.flush()
        return
    out.write(json.dumps({"ok": True}) + "\n")
    out.flush()
    for line in sys.stdin:
        try:
            req = json.loads(line)
            cls = _msg_class(req["type"])
            if req["op"] == "serialize":
                data = serialize_message(_fill(cls(), req["value"]))
                resp: dict[str, Any] = {"hex": bytes(data).hex()}
            elif req["op"] == "deserialize":
                msg = deserialize_message(bytes.fromhex(req["hex"]), cls)
                resp = {"value": _plain(msg)}
            else:
                resp = {"error": f"unknown op {req['op']!r}"}
        except Exception as exc:  # noqa: BLE001 - one bad request must not end the worker
            resp = {"error": f"{type(exc).__name__}: {exc}"}
        out.write(json.dumps(resp) + "\n")
        out.flush()


if __name__ == "__main__" and sys.argv[1:] == ["--worker"]:
    _worker()
