"""The house's plan, read from the code's own imports (module level and inside functions): every room
(a subpackage, or a top-level module) imports only rooms on lower floors, no modules import each other
in a circle, and no module outgrows one job (600 lines)."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "src" / "trajwp"

# Floors, lowest first; a room may import the rooms of the floors below its own, never above or beside.
FLOORS: list[set[str]] = [
    {"trajwp", "errors"},  # the package's root (its version) and the error types
    {"atomic", "config_fields", "processes", "ray_address"},  # files, configs, processes
    {"run_folder"},  # a command's output folder: its lock, its identity, its log
    {"geometry"},  # frames, the polar grid, the TSDF
    {"sim"},  # the simulator, episodes, the VLN-CE measures, the Gymnasium env
    {"world", "models"},  # the procedural world over the simulator; the networks and their loading
    {"data"},  # the benchmark, Algorithm 1, the TWP's training data
    {"nav"},  # the navigator: maps, executors, policies and the episode runner
    {"eval", "viz"},  # evaluation and the figures
    {"train", "report"},  # training (validated with the evaluation harness); the HTML report
    {"pipeline"},  # reproduce and ship
    {"cli"},
]
MAX_LINES = 600


def _modules() -> dict[str, Path]:
    modules = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return modules


def _imports(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the package's modules it imports (``from a.b import c`` counts module ``a.b.c`` where
    that is a module, else ``a.b``)."""

    def resolve(name: str) -> str:
        while name not in modules:
            name = name.rpartition(".")[0]
        return name

    edges: dict[str, set[str]] = {}
    for name, path in modules.items():
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] == "trajwp":
                found |= {resolve(f"{node.module}.{alias.name}") for alias in node.names}
            elif isinstance(node, ast.Import):
                found |= {resolve(a.name) for a in node.names if a.name.split(".")[0] == "trajwp"}
        edges[name] = found - {name}
    return edges


def _room(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def test_every_room_has_a_floor():
    rooms = {_room(m) for m in _modules()}
    placed = set().union(*FLOORS)
    assert rooms - placed == set(), "place the new room on a floor of FLOORS"
    assert sum(len(f) for f in FLOORS) == len(placed), "a room on two floors"


def test_no_import_runs_up_or_sideways():
    floor = {room: level for level, rooms in enumerate(FLOORS) for room in rooms}
    upward = sorted(
        f"{module} -> {target}"
        for module, targets in _imports(_modules()).items()
        for target in targets
        if _room(module) != _room(target) and floor[_room(target)] >= floor[_room(module)]
    )
    assert upward == []


def test_no_modules_import_each_other_in_a_circle():
    edges = _imports(_modules())
    circles, state = [], {}  # module -> "open" while on the path, "done" after

    def visit(module: str, path: list[str]) -> None:
        state[module] = "open"
        for target in sorted(edges[module]):
            if state.get(target) == "open":
                circles.append(" -> ".join([*path[path.index(target) :], target]))
            elif target not in state:
                visit(target, [*path, target])
        state[module] = "done"

    for module in sorted(edges):
        if module not in state:
            visit(module, [module])
    assert circles == []


def test_the_plan_finds_what_it_looks_for():
    """The checks above could pass by reading nothing: the graph holds the imports every reader knows."""
    edges = _imports(_modules())
    assert "trajwp.nav.episode_runner" in edges["trajwp.eval.harness"]
    assert "trajwp.nav.episode_runner" in edges["trajwp.train.decision_cache"]
    assert "trajwp.sim.measures" in edges["trajwp.sim.env"]
    assert "trajwp.models.weights" in edges["trajwp.models.encoders"]


def test_no_module_holds_two_jobs_by_its_length():
    long = {
        str(p.relative_to(PACKAGE)): n
        for p in PACKAGE.rglob("*.py")
        if (n := len(p.read_text().splitlines())) > MAX_LINES
    }
    assert long == {}


def test_no_test_module_imports_another():
    """Shared fixtures and tiny configs live in conftest.py and its helper modules, never in a test."""
    tests = Path(__file__).resolve().parent
    names = {p.stem for p in tests.glob("test_*.py")}
    found = sorted(
        f"{path.name} imports {target}"
        for path in tests.glob("*.py")
        for node in ast.walk(ast.parse(path.read_text()))
        for target in (
            [node.module]
            if isinstance(node, ast.ImportFrom) and node.module
            else [a.name for a in node.names]
            if isinstance(node, ast.Import)
            else []
        )
        if target in names
    )
    assert found == []
