"""``covcon sweep``: a preset over a grid of values x many seeds, in parallel, resumable
from its journal (``runs.jsonl``)."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from covcon import sim
from covcon.sim.table2 import TABLE2_VARIANTS

from ._common import SweepProgress, add_scenario_args, cluster, positive_int, scenario
from ._table2 import NO_LIMIT, write_table2


def parse_grid(items: Sequence[str]) -> dict[str, list]:
    """``--grid PATH=V1,V2,...``: the values are JSON (``[V1,V2,...]``; a list value keeps
    its commas), else comma-separated, each JSON or a bare string (``kind=gv,gmw``)."""
    out: dict[str, list] = {}
    for item in items:
        path, sep, raw = item.partition("=")
        path = path.strip()
        if not sep or not path:
            raise ValueError(f"--grid {item!r}: expected PATH=V1,V2,...")
        if path in out:
            raise ValueError(f"--grid {path}: given twice")
        try:
            values = json.loads(f"[{raw}]")
        except json.JSONDecodeError:
            values = []
            for v in raw.split(","):
                try:
                    values.append(json.loads(v))
                except json.JSONDecodeError:
                    values.append(v.strip())
        if not values:
            raise ValueError(f"--grid {path}: no values")
        out[path] = values
    return out


def _journal(path: Path) -> list[sim.RunRecord]:
    """The runs recorded in ``runs.jsonl`` (a line cut short by a kill is skipped)."""
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(sim.RunRecord.from_json(json.loads(line)))
        except (ValueError, KeyError, TypeError):
            continue
    return out


def _sweep(args: argparse.Namespace) -> int:
    from covcon.sim.report import plot_grid_sweep, write_grid_sweep, write_json

    sc = scenario(args)
    grid = parse_grid(args.grid or [])
    count = args.seeds if args.seeds is not None else (sc.monte_carlo or 10)
    points = sim.expand_grid(sc, grid)  # a bad path or value: one line before any run
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    journal = out / "runs.jsonl"
    done = _journal(journal)
    bar = SweepProgress(f"sweep {sc.name}")
    with journal.open("a") as fh:
        if fh.tell() and not journal.read_bytes().endswith(b"\n"):
            fh.write("\n")  # after a line cut short: start a new one

        def on_run(rec: sim.RunRecord) -> None:
            fh.write(json.dumps(rec.to_json()) + "\n")
            fh.flush()  # a killed sweep keeps every run that had ended
            bar.failed += not rec.ok

        t0 = time.perf_counter()
        try:
            res = sim.grid_sweep(sc, grid, range(count), jobs=args.jobs, cluster=args.cluster,
                                 t_final=args.t_final, done=done, on_run=on_run,
                                 progress=bar)
        except ImportError as exc:  # --cluster without dask: name the extra
            raise ValueError(str(exc)) from None
        wall = time.perf_counter() - t0
    stats = write_grid_sweep(res, out)
    ok = [r.summary for r in res.runs if r.summary is not None]
    h0 = np.array([s["H_initial"] for s in ok])
    h1 = np.array([s["H_final"] for s in ok])
    write_json(out / "sweep.json", {
        "preset": sc.name, "grid": grid, "seeds": list(res.seeds), "points": len(points),
        "runs": len(res.runs), "resumed": res.resumed, "failed": len(res.failed),
        "cluster": args.cluster, "wall_s": wall,
        "H_initial_mean": float(h0.mean()) if ok else None,
        "H_final_mean": float(h1.mean()) if ok else None,
        "H_final_std": float(h1.std()) if ok else None})
    if args.plot:
        plot_grid_sweep(res, out)
    resumed = f", {res.resumed} already in {out}" if res.resumed else ""
    print(f"{sc.name}: {len(points)} grid point{'s' * (len(points) > 1)} x {count} seeds = "
          f"{len(res.runs)} runs{resumed} in {wall:.1f} s"
          + (f"; mean H {h0.mean():.5g} -> {h1.mean():.5g} (std {h1.std():.3g})" if ok else "")
          + f"; wrote {out}")
    if grid and len(stats) <= 50:
        for s in stats:
            mean, std = s.metrics.get("H_final", (math.nan, math.nan))
            vals = ", ".join(f"{k}={json.dumps(v)}" for k, v in s.values.items())
            print(f"  {vals}: H_final {mean:.5g} +- {std:.3g} ({s.runs} runs"
                  + (f", {s.failed} failed)" if s.failed else ")"))
    if res.failed:
        first = res.failed[0]
        print(f"covcon: {len(res.failed)} of {len(res.runs)} runs failed (the error column "
              f"of summaries.csv; re-run to retry them); first: point {first.point} seed "
              f"{first.seed}: {first.error}", file=sys.stderr)
        return 1
    # the plain ch6-sim preset (Table 2's "no limit" row): also run the other rows
    if args.scenario == TABLE2_VARIANTS[NO_LIMIT] and not args.set and not grid:
        write_table2(res.seed_result(), count, args, out)
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    sweep = sub.add_parser("sweep", help="run a preset over a grid of values x many seeds, "
                           "in parallel (resumable)")
    add_scenario_args(sweep)
    sweep.add_argument("--seeds", type=positive_int, default=None,
                       help="number of seeds 0..K-1 (default: the preset's monte_carlo)")
    sweep.add_argument("--grid", action="append", metavar="PATH=V1,V2,...",
                       help="run every combination of these values (JSON, paths as "
                            "--set), e.g. --grid agents.0.health=0.25,0.5,1")
    sweep.add_argument("--jobs", type=positive_int, default=None,
                       help="worker processes of the pool or of --cluster local "
                            "(default: all cores)")
    sweep.add_argument("--cluster", type=cluster, default=None,
                       metavar="local|tcp://HOST:8786",
                       help="run on a Dask cluster: 'local' starts one on this machine, "
                            "an address submits to a running scheduler (pip install "
                            "covcon[cluster])")
    sweep.set_defaults(func=_sweep)
