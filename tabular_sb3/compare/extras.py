"""The ``compare`` extra (matplotlib, scipy): imported here, on demand, and nowhere in the core package."""

from __future__ import annotations

import importlib
from types import ModuleType

from tabular_sb3 import extras

__all__ = ["EXTRA_MODULES", "INSTALL_HINT", "MissingExtraError", "check_extra", "require"]

INSTALL_HINT = 'pip install "tabular-sb3[compare]"'
EXTRA_MODULES = ("scipy", "matplotlib")


class MissingExtraError(extras.MissingExtraError):
    """A module of the ``compare`` extra is not installed."""


def require(name: str) -> ModuleType:
    """Import a module of the ``compare`` extra, or say which extra to install.

    :param name: the module, e.g. ``"scipy.stats"``
    :return: the module
    :raises MissingExtraError: if it is not installed
    """
    try:
        return importlib.import_module(name)
    except ImportError as error:
        raise MissingExtraError(
            f"tabular-sb3 compare needs {name.split('.')[0]}, from the 'compare' extra: {INSTALL_HINT}"
        ) from error


def check_extra() -> None:
    """Fail before any training if the extra is missing, rather than after it, at the report.

    :raises MissingExtraError: naming the extra to install
    """
    for name in EXTRA_MODULES:
        require(name)
