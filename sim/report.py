"""Run outputs: summary.json, metrics.csv and trajectory.csv of a run, JSON files, and
figures like the source's (matplotlib ``Figure`` objects, no pyplot). Imports matplotlib,
so ``import sim`` leaves it out: import this module where figures are wanted."""

from ._report import plot_run, plot_sweep, plot_variants, write_json, write_run

__all__ = ["plot_run", "plot_sweep", "plot_variants", "write_json", "write_run"]
