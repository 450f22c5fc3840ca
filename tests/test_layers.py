"""The package's layers: no import circle, and each layer imports only the layers below it.

The graph is read from the source (every ``import`` statement of every module of ``hyperrl/``, the ones inside
functions included, those under ``if TYPE_CHECKING:`` left out), so it holds the lazy imports that a run may or
may not reach. An edge goes to the module
that an ``import`` names; ``from hyperrl.x import y`` goes to ``hyperrl.x.y`` when that is a module.
"""

from __future__ import annotations

import ast
import re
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
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):  # imports only a type checker runs are not edges: they never execute
        if isinstance(node, ast.If) and ast.unparse(node.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING"):
            node.body = []
    for node in ast.walk(tree):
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
    assert "hyperrl.agents.base" in GRAPH["hyperrl.agents.policy"]
    assert "hyperrl.agents.policy" in GRAPH["hyperrl"]  # hyperrl.__getattr__ loads it on first use
    assert {"hyperrl.envs.gyre", "hyperrl.envs.ks", "hyperrl.envs.factory"} <= GRAPH["hyperrl.envs"]
    assert {"hyperrl.training.protocol", "hyperrl.training.persistence"} <= GRAPH["hyperrl.training.train"]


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


# THE layer table: each folder of hyperrl/, what it is for, and the folders (of this package) it may import,
# through others too. docs/architecture.md draws it (test_the_architecture_page_draws_this_table). The package's
# own __init__ and the two entry-point modules (hyperrl/train.py, hyperrl/evaluate.py) stand outside the layers:
# they import, no layer imports them.
LAYERS = {
    "common": ("the one error of bad input, safe files, argument checks, the machine record, run-folder names", ()),
    "dynamics": ("pure torch physics: the KS solver, the double gyre, its FTLE field", ("common",)),
    "envs": ("batched TorchRL envs of the systems, gymnasium envs with parameters, rollouts", ("common", "dynamics")),
    "nets": ("hypernetworks and MLPs as TensorDictModules", ("common",)),
    "agents": ("agent configs, TD3, SAC and SHAC, the policy file", ("common", "dynamics", "envs", "nets")),
    "estimation": ("what the policy sees of mu: noise, system identification, learned estimators",
                   ("common", "dynamics", "envs", "nets", "agents")),
    "evaluation": ("evaluating policies: training-time evaluations, maps over mu, figures",
                   ("common", "dynamics", "envs", "nets", "agents", "estimation")),
    "control": ("optimal control through the systems' transitions: open loop, MPC, the gap of policies to it",
                ("common", "dynamics", "envs", "nets", "agents")),
    "training": ("training runs: checks, resume, the replay, physics and imitation loops, checkpoints, Hydra",
                 ("common", "dynamics", "envs", "nets", "agents", "estimation", "evaluation", "control")),
    "report": ("tables and figures from run folders (it reads files, nothing else of the package)", ("common",)),
}  # fmt: skip
ENTRY_POINTS = {"hyperrl", "hyperrl.train", "hyperrl.evaluate"}


def layer_of(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in LAYERS else None


def test_every_module_is_in_a_layer_or_an_entry_point():
    outside = sorted(name for name in GRAPH if layer_of(name) is None and name not in ENTRY_POINTS)
    assert not outside, f"modules in no layer of tests/test_layers.py: {outside}"


@pytest.mark.parametrize("layer", sorted(LAYERS))
def test_each_layer_imports_only_the_layers_below_it(layer):
    members = [name for name in GRAPH if layer_of(name) == layer]
    assert members, f"no module hyperrl.{layer}"
    allowed = {layer, *LAYERS[layer][1]}
    for name in members:
        beyond = sorted(m for m in reachable(name) if layer_of(m) not in allowed)
        assert not beyond, f"{name} imports {beyond} (directly or through others); {layer} may import {sorted(allowed)}"


def test_no_layer_imports_an_entry_point():
    importers = sorted(name for name, imported in GRAPH.items() if imported & ENTRY_POINTS)
    assert not importers, f"{importers} import {sorted(ENTRY_POINTS)}"


def test_the_package_keeps_few_top_level_modules_and_short_modules():
    top = sorted(p.name for p in PACKAGE.glob("*.py") if p.name != "__init__.py")
    assert len(top) <= 4, f"hyperrl/ holds {len(top)} top-level modules besides __init__.py: {top}"
    long = {
        str(p.relative_to(PACKAGE)): n for p in PACKAGE.rglob("*.py") if (n := len(p.read_text().splitlines())) > 400
    }
    assert not long, f"modules over 400 lines: {long}"


def architecture_rows() -> list[str]:
    """The architecture page's layer table, as this file's table says it."""
    rows = []
    for layer, (purpose, below) in LAYERS.items():
        may = ", ".join(f"`{b}`" for b in below) or "nothing of the package"
        rows.append(f"| `hyperrl/{layer}/` | {purpose} | {may} |")
    return rows


def architecture_edges() -> set[tuple[str, str]]:
    """The diagram's arrows: each layer to the layers it may import directly, less those reached through another."""
    edges = set()
    for layer, (_, below) in LAYERS.items():
        through = {b2 for b in below for b2 in LAYERS[b][1]}
        edges |= {(layer, b) for b in below if b not in through}
    return edges


def test_the_architecture_page_draws_this_table():
    page = (PACKAGE.parent / "docs" / "architecture.md").read_text()
    missing = [row for row in architecture_rows() if row not in page]
    assert not missing, "docs/architecture.md lacks these rows of the layer table:\n" + "\n".join(missing)
    drawn = set(re.findall(r"^\s*(\w+) --> (\w+)$", page, flags=re.M))
    assert drawn == architecture_edges(), (
        f"the diagram differs: missing {architecture_edges() - drawn}, extra {drawn - architecture_edges()}"
    )
