"""Where an export goes: a file, a rosbag2 directory, or a stream of chunks (REST).

A directory (``--mcap DIR/``, or one that exists) is a rosbag2 bag that ``ros2 bag info``
and rosbags read: ``DIR/<DIR>_0.mcap`` in the ``ros2`` profile with the ROS 2 topics (the
poses: rosbag2 and rosbags take only CDR channels) and its ``metadata.yaml`` (rosbag2
format version 5, which Humble and later read); beside it, outside the bag's file list,
``DIR/<run>-e<epoch>.mcap``, the whole recording for Foxglove.

:class:`McapStream` runs an export on a thread of its own into a bounded queue of chunks,
read by whoever streams them (``GET /export.mcap``): never the whole file in memory, and
the export waits while the reader is slow.
"""

from __future__ import annotations

import io
import os
import queue
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import yaml

from ..store import Store
from ._channels import QOS
from ._ros2 import POSE_STAMPED
from ._writer import DEFAULT_SCENE_HZ, Summary, _Cancelled, export_mcap

__all__ = ["FdWriter", "McapStream", "export_path", "is_bag_dir", "write_bag"]


def is_bag_dir(path: str | Path) -> bool:
    """Whether ``path`` asks for a directory: it ends with a separator or is one."""
    text = os.fspath(path)
    return text.endswith(("/", os.sep)) or Path(text).is_dir()


