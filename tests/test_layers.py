"""The house (docs/layers.md): no import goes up a layer, and the project's modules import each
other in no cycle.

Every .py file of the project is parsed with ``ast``; every import counts, at module level and
inside functions alike (a late import still runs the module it names, and a cycle hidden in a
function is a cycle that bites the first caller), relative imports resolved against the
importing package. ``python -m X`` commands written as constant strings (``"-m", "analysis"``)
and ``importlib.import_module("X")`` count as imports of X too: they are how rig/ runs the
services and the analysis.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Who may import whom (docs/layers.md): each top-level package and the packages it may use.
#: common is the ground floor; analysis stands beside the services, on common alone.
MAY_IMPORT = {
    "common": {"common"},
    "analysis": {"common", "analysis"},
    "services": {"common", "services"},
    "rig": {"common", "services", "rig", "analysis"},
    "bench": {"common", "services", "rig", "analysis", "bench", "tests"},
    "tests": {"common", "services", "rig", "analysis", "bench", "tests"},
}


def project_modules(root: Path) -> dict[str, Path]:
    """Every module of the project by its dotted name (a package by its own name)."""
    mods = {}
    for top in MAY_IMPORT:
        for path in (root / top).rglob("*.py"):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            mods[".".join(parts)] = path
    return mods


def _named(tree: ast.AST, package: str) -> list[tuple[str, int]]:
    """(dotted name, line) of everything ``tree`` imports or runs as a module."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: up level-1 packages from the importing one
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            # ``from X import Y``: Y may be a submodule (X.Y) or a name of X; resolved below.
            found += [(f"{base}.{a.name}", node.lineno) for a in node.names]
        elif isinstance(node, (ast.List, ast.Tuple)):  # [sys.executable, "-m", "pkg.mod", ...]
            for flag, arg in zip(node.elts, node.elts[1:]):
                if isinstance(flag, ast.Constant) and flag.value == "-m":
                    if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                        found.append((arg.value, node.lineno))
                    elif isinstance(arg, ast.JoinedStr) and arg.values and isinstance(arg.values[0], ast.Constant):
                        found.append((arg.values[0].value.rstrip("."), node.lineno))  # f"services.{name}"
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, (ast.Attribute, ast.Name))
            and getattr(node.func, "attr", getattr(node.func, "id", None)) == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
        ):
            found.append((node.args[0].value, node.lineno))
    return found


def import_graph(root: Path) -> dict[str, dict[str, int]]:
    """module -> {project module it imports: first line}, over every import in the file."""
    mods = project_modules(root)
    graph: dict[str, dict[str, int]] = {}
    for mod, path in mods.items():
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        edges = graph.setdefault(mod, {})
        for name, line in _named(ast.parse(path.read_text(), str(path)), package):
            if name.split(".")[0] not in MAY_IMPORT:
                continue  # the standard library or a dependency
            while name and name not in mods:  # X.Y of a name Y in X: the import is of X
                name = name.rpartition(".")[0]
            if name and name != mod:
                edges.setdefault(name, line)
    return graph


def upward(graph: dict[str, dict[str, int]]) -> list[str]:
    return [
        f"{mod} imports {dep} (line {line})"
        for mod, deps in sorted(graph.items())
        for dep, line in sorted(deps.items())
        if dep.split(".")[0] not in MAY_IMPORT[mod.split(".")[0]]
    ]


def cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, {}):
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
def graph() -> dict[str, dict[str, int]]:
    return import_graph(ROOT)


def test_no_import_goes_up_a_layer(graph):
    assert upward(graph) == []


def test_no_import_cycle(graph):
    assert cycles(graph) == []


def test_the_checks_see_what_they_check(tmp_path):
    """A house with an upward import inside a function, a relative import and a cycle through a
    ``-m`` command: both checks find them (so an empty answer above means something)."""
    for rel, text in {
        "common/__init__.py": "",
        "common/a.py": "def f():\n    from services.x import node\n",
        "services/__init__.py": "",
        "services/x/__init__.py": "",
        "services/x/node.py": "from . import helper\n",
        "services/x/helper.py": "import sys\ncmd = [sys.executable, '-m', 'services.x.node']\n",
    }.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    small = import_graph(tmp_path)
    assert upward(small) == ["common.a imports services.x.node (line 2)"]
    assert cycles(small) == [["services.x.helper", "services.x.node"]]
