"""``covcon export``: a stored run out of the database, as an MCAP file for Foxglove and
ROS 2 (``--mcap FILE``), or a rosbag2 directory (``--mcap DIR/``). docs/foxglove.md."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ._common import non_negative_int, positive_float


def _export(args: argparse.Namespace) -> int:
    from ..export import DEFAULT_SCENE_HZ, export_path
    from ..store import Store

    db = Path(args.db)
    if not db.is_file():
        raise FileNotFoundError(f"no database at {db} (pass --db, the file covcon serve "
                                f"was given)")
    store = Store(db)
    try:
        hz = DEFAULT_SCENE_HZ if args.scene_hz is None else args.scene_hz
        path, summary = export_path(store, args.run_id, args.mcap, epoch=args.epoch,
                                    scene_hz=hz, frames=[] if args.no_scene else None)
    finally:
        store.close()
    total = sum(summary.messages.values())
    out = sys.stderr if str(path) == "-" else sys.stdout  # "-": the file is stdout
    size = "" if str(path) == "-" else f", {path.stat().st_size / 1e6:.1f} MB"
    print(f"{path}: {total} messages on {len(summary.messages)} topics{size}", file=out,
          flush=True)
    for note in summary.notes:
        print(f"  note: {note}", file=out)
    return 0


def _scene_hz(text: str) -> float:
    from ..export import MAX_SCENE_HZ, MIN_SCENE_HZ

    v = positive_float(text)
    if not MIN_SCENE_HZ <= v <= MAX_SCENE_HZ:
        raise argparse.ArgumentTypeError(f"expected {MIN_SCENE_HZ:g} to {MAX_SCENE_HZ:g} "
                                         f"scene frames per run second, got {text}")
    return v


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export a stored run (MCAP for Foxglove / ROS 2)")
    p.add_argument("run_id", metavar="RUN_ID", help="a run's id (GET /api/runs)")
    p.add_argument("--mcap", required=True, metavar="FILE|DIR/",
                   help="the MCAP file to write ('-': stdout); a directory (ending in /, or "
                        "existing): a rosbag2 bag with metadata.yaml beside the Foxglove file")
    p.add_argument("--epoch", type=non_negative_int, default=None, metavar="E",
                   help="the run's epoch (+1 at each reset; default: its current one)")
    p.add_argument("--scene-hz", type=_scene_hz, default=None, metavar="H",
                   help="scene frames per run second (default 2; the poses: every stored step)")
    p.add_argument("--no-scene", action="store_true",
                   help="no scene and grids (no re-simulation: seconds for a long run)")
    p.add_argument("--db", default="covcon.sqlite", help="SQLite file (default "
                   "./covcon.sqlite)")
    p.set_defaults(func=_export)
