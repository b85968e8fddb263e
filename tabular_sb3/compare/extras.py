"""The optional extras of ``tabular-sb3 compare``, imported on demand and nowhere in the core
package: ``compare`` (matplotlib, scipy: the report) and ``ray`` (``--backend ray``)."""

from __future__ import annotations

from types import ModuleType

from tabular_sb3 import extras
from tabular_sb3.extras import install_hint

__all__ = [
    "EXTRAS",
    "INSTALL_HINT",
    "check_extra",
    "require",
]

# The modules each extra brings, by extra name (as in pyproject.toml's optional-dependencies).
EXTRAS = {"compare": ("scipy", "matplotlib"), "ray": ("ray",)}
INSTALL_HINT = install_hint("compare")


def require(name: str, extra: str = "compare") -> ModuleType:
    """Import a module of an extra, or say which extra to install.

    :param name: the module, e.g. ``"scipy.stats"``
    :param extra: the extra that brings it
    :return: the module
    :raises MissingExtraError: if it is not installed
    """
    return extras.require(name, extra, "tabular-sb3 compare")


def check_extra(extra: str = "compare") -> None:
    """Fail before any training if an extra is missing, rather than after it, at the report.

    :param extra: the extra's name
    :raises MissingExtraError: naming the extra to install
    """
    for name in EXTRAS[extra]:
        require(name, extra)
