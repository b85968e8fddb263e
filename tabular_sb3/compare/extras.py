"""The optional extras of ``tabular-sb3 compare``, imported here, on demand, and nowhere in the core
package: ``compare`` (matplotlib, scipy: the report) and ``ray`` (``--backend ray``)."""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = [
    "EXTRAS",
    "EXTRA_MODULES",
    "INSTALL_HINT",
    "MissingExtraError",
    "check_extra",
    "install_hint",
    "require",
]

# The modules each extra brings, by extra name (as in pyproject.toml's optional-dependencies).
EXTRAS = {"compare": ("scipy", "matplotlib"), "ray": ("ray",)}
EXTRA_MODULES = EXTRAS["compare"]


def install_hint(extra: str) -> str:
    """The command that installs an extra, e.g. ``pip install "tabular-sb3[ray]"``.

    :param extra: the extra's name
    """
    return f'pip install "tabular-sb3[{extra}]"'


INSTALL_HINT = install_hint("compare")


class MissingExtraError(ImportError):
    """A module of an optional extra (``compare``, ``ray``) is not installed."""


def require(name: str, extra: str = "compare") -> ModuleType:
    """Import a module of an extra, or say which extra to install.

    :param name: the module, e.g. ``"scipy.stats"``
    :param extra: the extra that brings it
    :return: the module
    :raises MissingExtraError: if it is not installed
    """
    try:
        return importlib.import_module(name)
    except ImportError as error:
        raise MissingExtraError(
            f"tabular-sb3 compare needs {name.split('.')[0]}, from the {extra!r} extra: {install_hint(extra)}"
        ) from error


def check_extra(extra: str = "compare") -> None:
    """Fail before any training if an extra is missing, rather than after it, at the report.

    :param extra: the extra's name
    :raises MissingExtraError: naming the extra to install
    """
    for name in EXTRAS[extra]:
        require(name, extra)
