"""The package's layout: building blocks in common/ import only common/, each name has one import
path, and the package's env ids are registered in one place."""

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
# Leaves of the package that import nothing of it: the version string.
LEAVES = {"tabular_sb3.version"}
# The compatibility modules removed in 0.2.0 (CHANGELOG.md's Breaking changes gives each new path).
REMOVED_MODULES = [
    "tabular_sb3.callbacks",
    "tabular_sb3.kernels",
    "tabular_sb3.presets",
    "tabular_sb3.schedules",
    "tabular_sb3.serialization",
    "tabular_sb3.common.table_file",
    "tabular_sb3.tabular_q.batched",
    "tabular_sb3.tabular_q.online",
    "tabular_sb3.tabular_q.persistence",
    "tabular_sb3.tabular_q.updates",
    "tabular_sb3.tile_coding",
    "tabular_sb3.vector.adapter",
    "tabular_sb3.vector.discretize",
    "tabular_sb3.vector.learn",
    "tabular_sb3.vector.mountain_car",
    "tabular_sb3.wrappers",
]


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
            # ``from tabular_sb3 import envs`` imports the module tabular_sb3.envs.
            found.update(f"{base}.{alias.name}" for alias in node.names if base == "tabular_sb3")
    return found


@pytest.mark.parametrize("name", COMMON_MODULES)
def test_common_imports_only_common(name):
    imported = _imported_modules(PACKAGE / "common" / f"{name}.py")
    ours = {module for module in imported if module.split(".")[0] == "tabular_sb3"}
    outside = {
        module
        for module in ours - LEAVES
        if module != "tabular_sb3" and not module.startswith("tabular_sb3.common")
    }
    assert not outside, f"common/{name}.py imports {sorted(outside)}"


ALGORITHMS = ("tabular_q", "sarsa", "expected_sarsa", "double_q", "n_step_sarsa", "dyna_q")
# An algorithm that is another plus something builds on it, as SB3's DDPG on TD3 (CONTRIBUTING's
# layer table): Dyna-Q is Q-learning plus planning. Only these pairs; the base stays below both.
BUILDS_ON = {"dyna_q": "tabular_q"}
APPLICATIONS = ("bench", "cli", "compare", "grade", "plotting", "tune", "vector", "zoo")
BASE_MODULES = sorted(path.stem for path in (PACKAGE / "common" / "tabular").glob("*.py"))


@pytest.mark.parametrize("name", COMMON_MODULES)
def test_a_building_block_does_not_import_the_tabular_base(name):
    imported = _imported_modules(PACKAGE / "common" / f"{name}.py")
    assert not {module for module in imported if module.startswith("tabular_sb3.common.tabular")}


@pytest.mark.parametrize("name", BASE_MODULES)
def test_the_tabular_base_imports_no_algorithm_and_no_application(name):
    imported = _imported_modules(PACKAGE / "common" / "tabular" / f"{name}.py")
    above = {f"tabular_sb3.{package}" for package in (*ALGORITHMS, *APPLICATIONS)}
    found = {module for module in imported if any(module.split(".")[:2] == m.split(".") for m in above)}
    assert not found, f"common/tabular/{name}.py imports {sorted(found)}"


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_an_algorithm_is_one_module_that_imports_no_other_algorithm(algorithm):
    modules = sorted(path.name for path in (PACKAGE / algorithm).glob("*.py"))
    assert modules == ["__init__.py", f"{algorithm}.py"]
    imported = _imported_modules(PACKAGE / algorithm / f"{algorithm}.py")
    allowed = {algorithm, BUILDS_ON.get(algorithm)}
    others = {f"tabular_sb3.{other}" for other in (*ALGORITHMS, *APPLICATIONS) if other not in allowed}
    found = {module for module in imported if ".".join(module.split(".")[:2]) in others}
    assert not found, f"{algorithm}/{algorithm}.py imports {sorted(found)}"


def test_an_algorithm_builds_only_on_one_that_builds_on_none():
    # No chains: the algorithm built on imports no algorithm itself.
    assert set(BUILDS_ON) <= set(ALGORITHMS)
    assert not set(BUILDS_ON.values()) & set(BUILDS_ON)
    for algorithm, base in BUILDS_ON.items():
        imported = _imported_modules(PACKAGE / algorithm / f"{algorithm}.py")
        assert f"tabular_sb3.{base}.{base}" in imported, f"{algorithm} no longer builds on {base}"


@pytest.mark.parametrize("name", BASE_MODULES)
def test_base_modules_stay_small(name):
    source = (PACKAGE / "common" / "tabular" / f"{name}.py").read_text(encoding="utf-8")
    # The base class is one design in one module, BaseAlgorithm's surface (construction, predict
    # with masks, learn, envs, save and load): its limit leaves room for their docstrings.
    limit = 460 if name == "base" else 400
    assert source.count("\n") <= limit, f"common/tabular/{name}.py has {source.count(chr(10))} lines"
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            assert node.end_lineno - node.lineno + 1 <= 60, f"{name}.{node.name}"  # type: ignore[operator]


