"""The house rules the layout promises, read from the source: no import cycles, no private
name imported across modules, the core imports nothing above it, and every module is an
attribute of ``planner``."""

import ast
from pathlib import Path

import planner

PACKAGE = Path(planner.__file__).parent
#: Modules every other one may build on, which import nothing outside this set.
CORE = {"errors", "compiled", "result", "terrain", "charts", "problem", "clairaut"}


def _imports() -> dict[str, list[tuple[str, str]]]:
    """Module -> the (module, name) pairs it imports from the package."""
    out = {}
    for path in sorted(PACKAGE.glob("*.py")):
        pairs = []
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module:
                pairs += [(node.module.split(".")[0], a.name) for a in node.names]
        out[path.stem] = pairs
    return out


def test_no_import_cycles():
    graph = {m: {d for d, _ in pairs} for m, pairs in _imports().items()}

    def reachable(m: str) -> set[str]:
        seen, todo = set(), list(graph.get(m, ()))
        while todo:
            d = todo.pop()
            if d not in seen:
                seen.add(d)
                todo += graph.get(d, ())
        return seen
    assert [m for m in graph if m in reachable(m)] == []


def test_no_private_name_crosses_a_module():
    private = [(m, d, name) for m, pairs in _imports().items() for d, name in pairs
               if name.startswith("_") and not name.startswith("__")]
    assert private == []


def test_the_core_imports_only_the_core():
    for m in CORE:
        assert {d for d, _ in _imports()[m]} <= CORE, m


def test_every_module_is_an_attribute_of_planner():
    modules = {p.stem for p in PACKAGE.glob("*.py")} - {"__init__", "__main__"}
    assert modules == set(planner.SUBMODULES)
    for name in planner.SUBMODULES:
        assert getattr(planner, name).__name__ == f"planner.{name}"


#: The layers, lowest first (README, "Modules, by layer"): a module imports only from its
#: own layer and those below. ``certify`` sits right above the core: it is the one
#: certification every solver calls on the paths it builds.
LAYERS = [CORE, {"certify"},
          {"integrator", "lattice", "shooting", "paper", "transcription", "ritz",
           "collocation", "geodesic"},
          {"search", "verification", "api"},
          {"scenarios", "baselines", "sensitivity", "sweeps", "compare"},
          {"readers", "plotting", "output", "cli"}]


def test_lower_layers_never_import_higher_ones():
    assert set().union(*LAYERS) == set(planner.SUBMODULES)
    level = {m: k for k, layer in enumerate(LAYERS) for m in layer}
    upward = [(m, d) for m, pairs in _imports().items() if m in level
              for d in {d for d, _ in pairs} if d in level and level[d] > level[m]]
    assert upward == []


def test_no_solver_imports_another_solver():
    # One solver does not call another: shooting gets its warm starts from a direct
    # solver it is handed, and the two collocations share only planner.transcription
    # (and paper mode is shooting's own algorithm, on its run record).
    solvers = {"shooting", "collocation", "geodesic"}
    crossing = [(m, d) for m, pairs in _imports().items() if m in solvers
                for d in {d for d, _ in pairs} if d in solvers and d != m]
    assert crossing == []
