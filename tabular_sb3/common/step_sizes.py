"""The learn loop's per-visit step sizes, each computed once (:class:`StepSizes`)."""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["StepSizes"]


class StepSizes(dict):
    """Step sizes by update count: ``rates[count]`` is ``at(count)``, computed on first use.

    The learn loop reads one at every update, so each is computed once. Counts past ``limit`` are
    computed each time and not kept, so the dict stays small.

    :param at: the step size of an entry's ``count``-th update
    :param limit: the largest count kept

    >>> rates = StepSizes(lambda count: 1.0 / count)
    >>> rates[4], len(rates)
    (0.25, 1)
    """

    def __init__(self, at: Callable[[int], float], limit: int = 1 << 16) -> None:
        super().__init__()
        self._at = at
        self._limit = limit

    def __missing__(self, count: int) -> float:
        rate = self._at(count)
        if count <= self._limit:
            self[count] = rate
        return rate
