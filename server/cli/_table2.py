"""After ``covcon sweep ch6-sim``: Fig. 6.5 / Table 2, every range variant and the no-search
baseline on the same seeds."""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from covcon import sim
from covcon.sim.table2 import TABLE2_VARIANTS, sweep_table2

from ._common import Progress

#: Table 2's row that is the plain ch6-sim preset
NO_LIMIT = "no limit"


def write_table2(res: sim.SweepResult, count: int, args: argparse.Namespace,
                 out: Path) -> None:
    """Run the other rows over ``count`` seeds (``res``: the sweep just run, the
    :data:`NO_LIMIT` row); write table2.txt, table2_mean_H.csv, table2.json (and, with
    ``--plot``, table2_mean_H.png) and print the table."""
    from covcon.sim.report import plot_variants, write_json

    text, results = sweep_table2(
        range(count), jobs=args.jobs, t_final=args.t_final, done={NO_LIMIT: res},
        cluster=args.cluster,
        progress=lambda label, d, t: Progress(f"table 2 {label}")(d, t))
    (out / "table2.txt").write_text(text + "\n")
    t = res.t
    with (out / "table2_mean_H.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", *(f"mean_H[{lab}]" for lab in results),
                    *(f"std_H[{lab}]" for lab in results)])
        cols = [np.interp(t, r.t, r.mean_H) for r in results.values()]
        cols += [np.interp(t, r.t, r.std_H) for r in results.values()]
        for k, tk in enumerate(t):
            w.writerow([f"{tk:.6g}", *(f"{c[k]:.10g}" for c in cols)])
    write_json(out / "table2.json", {
        label: {"preset": TABLE2_VARIANTS[label], "seeds": list(r.seeds),
                "H_at_times": [s.get("H_at_times") for s in r.summaries],
                "detected_targets": [s.get("detected_targets") for s in r.summaries]}
        for label, r in results.items()})
    if args.plot:
        plot_variants({lab: (r.t, r.mean_H) for lab, r in results.items()},
                      f"{TABLE2_VARIANTS[NO_LIMIT]}: mean H_exact over {count} seeds",
                      out / "table2_mean_H.png")
    print(text)
