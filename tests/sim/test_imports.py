import ast
import pathlib
import subprocess
import sys

FORBIDDEN = {"covcon.server", "fastapi", "viser", "zenoh", "uvicorn", "starlette"}
SIM = pathlib.Path(__file__).resolve().parents[2] / "sim"


def _package(path: pathlib.Path) -> tuple[str, ...]:
    """The package a sim source file is in: ``sim/_vehicles/_base.py`` -> covcon.sim._vehicles."""
    return ("covcon", "sim", *path.parent.relative_to(SIM).parts)


def _imported(node: ast.AST, package: tuple[str, ...]) -> list[str]:
    """The absolute names an import statement of a module in ``package`` names: the modules,
    and ``module.name`` for each ``from module import name`` (relative ones resolved)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if not isinstance(node, ast.ImportFrom):
        return []
    base = [*package[:len(package) - node.level + 1]] if node.level else []
    module = [*base, *(node.module.split(".") if node.module else [])]
    return [".".join([*module, a.name]) for a in node.names]


def test_sim_source_imports_no_server_side_package():
    for path in SIM.rglob("*.py"):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            for name in _imported(node, _package(path)):
                assert not _forbidden(name), f"{path.relative_to(SIM)} imports {name}"


def _forbidden(module: str) -> bool:
    return any(module == f or module.startswith(f + ".") for f in FORBIDDEN)


def test_importing_sim_loads_no_server_side_module():
    code = ("import sys, covcon.sim; bad = sorted(m for m in sys.modules if any(m == f or "
            f"m.startswith(f + '.') for f in {sorted(FORBIDDEN)!r})); print(bad); "
            "sys.exit(1 if bad else 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def _module(parts: list[str]) -> str | None:
    """The sim module (``_engine``, ``_vehicles`` for its package, ``_vehicles._base``) that a
    name below covcon.sim is or is an attribute of; None for covcon.sim itself."""
    while parts and not (SIM.joinpath(*parts).with_suffix(".py").is_file()
                         or (SIM.joinpath(*parts) / "__init__.py").is_file()):
        parts = parts[:-1]
    return ".".join(parts) or None


def _sim_imports(tree: ast.Module, package: tuple[str, ...]) -> set[str]:
    """The sim modules a module of ``package`` imports anywhere in it (top level and inside
    functions), relative imports of any level included."""
    out: set[str] = set()
    for node in ast.walk(tree):
        for name in _imported(node, package):
            parts = name.split(".")
            if parts[:2] == ["covcon", "sim"] and (m := _module(parts[2:])) is not None:
                out.add(m)
    return out


def _module_name(path: pathlib.Path) -> str:
    """``sim/_engine.py`` -> ``_engine``; ``sim/_vehicles/__init__.py`` -> ``_vehicles``."""
    parts = path.relative_to(SIM).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` (module -> modules it imports), or None."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        path.append(m)
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                return [*path[path.index(d):], d]
            if d not in state and (found := visit(d)) is not None:
                return found
        path.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)) is not None:
            return found
    return None


def test_the_cycle_finder_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_sim_modules_import_each_other_without_a_cycle():
    graph = {_module_name(p): _sim_imports(ast.parse(p.read_text(), filename=str(p)),
                                           _package(p))
             for p in SIM.rglob("*.py") if p != SIM / "__init__.py"}
    assert "_vehicles._base" in graph["_vehicles"] and "_vocab" in graph["_vehicles._base"]
    assert (cycle := _cycle(graph)) is None, " -> ".join(cycle)


def test_sim_modules_import_sim_modules_at_the_top_only():
    """Imports inside functions would hide cycles from the graph above (and from Python)."""
    for path in SIM.rglob("*.py"):
        tree = ast.parse(path.read_text(), filename=str(path))
        for fn in ast.walk(tree):
            if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef):
                nested = ast.Module(body=fn.body, type_ignores=[])
                assert not _sim_imports(nested, _package(path)), \
                    f"{path.relative_to(SIM)}: {fn.name} imports sim modules"


def test_importing_sim_leaves_out_matplotlib_and_the_report():
    code = ("import sys, covcon.sim; bad = sorted(m for m in sys.modules if m.split('.')[0] == "
            "'matplotlib' or m == 'covcon.sim._report'); print(bad); sys.exit(1 if bad else 0)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


PUBLIC = ["covcon.sim", "covcon.sim.mission", "covcon.sim.search", "covcon.sim.table2",
          "covcon.sim.report"]


def test_public_modules_export_what_they_list():
    import importlib

    for name in PUBLIC:
        mod = importlib.import_module(name)
        assert len(set(mod.__all__)) == len(mod.__all__), name
        for attr in mod.__all__:
            assert not attr.startswith("_"), f"{name}.{attr}"
            assert hasattr(mod, attr), f"{name}.{attr}"


def test_what_the_server_and_bench_use_is_public():
    from covcon import sim
    from covcon.sim import mission, report, search, table2  # noqa: F401  (loads sim.x)
    wanted = {
        sim: ["apply_event", "build_density", "field_coverage", "parse_scenario_text",
              "DensitySpec", "sweep", "SweepCancelled", "SweepResult", "make_runner",
              "Runner", "polygon_moments_quadrature"],
        sim.mission: ["MissionParams", "MissionState", "build_mission", "engine_params",
                      "mission_metrics", "mission_step"],
        sim.search: ["lookahead_paths", "SearchState", "SearchParams", "ProbabilityMaps",
                     "footprint_cells", "presence_table", "decide", "path_scores",
                     "apply_observations", "map_priority"],
        sim.table2: ["TABLE2_VARIANTS", "sweep_table2", "table2"],
        sim.report: ["plot_run", "write_run", "plot_sweep", "write_json", "plot_variants"],
    }
    for mod, names in wanted.items():
        missing = [n for n in names if n not in mod.__all__]
        assert not missing, (mod.__name__, missing)
