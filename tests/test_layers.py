"""The package's layers: no import circle, and each layer imports only the layers below it.

The graph is read from the source (every ``import`` statement of every module of ``hyperrl/``, the ones inside
functions included), so it holds the lazy imports that a run may or may not reach. An edge goes to the module
that an ``import`` names; ``from hyperrl.x import y`` goes to ``hyperrl.x.y`` when that is a module.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "hyperrl"


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(path): path for path in sorted(PACKAGE.rglob("*.py"))}


def imported_modules(name: str, path: Path) -> set[str]:
    """The modules of the package that the module ``name`` (file ``path``) imports anywhere in its code."""
    is_package = path.name == "__init__.py"
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the module's package, one level up per extra dot
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                source = ".".join([*base, node.module] if node.module else base)
            else:
                source = node.module or ""
            found.add(source)
            found.update(f"{source}.{alias.name}" for alias in node.names if f"{source}.{alias.name}" in MODULES)
    return {module for module in found if module in MODULES and module != name}


GRAPH = {name: imported_modules(name, path) for name, path in MODULES.items()}


def reachable(name: str) -> set[str]:
    """Every module that importing ``name`` may import, through others too."""
    seen, todo = set(), [name]
    while todo:
        for nxt in GRAPH[todo.pop()] - seen:
            seen.add(nxt)
            todo.append(nxt)
    return seen


def in_layer(module: str, layer: str) -> bool:
    return module == layer or module.startswith(layer + ".")


def test_the_graph_sees_the_imports_it_must_see():
    # a top-level import, a lazy one inside a function, a package's re-export of its submodules
    assert "hyperrl.agents" in GRAPH["hyperrl.policy"]
    assert "hyperrl.policy" in GRAPH["hyperrl"]  # hyperrl.__getattr__ loads it on first use
    assert {"hyperrl.envs.gyre", "hyperrl.envs.ks", "hyperrl.envs.factory"} <= GRAPH["hyperrl.envs"]
    assert {"hyperrl.protocol", "hyperrl.persistence", "hyperrl.collection"} <= GRAPH["hyperrl.trainer"]


def find_cycle() -> list[str] | None:
    """One import circle of the package as ``[a, b, ..., a]``, or ``None``."""
    state: dict[str, str] = {}  # "open" while on the current path, "done" once fully explored

    def visit(name: str, path: list[str]) -> list[str] | None:
        state[name] = "open"
        for nxt in sorted(GRAPH[name]):
            if state.get(nxt) == "open":
                return [*path[path.index(nxt) :], nxt]
            if nxt not in state and (cycle := visit(nxt, [*path, nxt])):
                return cycle
        state[name] = "done"
        return None

    for name in sorted(GRAPH):
        if name not in state and (cycle := visit(name, [name])):
            return cycle
    return None


def test_no_import_circle():
    cycle = find_cycle()
    assert cycle is None, "import circle: " + " -> ".join(cycle)


def test_the_circle_finder_finds_a_circle(monkeypatch):
    monkeypatch.setitem(GRAPH, "hyperrl.dynamics.gyre", GRAPH["hyperrl.dynamics.gyre"] | {"hyperrl.dynamics"})
    assert find_cycle() == ["hyperrl.dynamics", "hyperrl.dynamics.gyre", "hyperrl.dynamics"]


# Each layer and the layers (of this package) it may reach, through others too. The package's own
# ``__init__`` (gymnasium registration, the lazy ``load_policy``) is outside the layers: it imports, no layer
# imports it.
ALLOWED = {
    "hyperrl.dynamics": {"hyperrl.dynamics"},
    "hyperrl.envs": {"hyperrl.dynamics", "hyperrl.envs"},
    "hyperrl.nets": {"hyperrl.dynamics", "hyperrl.nets"},
    "hyperrl.agents": {"hyperrl.dynamics", "hyperrl.envs", "hyperrl.nets", "hyperrl.agents"},
    "hyperrl.protocol": set(),  # the run's contract: the trainer's layer and the schemas both build on it
    "hyperrl.cli": set(),  # one-line errors: every CLI (the report included) may use it
    # It reads run folders, nothing else of the package; the protocol names a run's agent (agent_label).
    "hyperrl.report": {"hyperrl.report", "hyperrl.cli", "hyperrl.protocol"},
}


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_each_layer_imports_only_the_layers_below_it(layer):
    members = [name for name in GRAPH if in_layer(name, layer)]
    assert members, f"no module {layer}"
    for name in members:
        beyond = sorted(m for m in reachable(name) if not any(in_layer(m, ok) for ok in ALLOWED[layer]))
        allowed = sorted(ALLOWED[layer])
        assert not beyond, f"{name} imports {beyond} (directly or through others); {layer} may import only {allowed}"


@pytest.mark.parametrize("top", ["hyperrl.trainer", "hyperrl.config_schema"])
def test_nothing_of_the_package_imports_the_entry_points_layer(top):
    # The trainer is imported by train.py and tests, the schemas by whatever composes conf/config.yaml:
    # nothing in the library depends back on either.
    importers = sorted(name for name, imported in GRAPH.items() if top in imported)
    assert not importers, f"{importers} import {top}"


def test_no_layer_imports_the_package_init():
    importers = sorted(name for name, imported in GRAPH.items() if "hyperrl" in imported)
    assert not importers, f"{importers} import hyperrl/__init__.py"
