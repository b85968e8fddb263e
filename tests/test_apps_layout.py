"""The applications' layout: modules under 400 lines, functions under 60, and no import circle.

A module inside an application package (``compare``, ``tune``, ``plotting``, ``cli``, ``grade``)
imports its siblings by their own names, never the package itself: the package's ``__init__``
imports the modules, so importing it back from one of them is a circle.
"""

from __future__ import annotations

import ast
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent / "tabular_sb3"
PACKAGES = ("compare", "tune", "plotting", "cli", "grade")
FILES = sorted([path for package in PACKAGES for path in (ROOT / package).glob("*.py")] + [ROOT / "zoo.py"])
MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 60


def name_of(path: pathlib.Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported(path: pathlib.Path) -> set[str]:
    """Every package module the file imports, at the top, in functions or under TYPE_CHECKING."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            # `from P import x` runs P's __init__, and x may be a module of P.
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return {name for name in names if name.startswith("tabular_sb3")}


@pytest.mark.parametrize("path", FILES, ids=lambda path: name_of(path))
def test_app_modules_and_functions_are_small(path):
    text = path.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= MAX_MODULE_LINES
    long = [
        f"{node.name} ({node.end_lineno - node.lineno + 1} lines)"
        for node in ast.walk(ast.parse(text))
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))
        and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES
    ]
    assert not long


@pytest.mark.parametrize("package", PACKAGES)
def test_no_module_of_an_app_package_imports_the_package_back(package):
    name = f"tabular_sb3.{package}"
    modules = {name_of(path): path for path in (ROOT / package).glob("*.py")}
    back = {module: name for module, path in modules.items() if module != name and name in imported(path)}
    assert not back
    # Nor a circle among the modules themselves.
    edges = {module: imported(path) & set(modules) - {name} for module, path in modules.items()}
    state: dict[str, str] = {}

    def visit(module: str, trail: tuple[str, ...]) -> None:
        assert state.get(module) != "open", " -> ".join((*trail, module))
        if state.get(module) == "done":
            return
        state[module] = "open"
        for target in sorted(edges[module]):
            visit(target, (*trail, module))
        state[module] = "done"

    for module in sorted(modules):
        visit(module, ())