def _metadata(name: str, summary: Summary) -> dict[str, Any]:
    start = summary.start_ns or 0
    duration = (summary.end_ns or start) - start
    total = sum(summary.messages.values())
    return {"rosbag2_bagfile_information": {
        "version": 5, "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": total,
        "topics_with_message_count": [
            {"topic_metadata": {"name": topic, "type": POSE_STAMPED,
                                "serialization_format": "cdr",
                                "offered_qos_profiles": QOS},
             "message_count": n} for topic, n in sorted(summary.messages.items())],
        "compression_format": "", "compression_mode": "",
        "relative_file_paths": [name],
        "files": [{"path": name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": total}]}}


def write_bag(store: Store, run_id: str, directory: str | Path, *, epoch: int | None = None,
              scene_hz: float = DEFAULT_SCENE_HZ, frames: Any = None) -> tuple[Path, Summary]:
    """The rosbag2 directory of the epoch (see the module); returns the Foxglove file's
    path and its summary."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    name = f"{d.resolve().name}_0.mcap"
    ros = export_mcap(store, run_id, d / name, epoch=epoch, ros2_only=True)
    (d / "metadata.yaml").write_text(yaml.safe_dump(_metadata(name, ros), sort_keys=False),
                                     encoding="utf-8")
    holder: dict[str, Any] = {}
    full = _tmp(d / "covcon.mcap")
    summary = export_mcap(store, run_id, full, epoch=epoch, scene_hz=scene_hz, frames=frames,
                          on_run=lambda r: holder.setdefault("run", r))
    dest = d / f"{run_id}-e{holder['run'].epoch}.mcap"
    full.replace(dest)
    return dest, summary


def _tmp(path: Path) -> Path:
    return path.with_name(f".{path.name}.part")


class FdWriter(io.RawIOBase):
    """A file descriptor (a pipe: ``covcon export --mcap -``'s stdout) as the MCAP writer's
    file: written in order, never seeking back."""

    def __init__(self, fd: int) -> None:
        super().__init__()
        self.fd = fd
        self._pos = 0

    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def tell(self) -> int:
        return self._pos

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        if {io.SEEK_SET: offset, io.SEEK_CUR: self._pos + offset}.get(whence) != self._pos:
            raise OSError("a pipe cannot seek")
        return self._pos

    def write(self, data: Any) -> int:
        view = memoryview(bytes(data))
        n = len(view)
        while view:
            view = view[os.write(self.fd, view):]
        self._pos += n
        return n

    def flush(self) -> None:
        pass


def export_path(store: Store, run_id: str, path: str | Path, *, epoch: int | None = None,
                scene_hz: float = DEFAULT_SCENE_HZ, frames: Any = None
                ) -> tuple[Path, Summary]:
    """Export to ``path``: ``-`` is stdout; a directory (:func:`is_bag_dir`) becomes a
    rosbag2 bag, anything else one MCAP file (written beside as ``.<name>.part``, renamed
    when complete). Returns the Foxglove file's path and its summary; OSError for a path
    that cannot be written."""
    if os.fspath(path) == "-":
        return Path("-"), export_mcap(store, run_id, FdWriter(sys.stdout.fileno()),
                                      epoch=epoch, scene_hz=scene_hz, frames=frames)
    if is_bag_dir(path):
        return write_bag(store, run_id, path, epoch=epoch, scene_hz=scene_hz, frames=frames)
    dest = Path(path)
    if not dest.parent.is_dir():
        raise FileNotFoundError(f"{dest.parent} is not a directory")
    if not os.access(dest.parent, os.W_OK):
        raise PermissionError(f"cannot write in {dest.parent}")
    part = _tmp(dest)
    try:
        summary = export_mcap(store, run_id, part, epoch=epoch, scene_hz=scene_hz,
                              frames=frames)
        part.replace(dest)
    finally:
        part.unlink(missing_ok=True)
    return dest, summary


class McapStream(io.RawIOBase):
    """An export written on a thread into a bounded queue of chunks (``chunk`` bytes,
    ``depth`` of them at most), read by iterating (:meth:`chunks`). The MCAP writer sees a
    file that is written in order and never seeks back (``disable_seeking``)."""

    def __init__(self, chunk: int = 256 * 1024, depth: int = 8) -> None:
        super().__init__()
        self.chunk = chunk
        self.q: queue.Queue[bytes | BaseException | None] = queue.Queue(maxsize=depth)
        self.cancel = threading.Event()
        self._buf = bytearray()
        self._pos = 0
        self.thread: threading.Thread | None = None
        self.proc: subprocess.Popen[bytes] | None = None

    # --- the file the writer writes ---------------------------------------------------------
    def writable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def tell(self) -> int:
        return self._pos

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        target = {io.SEEK_SET: offset, io.SEEK_CUR: self._pos + offset}.get(whence)
        if target != self._pos:
            raise OSError("an MCAP stream cannot seek")
        return self._pos

    def write(self, data: Any) -> int:
        b = bytes(data)
        self._pos += len(b)
        if self.cancel.is_set():
            return len(b)
        self._buf += b
        if len(self._buf) >= self.chunk:
            self._put(bytes(self._buf))
            self._buf.clear()
        return len(b)

    def flush(self) -> None:
        pass

    def _put(self, item: bytes | BaseException | None) -> None:
        while not self.cancel.is_set():
            try:
                self.q.put(item, timeout=0.2)
                return
            except queue.Full:
                continue

    # --- the producer and the reader --------------------------------------------------------
    def start(self, store: Store, run_id: str, epoch: int | None, scene_hz: float,
              scene: bool = True) -> None:
        """Run the export in a process of its own (``covcon export --mcap -``: the replay's
        engine work never holds the server's interpreter), read by a thread of this one; a
        ``:memory:`` store, which another process cannot open, on a thread."""
        if store.path != ":memory:":
            self._start_process(store.path, run_id, epoch, scene_hz, scene)
            return

        def work() -> None:
            try:
                export_mcap(store, run_id, self, epoch=epoch, scene_hz=scene_hz,
                            frames=None if scene else [], cancel=self.cancel)
                if self._buf:
                    self._put(bytes(self._buf))
                    self._buf.clear()
                self._put(None)
            except _Cancelled:
                pass
            except BaseException as exc:  # the reader raises it
                self._put(exc)

        self.thread = threading.Thread(target=work, name=f"mcap-{run_id}", daemon=True)
        self.thread.start()

    def _start_process(self, db: str, run_id: str, epoch: int | None, scene_hz: float,
                       scene: bool) -> None:
        cmd = [sys.executable, "-m", "covcon.server.cli", "export", run_id, "--mcap", "-",
               "--db", db, "--scene-hz", repr(float(scene_hz))]
        if epoch is not None:
            cmd += ["--epoch", str(epoch)]
        if not scene:
            cmd.append("--no-scene")
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                stdin=subprocess.DEVNULL)
        self.proc = proc

        def read() -> None:
            assert proc.stdout is not None and proc.stderr is not None
            try:
                fd = proc.stdout.fileno()
                while not self.cancel.is_set() and (b := os.read(fd, self.chunk)):
                    self._put(b)
                err = proc.stderr.read().decode(errors="replace").strip()
                if proc.wait() != 0 and not self.cancel.is_set():
                    self._put(RuntimeError(f"the export failed: {err.splitlines()[-1:]}"))
                else:
                    self._put(None)
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
                proc.stdout.close()
                proc.stderr.close()

        self.thread = threading.Thread(target=read, name=f"mcap-{run_id}", daemon=True)
        self.thread.start()

    def next_chunk(self) -> bytes | None:
        """The next chunk (blocks), None at the end; re-raises the export's error."""
        item = self.q.get()
        if isinstance(item, BaseException):
            raise item
        return item

    def chunks(self) -> Iterator[bytes]:
        """Every chunk in order (blocking)."""
        try:
            while (c := self.next_chunk()) is not None:
                yield c
        finally:
            self.stop()

    def stop(self) -> None:
        """End the export early (the reader went away): its process is killed."""
        self.cancel.set()
        proc = self.proc
        if proc is not None and proc.poll() is None:
            proc.kill()
