"""The server and the benchmarks use the engine through its public API only."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def private_engine_uses(path: Path) -> list[str]:
    """``covcon.sim._x`` imported (``import covcon.sim._x``, ``from covcon.sim._x import ...``)
    or reached as an attribute (``sim._x``) in one file, with line numbers."""
    tree = ast.parse(path.read_text(), str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module.startswith("covcon.sim._"):
                found.append(f"{path.name}:{node.lineno} from {node.module}")
        elif isinstance(node, ast.Import):
            found += [f"{path.name}:{node.lineno} import {a.name}" for a in node.names
                      if a.name.startswith("covcon.sim._")]
        elif (isinstance(node, ast.Attribute) and node.attr.startswith("_")
              and isinstance(node.value, ast.Name) and node.value.id == "sim"):
            found.append(f"{path.name}:{node.lineno} sim.{node.attr}")
    return found


def test_server_and_bench_use_only_the_public_engine_api():
    files = sorted([*(ROOT / "server").rglob("*.py"), *(ROOT / "bench").rglob("*.py")])
    assert len(files) > 20
    found = [u for f in files for u in private_engine_uses(f)]
    assert found == [], found


def test_the_check_sees_each_form(tmp_path):
    f = tmp_path / "x.py"
    f.write_text("import covcon.sim._grid\nfrom covcon.sim._mission import a\n"
                 "from covcon import sim\nsim._scenario.b\n"
                 "from covcon.sim import report\nfrom . import _schemas\n")
    assert len(private_engine_uses(f)) == 3
