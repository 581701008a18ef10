"""The package's layers point down only and its modules import no cycle.

Layers, lowest first (a module may import its own package and anything listed before it):
geometry; then the config and data types; then the stage packages in the order the pipeline
runs them; then stages, CLI and flows. Imports inside functions count (a lazy import is still
a dependency); imports under ``if TYPE_CHECKING:`` do not (they never run).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "assemlm"

#: Every top-level module or package of ``assemlm``, lowest layer first.
LAYERS: tuple[tuple[str, ...], ...] = (
    ("__init__", "geometry"),
    (
        "fileio",
        "seeding",
        "emptiness",
        "registry",
        "workspace",
        "config",
        "steps",
        "tracking",
        "supervise",
        "log",
        "bullet",
        "postgres",
    ),
    ("assets",),
    ("bench",),
    ("model",),
    ("predict",),
    ("training",),
    ("eval",),
    ("release",),
    ("sim",),
    ("logs",),
    ("twin",),
    ("replay",),
    ("stages",),
    ("compare", "results", "serving", "cli", "flows"),
)


def _rank(top: str) -> float:
    """Layer index of a top-level name; names within one layer are ordered by their position
    (a fraction), so that sideways imports go one way only."""
    for k, layer in enumerate(LAYERS):
        if top in layer:
            return k + layer.index(top) / len(layer)
    raise KeyError(top)


def module_name(path: Path, src: Path) -> str:
    parts = list(path.relative_to(src).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _type_checking_only(node: ast.AST, parents: dict[ast.AST, ast.AST]) -> bool:
    while node in parents:
        node = parents[node]
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            return True
    return False


def imports_of(path: Path, name: str, is_package: bool) -> set[str]:
    """The ``assemlm`` modules (or names in them) that the file at ``path`` imports at run time."""
    tree = ast.parse(path.read_text(), filename=str(path))
    parents = {child: node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}
    package = name if is_package else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if not isinstance(node, ast.Import | ast.ImportFrom) or _type_checking_only(node, parents):
            continue
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif node.level:
            base = package.split(".")[: len(package.split(".")) - node.level + 1]
            module = ".".join(base + ([node.module] if node.module else []))
            targets = [f"{module}.{alias.name}" for alias in node.names]
        else:
            targets = [f"{node.module}.{alias.name}" for alias in node.names]
        found |= {t for t in targets if t == PACKAGE or t.startswith(PACKAGE + ".")}
    return found


def import_graph(src: Path, extra: dict[str, Path] | None = None) -> dict[str, set[str]]:
    """``module -> modules it imports`` over ``src/assemlm`` (and ``extra`` named files), each
    imported name resolved to the deepest module that exists."""
    files = {module_name(p, src): p for p in sorted((src / PACKAGE).rglob("*.py"))} | (extra or {})
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        resolved = set()
        for target in imports_of(path, name, path.name == "__init__.py"):
            while target not in files and "." in target:
                target = target.rpartition(".")[0]
            if target in files and target != name:
                resolved.add(target)
        graph[name] = resolved
    return graph


def top_level(module: str) -> str:
    parts = module.split(".")
    return parts[1] if parts[0] == PACKAGE and len(parts) > 1 else ("__init__" if module == PACKAGE else parts[0])


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    """``a -> b`` for every import of a higher layer's module (or of an unlisted one)."""
    problems = []
    for module, targets in sorted(graph.items()):
        for target in sorted(targets):
            a, b = top_level(module), top_level(target)
            try:
                upward = a != b and _rank(b) > _rank(a)
            except KeyError as missing:
                problems.append(f"{module} -> {target}: {missing} is in no layer of tests/test_layers.py")
                continue
            if upward:
                problems.append(f"{module} -> {target}: {b} is above {a}")
    return problems


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


@pytest.fixture(scope="module")
def project_graph() -> dict[str, set[str]]:
    flows = {f"flows.{p.stem}": p for p in sorted((ROOT / "flows").glob("*.py"))}
    return import_graph(ROOT / "src", flows)


def test_every_top_level_module_has_a_layer(project_graph):
    unplaced = sorted({top_level(m) for m in project_graph} - {n for layer in LAYERS for n in layer})
    assert not unplaced, f"place these in LAYERS: {unplaced}"


def test_imports_point_down(project_graph):
    assert upward_imports(project_graph) == []


def test_no_import_cycles(project_graph):
    assert cycles(project_graph) == []


def test_the_checks_find_an_upward_import_and_a_cycle(tmp_path: Path):
    pkg = tmp_path / PACKAGE
    for rel, text in {
        "__init__.py": "",
        "config.py": "from assemlm.eval.methods import METHODS\n",
        "eval/__init__.py": "",
        "eval/methods.py": "from assemlm import config\nMETHODS = {}\n",
        "eval/a.py": "def f():\n    from .b import g\n",
        "eval/b.py": "from assemlm.eval import a\n",
        "bench/__init__.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from assemlm.eval import a\n",
    }.items():
        (pkg / rel).parent.mkdir(parents=True, exist_ok=True)
        (pkg / rel).write_text(text)
    graph = import_graph(tmp_path)
    assert graph["assemlm.bench"] == set()  # TYPE_CHECKING only
    assert upward_imports(graph) == ["assemlm.config -> assemlm.eval.methods: eval is above config"]
    assert sorted(cycles(graph)) == [["assemlm.config", "assemlm.eval.methods"], ["assemlm.eval.a", "assemlm.eval.b"]]
