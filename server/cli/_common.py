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
