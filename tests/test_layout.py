"""The package's layout: building blocks in common/ import only common/, old import paths still work,
and the package's env ids are registered in one place."""

from __future__ import annotations

import ast
import importlib
import pathlib

import gymnasium as gym
import pytest

import tabular_sb3
from tabular_sb3.envs import registration

PACKAGE = pathlib.Path(tabular_sb3.__file__).parent
COMMON_MODULES = sorted(path.stem for path in (PACKAGE / "common").glob("*.py"))
# kernels.py is moving into common/ in its own change; until then the grid imports it from the top.
NOT_YET_IN_COMMON: set[str] = set()
# Leaves of the package that import nothing of it: the version string.
LEAVES = {"tabular_sb3.version"}

# Old import path -> the module that holds the code now.
MOVED = {
    "tabular_sb3.wrappers": ("tabular_sb3.common.wrappers", "tabular_sb3.common.discretizer"),
    "tabular_sb3.schedules": ("tabular_sb3.common.schedules",),
    "tabular_sb3.tile_coding": ("tabular_sb3.common.tile_coding",),
    "tabular_sb3.presets": ("tabular_sb3.common.presets",),
    "tabular_sb3.callbacks": ("tabular_sb3.common.callbacks", "tabular_sb3.common.eval_callback"),
    "tabular_sb3.vector.discretize": ("tabular_sb3.common.vector_wrappers",),
    "tabular_sb3.vector.mountain_car": ("tabular_sb3.envs.mountain_car",),
}


def _imported_modules(path: pathlib.Path, root: pathlib.Path = PACKAGE.parent) -> set[str]:
    """Every module a file imports, at any depth (function-level and TYPE_CHECKING imports too).

    :param path: the source file
    :param root: the folder holding the ``tabular_sb3`` package, to resolve relative imports
    """
    package = ".".join(path.relative_to(root).with_suffix("").parts[:-1])
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{parent}.{base}" if base else parent
            found.add(base)
            # ``from tabular_sb3 import kernels`` imports the module tabular_sb3.kernels.
            found.update(f"{base}.{alias.name}" for alias in node.names if base == "tabular_sb3")
    return found


@pytest.mark.parametrize("name", COMMON_MODULES)
def test_common_imports_only_common(name):
    imported = _imported_modules(PACKAGE / "common" / f"{name}.py")
    ours = {module for module in imported if module.split(".")[0] == "tabular_sb3"}
    outside = {
        module
        for module in ours - NOT_YET_IN_COMMON - LEAVES
        if module != "tabular_sb3" and not module.startswith("tabular_sb3.common")
    }
    assert not outside, f"common/{name}.py imports {sorted(outside)}"


def test_the_import_scan_sees_nested_and_relative_imports(tmp_path):
    source = tmp_path / "tabular_sb3" / "common" / "probe.py"
    source.parent.mkdir(parents=True)
    source.write_text(
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from tabular_sb3.tabular_q import TabularQ\n"
        "def f():\n    from ..compare import runner\n    import tabular_sb3.cli\n"
        "from tabular_sb3 import kernels\n",
        encoding="utf-8",
    )
    imported = _imported_modules(source, root=tmp_path)
    assert {
        "tabular_sb3.tabular_q",
        "tabular_sb3.compare",
        "tabular_sb3.cli",
        "tabular_sb3.kernels",
    } <= imported


@pytest.mark.parametrize("name", COMMON_MODULES)
def test_common_modules_stay_small(name):
    path = PACKAGE / "common" / f"{name}.py"
    source = path.read_text(encoding="utf-8")
    assert source.count("\n") <= 400, f"common/{name}.py has {source.count(chr(10))} lines"
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            length = node.end_lineno - node.lineno + 1  # type: ignore[operator]
            assert length <= 60, f"{name}.{node.name} has {length} lines"


