import ast
import pathlib
import subprocess
import sys

FORBIDDEN = {"server", "fastapi", "viser", "zenoh", "uvicorn", "starlette"}
SIM = pathlib.Path(__file__).resolve().parents[2] / "sim"


def test_sim_source_imports_no_server_side_package():
    for path in SIM.rglob("*.py"):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            for name in names:
                assert name.split(".")[0] not in FORBIDDEN, f"{path.name} imports {name}"


def test_importing_sim_loads_no_server_side_module():
    code = ("import sys, sim; bad = sorted(m for m in sys.modules if m.split('.')[0] in "
            f"{sorted(FORBIDDEN)!r}); print(bad); sys.exit(1 if bad else 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr
