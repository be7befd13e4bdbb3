"""Layering rules that keep the house livable (docs/design.md, *Layers*: the list there is what these tests read)."""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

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
    that runs later is still a dependency), and the packages whose ``__init__`` such an import runs first (but the
    importer's own packages, which ran before it, and an ``__init__`` that imports nothing of the package: running
    it loads nothing)."""
    root = MODEL_DIR.parents[1]
    modules = {
        ".".join(p.relative_to(root).with_suffix("").parts).removesuffix(".__init__"): p
        for p in (root / "commnav_swarm").rglob("*.py")
    }
    direct: dict[str, set[str]] = {}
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
                for alias in node.names:  # `from pkg import module` imports the module; `from module import x` it
                    found.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base)
        direct[name] = {m for m in found if m in modules and m != name}
    graph: dict[str, set[str]] = {}
    for name, found in direct.items():
        runs_first = {p for m in found for p in _packages(m) if direct.get(p)} - _packages(name)  # a, a.b of a.b.c
        graph[name] = (found | runs_first) - {name}
    return graph


def _packages(module: str) -> set[str]:
    """The packages Python initialises before ``module`` (``a``, ``a.b`` for ``a.b.c``)."""
    parts = module.split(".")
    return {".".join(parts[:i]) for i in range(1, len(parts))}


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


def layers(design: Path | None = None) -> list[tuple[str, tuple[str, ...]]]:
    """The layers of docs/design.md's *Layers* list, lowest first: (its first words, the package modules it names).
    An item is ``N. `name`, `name` — what it is``; a name is a module or a package of ``commnav_swarm``, or
    ``commnav_swarm`` itself (the package root)."""
    root = MODEL_DIR.parents[1]
    text = (design or root / "docs" / "design.md").read_text()
    section = text.split("\n## Layers\n", 1)[1].split("\n## ", 1)[0]
    out = []
    for item in re.findall(r"^\d+\. (.+?) — ", section, flags=re.MULTILINE):
        names = re.findall(r"`([^`]+)`", item)
        out.append((item, tuple(n if n == "commnav_swarm" else f"commnav_swarm.{n}" for n in names)))
    return out


LAYERS = layers()


def layer_of(module: str) -> int | None:
    """The index in :data:`LAYERS` of the layer that names ``module`` or, failing that, its nearest package."""
    best: tuple[int, int] | None = None  # (length of the name that matched, layer)
    for index, (_, names) in enumerate(LAYERS):
        for name in names:
            within = module == name or (name != "commnav_swarm" and module.startswith(name + "."))  # the root: itself
            if within and (best is None or len(name) > best[0]):
                best = (len(name), index)
    return None if best is None else best[1]


def test_design_lists_layers_that_cover_every_module() -> None:
    """Every module of the package is in one layer of docs/design.md, and every name listed there exists."""
    graph = package_imports()
    assert len(LAYERS) >= 10, LAYERS
    assert sorted(m for m in graph if layer_of(m) is None) == []
    listed = [name for _, names in LAYERS for name in names]
    assert sorted(n for n in listed if not any(m == n or m.startswith(n + ".") for m in graph)) == []
    assert len(listed) == len(set(listed)), "a name is listed in two layers"


def test_no_import_cycle_in_the_package() -> None:
    """No two modules of the package import each other, directly or through others — function-level and
    ``TYPE_CHECKING`` imports included (docs/design.md, *Layers*)."""
    assert cycles_within(package_imports(), ("commnav_swarm",)) == []


@pytest.mark.parametrize("index", range(len(LAYERS)), ids=[item.split(" ")[0].strip("`,") for item, _ in LAYERS])
def test_a_layer_imports_nothing_above_it(index: int) -> None:
    """docs/design.md, *Layers*: a module of this layer imports only from its own layer and the layers below it
    (function-level and ``TYPE_CHECKING`` imports included)."""
    graph = package_imports()
    upward = sorted(
        f"{m} imports {dep} ({'no layer' if layer_of(dep) is None else LAYERS[layer_of(dep)][0]})"
        for m in graph
        if layer_of(m) == index
        for dep in graph[m]
        if layer_of(dep) is None or layer_of(dep) > index
    )
    assert upward == []


def test_the_package_never_imports_the_command_line() -> None:
    """The CLI (installed as commnav_cli) sits above the whole package: no module of it imports the CLI."""
    root = MODEL_DIR.parents[1]
    found = []
    for path in (root / "commnav_swarm").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
            if isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            found += [f"{path.relative_to(root)} imports {n}" for n in names if n.split(".")[0] == "commnav_cli"]
    assert found == []
