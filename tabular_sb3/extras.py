"""Optional dependencies, imported on demand: a missing one is an error that names its extra.

The core package imports none of them. Each feature that needs one imports it through
:func:`require` when it runs, so ``import tabular_sb3`` and ``tabular-sb3 --help`` work without any
extra installed.
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["MissingExtraError", "install_hint", "require"]


class MissingExtraError(ImportError):
    """A module of an optional extra is not installed; the message says which extra to install."""


def install_hint(extra: str) -> str:
    """The command that installs an extra, e.g. ``pip install "tabular-sb3[zoo]"``.

    :param extra: the extra's name in ``pyproject.toml``
    """
    return f'pip install "tabular-sb3[{extra}]"'


def require(name: str, extra: str, feature: str) -> ModuleType:
    """Import a module of an optional extra, or say which extra to install.

    :param name: the module, e.g. ``"optuna"`` or ``"rl_zoo3.utils"``
    :param extra: the extra that provides it, e.g. ``"tune"``
    :param feature: what needs it, for the message, e.g. ``"tabular-sb3 tune"``
    :return: the module
    :raises MissingExtraError: if it cannot be imported

    >>> require("json", "none", "this example").__name__
    'json'
    """
    try:
        return importlib.import_module(name)
    except ImportError as error:
        top = name.split(".")[0]
        missing = getattr(error, "name", None) or top
        raise MissingExtraError(
            f"{feature} needs {top} (missing module: {missing}), from the {extra!r} extra: "
            f"{install_hint(extra)}"
        ) from error
