"""Compile a kernel with numba on its first call (:func:`compiled_on_first_call`)."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

__all__ = ["compiled_on_first_call"]


def compiled_on_first_call(function: Callable[..., Any]) -> Callable[..., Any]:
    """``function``, compiled by numba on its first call.

    The compiled function then takes this wrapper's place in its module, so that later calls
    through ``module.<name>`` go straight to numba's dispatcher. The plain functions a kernel
    calls are named in its module's ``_HELPERS`` and compiled first.
    """

    compiled: Callable[..., Any] | None = None
    module = function.__globals__

    @functools.wraps(function)
    def call(*args: Any) -> Any:
        nonlocal compiled  # for callers that hold the wrapper itself
        if compiled is None:
            import numba

            for name in module.get("_HELPERS", ()):  # the plain functions kernels call
                if not hasattr(module[name], "py_func"):
                    module[name] = numba.njit(cache=True, nogil=True)(module[name])
            # cache=True keeps the machine code next to the module: a new process does not compile.
            compiled = numba.njit(cache=True, nogil=True)(function)
            module[function.__name__] = compiled
        return compiled(*args)

    return call
