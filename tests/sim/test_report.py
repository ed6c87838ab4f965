"""Run outputs and figures (sim.report)."""

from __future__ import annotations

import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent("""
    import sys
    from pathlib import Path

    import matplotlib
    import numpy as np

    matplotlib.use("svg")  # the caller's backend: the report must leave it alone
    from covcon import sim
    import covcon.sim.report as report

    out = Path(sys.argv[1])
    sc = {"field": {"rectangle": [0, 0, 4, 4]}, "dt": 0.1,
          "agents": [{"model": "single", "p": [0.5 + i, 0.5]} for i in range(3)]}
    res = sim.simulate(sc, t_final=0.3)
    files = report.plot_run(res, out)
    t = np.linspace(0.0, 1.0, 5)
    files.append(report.plot_sweep(t, t, 0.1 * t, "sweep", out / "sweep.png"))
    files.append(report.plot_variants({"a": (t, t), "b": (t, 2 * t)}, "v", out / "v.png"))
    summary = report.write_run(res, out)
    assert summary["steps"] == 3 and (out / "metrics.csv").exists()
    assert all(f.stat().st_size > 0 and f.read_bytes()[:4] == b"\\x89PNG" for f in files)
    assert matplotlib.get_backend() == "svg", matplotlib.get_backend()
    assert "matplotlib.pyplot" not in sys.modules
    print(len(files))
""")


def test_figures_leave_the_callers_backend_and_pyplot_alone(tmp_path):
    out = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path)], capture_output=True,
                         text=True)
    assert out.returncode == 0, out.stdout + out.stderr
    assert out.stdout.split() == ["5"]
