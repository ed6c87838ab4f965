"""The docs the code cites: README.md stays a short front door, and every "docs/model.md X"
a comment, preset or test cites names a section or reading that docs/model.md has."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "docs" / "model.md"
CITE = re.compile(r"docs/model\.md(?:\s+(?:section\s+)?(A\d+|\d+)\b)?")


def _cited() -> set[str]:
    labels: set[str] = set()
    for top in ("sim", "server", "bench", "tests", "scripts", "web_assets"):
        for path in (ROOT / top).rglob("*"):
            if path.suffix in {".py", ".yaml", ".js"} and path.is_file():
                labels |= {m for m in CITE.findall(path.read_text()) if m}
    return labels


def test_every_cited_label_of_the_model_exists():
    text = MODEL.read_text()
    sections = set(re.findall(r"^## (\d+)\. ", text, re.M))
    readings = set(re.findall(r"^- \*\*(A\d+)\. ", text, re.M))
    assert sections == {str(i) for i in range(10)}
    assert readings == {f"A{i}" for i in range(1, 14)}
    cited = _cited()
    assert {"A5", "A12", "9"} <= cited  # the scan finds citations at all
    missing = sorted(c for c in cited if c not in sections | readings)
    assert not missing, missing


def test_readme_is_a_short_front_door():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 200
    first = "\n".join(lines[:60])
    assert "python3 -m venv .venv && .venv/bin/pip install -q -e . && .venv/bin/covcon serve" \
        in first
    assert "./scripts/test" in first
    assert "SPEC" not in "\n".join(lines)
    for page in ("model", "security", "sweeps", "deploy", "benchmarks", "ros2"):
        assert f"docs/{page}.md" in "\n".join(lines), page
        assert (ROOT / "docs" / f"{page}.md").is_file(), page


EXAMPLES = sorted((ROOT / "docs" / "examples").glob("*.yaml"))


def test_there_are_example_scenarios():
    assert "ros2-lab.yaml" in {p.name for p in EXAMPLES}


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_every_example_scenario_loads_and_runs_headless(path):
    """docs/examples/*.yaml load as they are; an agent with a ROS 2 link is external, and
    headless (no bridge, no poses) it holds still while the simulated agents cover."""
    from covcon import sim

    sc = sim.load_scenario(path)
    linked = [i for i, a in enumerate(sc.agents) if a.ros2 is not None]
    for i in linked:
        assert sc.agents[i].source == "external", sc.agents[i].id
    r = sim.simulate(sc, t_final=min(1.0, sc.t_final))
    assert np.isfinite(r.positions).all()
    for i in linked:
        assert np.array_equal(r.positions[-1][i], r.positions[0][i]), sc.agents[i].id


def test_every_cited_section_of_the_ros2_page_exists():
    """Code cites docs/ros2.md sections by title (docs/ros2.md, "Frames")."""
    cite = re.compile(r'docs/ros2\.md, "([^"]+)"')
    cited = set()
    for top in ("sim", "server"):
        for path in (ROOT / top).rglob("*.py"):
            cited |= set(cite.findall(path.read_text()))
    assert "Frames" in cited  # the scan finds citations at all
    titles = set(re.findall(r"^#+ (.+)$", (ROOT / "docs" / "ros2.md").read_text(), re.M))
    assert cited <= titles, sorted(cited - titles)