@pytest.mark.parametrize("old", sorted(MOVED))
def test_old_import_paths_give_the_same_objects(old):
    module = importlib.import_module(old)
    homes = [importlib.import_module(new) for new in MOVED[old]]
    assert module.__all__
    for name in module.__all__:
        value = getattr(module, name)
        assert any(getattr(home, name, None) is value for home in homes), f"{old}.{name}"


@pytest.mark.parametrize(
    ("old", "new", "name"),
    [
        ("tabular_sb3.wrappers", "tabular_sb3.common.wrappers", "DiscretizeObservation"),
        ("tabular_sb3.wrappers", "tabular_sb3.common.discretizer", "Discretizer"),
        ("tabular_sb3.wrappers", "tabular_sb3.common.wrappers", "find_discretizer"),
        ("tabular_sb3", "tabular_sb3.common.wrappers", "EarlyTerminationPenalty"),
        ("tabular_sb3.schedules", "tabular_sb3.common.schedules", "step_size_parts"),
        ("tabular_sb3.tile_coding", "tabular_sb3.common.tile_coding", "find_tile_coder"),
        ("tabular_sb3.presets", "tabular_sb3.common.presets", "PRESETS"),
        ("tabular_sb3.callbacks", "tabular_sb3.common.eval_callback", "PeriodicEvalCallback"),
        ("tabular_sb3.callbacks", "tabular_sb3.common.callbacks", "EpsilonScheduleCallback"),
        ("tabular_sb3.vector", "tabular_sb3.common.vector_wrappers", "DiscretizeVectorObservation"),
        ("tabular_sb3.vector", "tabular_sb3.envs", "MountainCarVectorEnv"),
        ("tabular_sb3.vector.make", "tabular_sb3.envs", "MOUNTAIN_CAR_ID"),
        ("tabular_sb3.vector.make", "tabular_sb3.envs", "VECTOR_IDS"),
    ],
)
def test_a_name_users_import_is_the_moved_object(old, new, name):
    assert getattr(importlib.import_module(old), name) is getattr(importlib.import_module(new), name)


@pytest.mark.parametrize("old", sorted(MOVED))
def test_old_paths_are_short_re_exports(old):
    path = PACKAGE.parent.joinpath(*old.split(".")).with_suffix(".py")
    tree = ast.parse(path.read_text(encoding="utf-8"))
    own = [node for node in tree.body if isinstance(node, (ast.FunctionDef, ast.ClassDef))]
    assert not own, f"{old} defines {[node.name for node in own]}"
    assert "tabular_sb3.common" in (ast.get_docstring(tree) or "") or "tabular_sb3.envs" in (
        ast.get_docstring(tree) or ""
    )


def _register_calls(path: pathlib.Path) -> int:
    calls = 0
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Call):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            owner = getattr(func.value, "id", "") if isinstance(func, ast.Attribute) else ""
            calls += name == "register" and owner in ("gym", "gymnasium", "registration", "")
    return calls


def test_env_ids_are_registered_in_one_place():
    calling = sorted(
        str(path.relative_to(PACKAGE))
        for path in PACKAGE.rglob("*.py")
        if path.name != "zoo.py" and _register_calls(path)  # zoo.register() is rl-zoo3's, called on demand
    )
    assert calling == ["envs/registration.py"]


@pytest.mark.parametrize("spec", registration.ENV_SPECS, ids=[spec["id"] for spec in registration.ENV_SPECS])
def test_import_registers_the_packages_env_ids(spec):
    registered = gym.spec(spec["id"])
    for key, value in spec.items():
        assert getattr(registered, key) == value, key
    if spec.get("vector_entry_point"):
        envs = gym.make_vec(spec["id"], num_envs=2, vectorization_mode="vector_entry_point")
        assert envs.num_envs == 2
        envs.close()


def test_registering_again_changes_nothing():
    before = {spec["id"]: gym.registry[spec["id"]] for spec in registration.ENV_SPECS}
    registration.register_envs()
    assert all(gym.registry[env_id] is spec for env_id, spec in before.items())
