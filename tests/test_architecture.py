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