def test_the_import_scan_sees_nested_and_relative_imports(tmp_path):
    source = tmp_path / "tabular_sb3" / "common" / "probe.py"
    source.parent.mkdir(parents=True)
    source.write_text(
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from tabular_sb3.tabular_q import TabularQ\n"
        "def f():\n    from ..compare import runner\n    import tabular_sb3.cli\n"
        "from tabular_sb3 import envs\n",
        encoding="utf-8",
    )
    imported = _imported_modules(source, root=tmp_path)
    assert {
        "tabular_sb3.tabular_q",
        "tabular_sb3.compare",
        "tabular_sb3.cli",
        "tabular_sb3.envs",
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


def _module_name(path: pathlib.Path) -> str:
    return ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts)


def _re_exported(path: pathlib.Path) -> list[str]:
    """The names a module imports and hands on: listed in its ``__all__``, or imported as
    ``from module import name as name`` (the explicit re-export idiom), at the top or under an ``if``.
    """
    tree = ast.parse(path.read_text(encoding="utf-8"))
    statements = [
        *tree.body,
        *(inner for node in tree.body if isinstance(node, ast.If) for inner in node.body),
    ]
    imports = [
        alias for node in statements if isinstance(node, (ast.Import, ast.ImportFrom)) for alias in node.names
    ]
    imported = {alias.asname or alias.name.split(".")[0] for alias in imports}
    aliased = [alias.name for alias in imports if alias.asname == alias.name]
    listed: list[str] = []
    for node in statements:
        targets = node.targets if isinstance(node, ast.Assign) else [getattr(node, "target", None)]
        if isinstance(node, (ast.Assign, ast.AnnAssign)) and any(
            getattr(target, "id", None) == "__all__" for target in targets
        ):
            listed = [element.value for element in node.value.elts]  # type: ignore[union-attr]
    return sorted({name for name in listed if name in imported} | set(aliased))


NON_INIT_MODULES = sorted(path for path in PACKAGE.rglob("*.py") if path.name != "__init__.py")


@pytest.mark.parametrize("path", NON_INIT_MODULES, ids=_module_name)
def test_only_a_package_re_exports_names(path):
    """A name has one import path: its module, or a package's ``__init__`` (as in SB3)."""
    name = _module_name(path)
    assert not _re_exported(path), f"{name} re-exports {_re_exported(path)}"


def test_the_re_export_scan_sees_imported_names_in_all(tmp_path):
    source = tmp_path / "probe.py"
    source.write_text(
        "from typing import TYPE_CHECKING\nimport numpy as np\n"
        "from tabular_sb3.common.files import write_atomically\n"
        "from tabular_sb3.common.checks import check_positive_int as check_positive_int\n"
        "if TYPE_CHECKING:\n    from tabular_sb3 import TabularQ\n"
        "def own():\n    pass\n"
        "__all__: list[str] = ['TabularQ', 'np', 'own', 'write_atomically']\n",
        encoding="utf-8",
    )
    assert _re_exported(source) == ["TabularQ", "check_positive_int", "np", "write_atomically"]


def test_the_re_export_scan_passes_a_module_of_its_own_names(tmp_path):
    source = tmp_path / "probe.py"
    source.write_text(
        "import numpy as np\nfrom tabular_sb3.common.files import write_atomically as write\n"
        "LIMIT = 3\ndef own():\n    return np, write\n__all__ = ['LIMIT', 'own']\n",
        encoding="utf-8",
    )
    assert _re_exported(source) == []


@pytest.mark.parametrize("old", REMOVED_MODULES)
def test_a_removed_module_cannot_be_imported(old):
    with pytest.raises(ModuleNotFoundError, match=old.replace(".", r"\.")):
        importlib.import_module(old)


@pytest.mark.parametrize("name", ["wrappers", "presets", "schedules", "callbacks", "kernels", "tile_coding"])
def test_a_removed_module_is_no_attribute_of_the_package(name):
    with pytest.raises(ImportError, match=f"cannot import name '{name}'"):
        exec(f"from tabular_sb3 import {name}", {})


def test_the_vector_package_exports_its_four_names():
    vector = importlib.import_module("tabular_sb3.vector")
    assert sorted(vector.__all__) == [
        "DiscretizeVectorObservation",
        "MOUNTAIN_CAR_ID",
        "MountainCarVectorEnv",
        "make_vector_env",
    ]
    for old in ("VectorEnvAdapter", "VectorStep", "learn_vector", "LOG_EVERY_VECTOR_STEPS"):
        with pytest.raises(ImportError, match=f"cannot import name '{old}'"):
            exec(f"from tabular_sb3.vector import {old}", {})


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
