"""The statistics of a comparison over seeds: interquartile means and medians with percentile
bootstrap intervals, and the first evaluation reaching a threshold (``docs/guide/compare.md``,
"The statistics", says which figure gets which and why).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from tabular_sb3.compare.extras import require

__all__ = [
    "CI",
    "CONFIDENCE_LEVEL",
    "MIN_CI_SEEDS",
    "N_RESAMPLES",
    "RANGE",
    "band",
    "bootstrap_interval",
    "first_reaching",
    "iqm",
    "iqm_summary",
    "mean_band",
    "median_summary",
    "ratio",
]

CONFIDENCE_LEVEL = 0.95
N_RESAMPLES = 10_000
METHOD = "percentile"
# From this many seeds on, intervals are bootstrap CIs; below it, the seeds' range.
MIN_CI_SEEDS = 5
CI = "95% CI"
RANGE = "range"
_SEED = 0
Statistic = Callable[..., Any]


def iqm(values: Sequence[float] | np.ndarray, axis: int = -1) -> Any:
    """The interquartile mean: the mean of the middle 50% (``trim_mean(values, 0.25)``).

    :param values: the per-seed values
    :param axis: the axis of the seeds
    """
    stats = require("scipy.stats")
    return stats.trim_mean(np.asarray(values, dtype=np.float64), 0.25, axis=axis)


def _median(values: np.ndarray, axis: int = -1) -> Any:
    return np.median(values, axis=axis)


def bootstrap_interval(values: Sequence[float], statistic: Statistic) -> tuple[float, float] | None:
    """A 95% percentile bootstrap interval of a statistic over seeds.

    :param values: the per-seed values (``inf`` allowed for the median)
    :param statistic: a vectorized statistic, ``statistic(array, axis=...)``
    :return: ``(low, high)``, or None for fewer than 2 seeds (no interval can be had)
    """
    data = np.asarray(values, dtype=np.float64)
    if data.size < 2:
        return None
    stats = require("scipy.stats")
    with warnings.catch_warnings():
        # Infinite values make scipy's standard error inf - inf; the interval itself is sound.
        warnings.simplefilter("ignore", RuntimeWarning)
        result = stats.bootstrap(
            (data,),
            statistic,
            confidence_level=CONFIDENCE_LEVEL,
            n_resamples=N_RESAMPLES,
            method=METHOD,
            rng=np.random.default_rng(_SEED),
        )
    low, high = float(result.confidence_interval.low), float(result.confidence_interval.high)
    if math.isnan(low) or math.isnan(high):
        return None
    return low, high


def _interval(values: Sequence[float], statistic: Statistic) -> dict[str, Any]:
    """The bootstrap CI from :data:`MIN_CI_SEEDS` seeds on, else none; the range from 2 seeds on.

    :return: ``{"ci_low", "ci_high", "min", "max", "interval"}``; ``interval`` says which of them
        the report shows: :data:`CI`, :data:`RANGE`, or None (one seed)
    """
    data = np.asarray(values, dtype=np.float64)
    ci = bootstrap_interval(values, statistic) if data.size >= MIN_CI_SEEDS else None
    spread = data.size >= 2
    return {
        "ci_low": None if ci is None else ci[0],
        "ci_high": None if ci is None else ci[1],
        "min": float(data.min()) if spread else None,
        "max": float(data.max()) if spread else None,
        "interval": CI if ci is not None else (RANGE if spread else None),
    }


def iqm_summary(values: Sequence[float]) -> dict[str, Any]:
    """IQM and its interval: a bootstrap CI from :data:`MIN_CI_SEEDS` seeds on, else the range.

    :param values: the per-seed values, all finite
    :return: ``{"iqm", "ci_low", "ci_high", "min", "max", "interval", "n"}`` (None CI bounds below
        :data:`MIN_CI_SEEDS` seeds, None range with one seed)
    """
    return {
        "iqm": float(iqm(values)) if len(values) else None,
        **_interval(values, iqm),
        "n": len(values),
    }


def median_summary(values: Sequence[float]) -> dict[str, Any]:
    """Median and interval of values that may be ``inf`` (not reached).

    :param values: the per-seed values
    :return: ``{"median", "ci_low", "ci_high", "min", "max", "interval", "reached", "n"}``; a
        median or bound may be ``inf``
    """
    return {
        "median": float(np.median(values)) if len(values) else None,
        **_interval(values, _median),
        "reached": int(np.isfinite(np.asarray(values, dtype=np.float64)).sum()),
        "n": len(values),
    }


def first_reaching(history: Sequence[dict[str, Any]], threshold: float, field: str) -> float:
    """``field`` of the first evaluation whose mean return reaches ``threshold`` (the callback's
    ``solved_at`` rule, ``mean_reward >= threshold``); ``inf`` if none does.

    :param history: the run's evaluation records, in order
    :param threshold: the solved threshold
    :param field: ``"timestep"`` or ``"train_time"``
    """
    for record in history:
        if record["mean_reward"] >= threshold:
            return float(record[field])
    return math.inf


def mean_band(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The mean over seeds at each evaluation and its 95% bootstrap band.

    :param values: shape ``(n_seeds, n_points)``
    :return: ``(mean, low, high)``, each of shape ``(n_points,)``; with one seed the band is the
        curve itself
    """
    data = np.asarray(values, dtype=np.float64)
    mean = data.mean(axis=0)
    if data.shape[0] < 2:
        return mean, mean, mean
    stats = require("scipy.stats")
    result = stats.bootstrap(
        (data,),
        np.mean,
        axis=0,
        confidence_level=CONFIDENCE_LEVEL,
        n_resamples=N_RESAMPLES,
        method=METHOD,
        rng=np.random.default_rng(_SEED),
    )
    return mean, np.asarray(result.confidence_interval.low), np.asarray(result.confidence_interval.high)


def band(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, str | None]:
    """The mean over seeds at each evaluation and its band: :func:`mean_band` from
    :data:`MIN_CI_SEEDS` seeds on, else the seeds' range at each evaluation.

    :param values: shape ``(n_seeds, n_points)``
    :return: ``(mean, low, high, kind)``; ``kind`` is :data:`CI`, :data:`RANGE`, or None with one
        seed (the band is then the curve itself)
    """
    data = np.asarray(values, dtype=np.float64)
    if data.shape[0] >= MIN_CI_SEEDS:
        return (*mean_band(data), CI)
    mean = data.mean(axis=0)
    if data.shape[0] < 2:
        return mean, mean, mean, None
    return mean, data.min(axis=0), data.max(axis=0), RANGE


def ratio(numerator: float | None, denominator: float | None) -> float | None:
    """``numerator / denominator``, or None when either is missing, infinite or the denominator 0.

    :param numerator: the upper number
    :param denominator: the lower number
    """
    if numerator is None or denominator is None:
        return None
    if not (math.isfinite(numerator) and math.isfinite(denominator)) or denominator == 0:
        return None
    return numerator / denominator
