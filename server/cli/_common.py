"""What several subcommands use: argparse value types, the scenario arguments of ``run`` and
``sweep``, and the progress lines on stderr."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from covcon import sim


def positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {v}")
    return v


def positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (np.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text}")
    return v


def cluster(text: str) -> str:
    if text != "local" and "://" not in text:
        raise argparse.ArgumentTypeError(f"expected 'local' or a scheduler address such as "
                                         f"tcp://HOST:8786, got {text!r}")
    return text


def non_negative_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (np.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text}")
    return v


def non_negative_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected an integer >= 0, got {v}")
    return v


def add_retention_args(p: argparse.ArgumentParser) -> None:
    """The retention policy's flags (``serve`` and ``db prune``; docs/storage.md)."""
    g = p.add_argument_group("retention policy (docs/storage.md)")
    g.add_argument("--keep-full-runs", type=non_negative_int, default=None, metavar="N",
                   help="the newest N runs kept as stored (default 3, "
                        "COVCON_RETENTION_FULL_RUNS)")
    g.add_argument("--keep-tail", type=non_negative_float, default=None, metavar="S",
                   help="s of run time at the end of each run kept as stored (default 300, "
                        "COVCON_RETENTION_TAIL_S)")
    g.add_argument("--thin-to", type=positive_float, default=None, metavar="HZ",
                   help="the rate older steps are thinned to (default 1 Hz, "
                        "COVCON_RETENTION_RATE_HZ)")
    g.add_argument("--run-cap", type=non_negative_float, default=None, metavar="MB",
                   help="MB one run may take (default 500, 0: none, "
                        "COVCON_RETENTION_RUN_CAP_MB)")
    g.add_argument("--db-cap", type=non_negative_float, default=None, metavar="MB",
                   help="MB the database's data may take (default 2000, 0: none, "
                        "COVCON_RETENTION_FILE_CAP_MB)")
    g.add_argument("--prune-every", type=positive_float, default=None, metavar="S",
                   help="s between two background passes (default 60, "
                        "COVCON_RETENTION_INTERVAL_S)")


def retention_overrides(args: argparse.Namespace) -> dict[str, Any]:
    """The retention flags given, as Settings fields."""
    return {"retention_full_runs": args.keep_full_runs, "retention_tail_s": args.keep_tail,
            "retention_rate_hz": args.thin_to, "retention_run_cap_mb": args.run_cap,
            "retention_file_cap_mb": args.db_cap,
            "retention_interval_s": args.prune_every}


def add_scenario_args(p: argparse.ArgumentParser) -> None:
    """The flags ``run`` and ``sweep`` share: the scenario, its overrides and the output."""
    p.add_argument("scenario", metavar="PRESET_OR_FILE",
                   help="a preset name (covcon presets) or a JSON / YAML scenario file")
    p.add_argument("--t-final", type=positive_float, default=None, help="s")
    p.add_argument("--set", action="append", metavar="PATH=VALUE",
                   help="override a scenario field, e.g. --set partition.kind=gv "
                        "--set agents.0.health=0.5 (values are JSON)")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--plot", action="store_true", help="also write PNG figures")


def _parse_sets(items: Sequence[str]) -> dict[str, Any]:
    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--set {item!r}: expected path=value")
        path, raw = item.split("=", 1)
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw  # a bare string such as --set partition.kind=gv
        out[path.strip()] = value
    return out


def scenario(args: argparse.Namespace) -> sim.Scenario:
    """The preset or file of ``args.scenario`` with the ``--set`` overrides."""
    sc = sim.load_scenario(args.scenario)
    sets = _parse_sets(args.set or [])
    return sc.with_overrides(sets) if sets else sc


class Progress:
    """A one-line progress bar on a terminal's stderr; silent otherwise."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.on = sys.stderr.isatty()
        self.last = -1

    def __call__(self, done: float, total: float) -> None:
        if not self.on or total <= 0:
            return
        pct = int(100 * min(done / total, 1.0))
        if pct != self.last:
            self.last = pct
            bar = "#" * (pct // 4)
            sys.stderr.write(f"\r{self.label} [{bar:<25}] {pct:3d}%")
            if pct == 100:
                sys.stderr.write("\n")
            sys.stderr.flush()


def duration(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = round(s)
    return (f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else
            f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s")


class SweepProgress:
    """``label [####    ] done/total runs, F failed, ETA 1m05s`` on a terminal's stderr
    (silent otherwise); the ETA from this session's pace."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.on = sys.stderr.isatty()
        self.t0 = time.monotonic()
        self.failed = 0

    def line(self, done: int, total: int) -> str:
        rate = done / max(time.monotonic() - self.t0, 1e-9)
        eta = (total - done) / rate if done else math.inf
        bar = "#" * (25 * done // max(total, 1))
        failed = f", {self.failed} failed" if self.failed else ""
        return f"{self.label} [{bar:<25}] {done}/{total} runs{failed}, ETA {duration(eta)}"

    def __call__(self, done: int, total: int) -> None:
        if self.on:
            end = "\n" if done >= total else ""
            sys.stderr.write(f"\r{self.line(done, total):<79}{end}")
            sys.stderr.flush()
