"""Layering rules that keep the house livable (docs/design.md)."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import commnav_swarm.model

MODEL_DIR = Path(commnav_swarm.model.__file__).parent
FORBIDDEN = {"zenoh", "mcap", "typer", "msgspec", "rich", "commnav_cli"}


def test_model_imports_nothing_but_numpy_scipy_and_itself() -> None:
    for path in MODEL_DIR.glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for name in names:
                top = name.split(".")[0]
                assert top not in FORBIDDEN, f"{path.name} imports {name}"
                if top == "commnav_swarm":
                    assert name.startswith("commnav_swarm.model"), f"{path.name} imports {name} outside model/"


def test_importing_the_models_loads_no_io_library() -> None:
    code = (
        "import sys, pkgutil, importlib, json, commnav_swarm.model as m\n"
        "[importlib.import_module('commnav_swarm.model.' + i.name) for i in pkgutil.iter_modules(m.__path__)]\n"
        f"print(json.dumps(sorted(k for k in sys.modules if k.split('.')[0] in {sorted(FORBIDDEN)!r})))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60)
    assert json.loads(out.stdout) == []


def test_every_package_is_installed() -> None:
    """pyproject lists packages explicitly (the CLI installs from ./cli as commnav_cli): none may be forgotten."""
    import tomllib

    root = MODEL_DIR.parents[1]
    listed = set(tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(root).parts) for p in (root / "commnav_swarm").rglob("__init__.py")}
    assert found <= listed, sorted(found - listed)


def package_imports() -> dict[str, set[str]]:
    """Module → the package modules it imports, function-level and ``TYPE_CHECKING`` imports included (an import
    that runs later is still a dependency)."""
    root = MODEL_DIR.parents[1]
    modules = {
        ".".join(p.relative_to(root).with_suffix("").parts).removesuffix(".__init__"): p
        for p in (root / "commnav_swarm").rglob("*.py")
    }
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        found: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(
                        package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else [])
                    )
                found.add(base)
                found.update(f"{base}.{a.name}" for a in node.names)  # `from pkg import module`
        graph[name] = {m for m in found if m in modules and m != name}
    return graph


def cycles_within(graph: dict[str, set[str]], prefixes: tuple[str, ...]) -> list[list[str]]:
    """The import cycles among the modules whose names start with one of ``prefixes`` (strongly connected
    components of more than one module, by Tarjan's algorithm)."""
    nodes = [n for n in graph if n.startswith(prefixes)]
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in nodes:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in nodes:
        if v not in index:
            visit(v)
    return out


def test_the_analysis_sits_below_the_api_without_cycles() -> None:
    """docs/design.md, *Layers*: the API calls the analysis and the run core, never the reverse; the analysis and
    the API import each other in no cycle, function-level imports included."""
    graph = package_imports()
    upward = {m for m in graph if m.startswith("commnav_swarm.analysis") and "commnav_swarm.api" in graph[m]}
    assert upward == set(), f"the analysis imports the API: {sorted(upward)}"
    assert cycles_within(graph, ("commnav_swarm.analysis", "commnav_swarm.api", "commnav_swarm.run")) == []
    assert graph["commnav_swarm.analysis.stats"] == set()  # the statistics need nothing of the package
