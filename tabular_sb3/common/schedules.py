"""Small schedule classes that can be saved as plain JSON.

A schedule maps SB3's ``progress_remaining`` (1 at the start of ``learn``, 0 at the end) to a value.
TabularQ saves its schedules inside the model file, and that file never holds pickled objects, so
only the classes below (and SB3's ``ConstantSchedule``, ``LinearSchedule`` and ``FloatSchedule``)
are accepted. Each one is described by its class name and a few numbers.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
from stable_baselines3.common.utils import ConstantSchedule, FloatSchedule, LinearSchedule

from tabular_sb3.common.checks import check_finite, check_int, check_range, shown
from tabular_sb3.common.step_sizes import StepSizes

__all__ = [
    "CountdownSchedule",
    "ExponentialSchedule",
    "PerVisitStepSize",
    "SerializableSchedule",
    "check_schedule",
    "check_step_size",
    "schedule_bounds",
    "schedule_from_json",
    "schedule_to_json",
]

# SB3's own schedule classes and the attributes that fully describe them.
_SB3_SCHEDULES: dict[str, tuple[type, tuple[str, ...]]] = {
    "ConstantSchedule": (ConstantSchedule, ("val",)),
    "LinearSchedule": (LinearSchedule, ("start", "end", "end_fraction")),
}


class SerializableSchedule:
    """Base class of the package's schedules: every field is a number, so it saves as JSON.

    Subclasses list their constructor arguments in ``json_fields``; ``to_json`` and
    ``schedule_from_json`` rely on nothing else.
    """

    json_fields: ClassVar[tuple[str, ...]] = ()
    registry: ClassVar[dict[str, type[SerializableSchedule]]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        SerializableSchedule.registry[cls.__name__] = cls

    def __call__(self, progress_remaining: float) -> float:
        raise NotImplementedError

    def to_json(self) -> dict[str, Any]:
        return {"type": type(self).__name__, **{name: getattr(self, name) for name in self.json_fields}}

    def __repr__(self) -> str:
        args = ", ".join(f"{name}={getattr(self, name)!r}" for name in self.json_fields)
        return f"{type(self).__name__}({args})"

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and self.to_json() == other.to_json()

    __hash__ = None  # type: ignore[assignment]


class ExponentialSchedule(SerializableSchedule):
    """Decay geometrically from ``start`` to ``end`` over the first ``end_fraction`` of training.

    :param start: value when ``progress_remaining`` is 1
    :param end: value reached once a fraction ``end_fraction`` of training has passed; must be > 0,
        since a geometric decay never reaches 0
    :param end_fraction: fraction of training over which the value decays, in (0, 1]

    >>> schedule = ExponentialSchedule(1.0, 0.01, end_fraction=0.5)
    >>> round(schedule(1.0), 6), round(schedule(0.75), 6), round(schedule(0.0), 6)
    (1.0, 0.1, 0.01)
    """

    json_fields = ("start", "end", "end_fraction")

    def __init__(self, start: float, end: float, end_fraction: float = 1.0) -> None:
        self.start = _number("start", start, low=0.0, low_open=True)
        self.end = _number("end", end, low=0.0, low_open=True)
        self.end_fraction = _number("end_fraction", end_fraction, low=0.0, high=1.0, low_open=True)

    def __call__(self, progress_remaining: float) -> float:
        elapsed = min(1.0 - progress_remaining, self.end_fraction) / self.end_fraction
        return self.start * (self.end / self.start) ** elapsed


class CountdownSchedule(SerializableSchedule):
    """A decay driven by a count of episodes or timesteps, not by ``progress_remaining``.

    SB3 calls schedules with the remaining progress of the current ``learn`` call. The course lab
    decays epsilon per episode instead, so :class:`~tabular_sb3.common.callbacks.EpsilonScheduleCallback`
    installs this schedule as ``model.exploration_schedule`` and keeps ``count`` up to date; the
    model's own call (DQN's ``_on_step``, TabularQ's loop) then reads the value for that count.

    :param initial: the value until ``count`` reaches ``start``
    :param final: the value from ``count = start + duration`` on
    :param duration: the number of counts the decay takes, >= 1
    :param start: the count at which the decay starts
    :param kind: ``"linear"`` or ``"exponential"`` (geometric; needs ``initial`` and ``final`` > 0)
    :param count: the episodes or timesteps counted so far

    >>> schedule = CountdownSchedule(0.8, 0.0, duration=2000)
    >>> schedule.count = 1000
    >>> schedule(1.0)
    0.4
    """

    json_fields = ("initial", "final", "duration", "start", "kind", "count")

    def __init__(
        self,
        initial: float,
        final: float,
        duration: int,
        start: int = 0,
        kind: str = "linear",
        count: int = 0,
    ) -> None:
        self.initial = _number("initial", initial)
        self.final = _number("final", final)
        self.duration = _count("duration", duration, low=1)
        self.start = _count("start", start)
        self.count = _count("count", count)
        if kind not in ("linear", "exponential"):
            raise ValueError(f"kind must be 'linear' or 'exponential', got {kind!r}")
        if kind == "exponential" and (self.initial <= 0 or self.final <= 0):
            raise ValueError(
                "an exponential decay never reaches 0: give initial and final values > 0 "
                f"(got {self.initial} and {self.final}), or use the linear kind"
            )
        self.kind = kind

    def __call__(self, progress_remaining: float) -> float:
        fraction = max(self.count - self.start, 0) / self.duration
        if fraction >= 1.0:
            return self.final  # exactly, not initial + 1.0 * (final - initial)
        if self.kind == "linear":
            return self.initial + fraction * (self.final - self.initial)
        return self.initial * (self.final / self.initial) ** fraction


class PerVisitStepSize(SerializableSchedule):
    """A step size per table entry that shrinks with the number of times the entry was updated.

    At an entry's ``n``-th update the step size is
    ``max(initial * (offset / (offset + n - 1)) ** power, floor)``: ``initial`` for the first
    update, about ``initial`` for the first ``offset`` updates, then falling like ``n ** -power``.
    Pass it as ``TabularQ(learning_rate=PerVisitStepSize(...))``. Each (state, action) entry (each
    weight, under tile coding) gets its own step size, so often-visited values settle while rare
    ones still learn fast. With ``power`` in (0.5, 1] and no floor the step sizes meet the
    Robbins-Monro conditions; ``initial=1, power=1, offset=1`` averages the targets. Called like
    any schedule (as for the ``train/learning_rate`` log), it returns ``initial``.

    :param initial: the step size of an entry's first update, in (0, 1]
    :param power: how fast it shrinks with the number of updates, in [0, 1]
    :param floor: a lower bound on the step size, in [0, initial]
    :param offset: the number of updates before the decay takes hold, >= 1

    >>> step = PerVisitStepSize(0.5, power=1.0)
    >>> step.at(1), step.at(4)
    (0.5, 0.125)
    >>> PerVisitStepSize(0.5, power=1.0, offset=100).at(101)
    0.25
    """

    json_fields = ("initial", "power", "floor", "offset")

    def __init__(self, initial: float, power: float = 1.0, floor: float = 0.0, offset: float = 1.0) -> None:
        self.initial = _number("initial", initial, low=0.0, high=1.0, low_open=True)
        self.power = _number("power", power, low=0.0, high=1.0)
        self.floor = _number("floor", floor, low=0.0, high=self.initial)
        self.offset = _number("offset", offset, low=1.0)
        self._rates: tuple[dict[str, Any], StepSizes] | None = None

    def __call__(self, progress_remaining: float) -> float:
        return self.initial

    def rates(self) -> StepSizes:
        """:meth:`at` by count, as a dict the learn loop reads (kept while the fields stay the same)."""
        fields = self.to_json()
        if self._rates is None or self._rates[0] != fields:
            self._rates = (fields, StepSizes(self.at))
        return self._rates[1]

    def at(self, count: int) -> float:
        """The step size of an entry's ``count``-th update (``count >= 1``)."""
        return max(self.initial * (self.offset / (self.offset + count - 1)) ** self.power, self.floor)

    def at_array(self, counts: Any) -> np.ndarray:
        """:meth:`at` for an array of counts, bit for bit.

        Each distinct count goes through :meth:`at` (looked up in :meth:`rates`): numpy's vectorised
        power can differ from Python's in the last bit, and the online and vector loops must learn
        the same floats.
        """
        counts = np.asarray(counts, dtype=np.int64)
        distinct, inverse = np.unique(counts, return_inverse=True)
        known = self.rates()
        rates = np.array([known[count] for count in distinct.tolist()], dtype=np.float64)
        return rates[inverse].reshape(counts.shape)


def step_size_parts(schedule: Any) -> tuple[PerVisitStepSize | None, float | None]:
    """What a learn loop needs of a learning-rate schedule, found once before it starts.

    :param schedule: the model's ``lr_schedule`` (SB3 wraps it in a ``FloatSchedule``)
    :return: ``(per-visit step size or None, constant lr or None)``. The constant is the value of a
        schedule that cannot change (a number, SB3's ``ConstantSchedule``), or a per-visit step
        size's ``initial``, which is all its ``__call__`` returns; None means "call the schedule".
    """
    inner = schedule.value_schedule if isinstance(schedule, FloatSchedule) else schedule
    if isinstance(inner, PerVisitStepSize):
        return inner, inner.initial
    return None, float(inner.val) if type(inner) is ConstantSchedule else None


def _count(name: str, value: Any, low: int = 0) -> int:
    return check_int(name, value, low)


def _number(
    name: str,
    value: Any,
    low: float = -math.inf,
    high: float = math.inf,
    low_open: bool = False,
) -> float:
    """Check that ``value`` is a finite real number in range, and return it as a float."""
    return check_range(name, value, low, None if high == math.inf else high, low_open)


def _accepted_types() -> str:
    own = ", ".join(sorted(SerializableSchedule.registry))
    return (
        "a float, or one of stable_baselines3.common.utils.ConstantSchedule, LinearSchedule, FloatSchedule, "
        f"or a tabular_sb3.common.schedules class ({own})"
    )


def check_schedule(name: str, value: Any) -> None:
    """Raise a ``TypeError`` unless ``value`` is a number or a schedule the model file can store.

    :param name: the argument's name, used in the error message
    :param value: the number or schedule to check
    """
    try:
        schedule_to_json(value)
    except TypeError as error:
        raise TypeError(f"{name} must be {_accepted_types()}; got {shown(value)} ({error})") from None


def schedule_to_json(schedule: float | Callable[[float], float]) -> float | dict[str, Any]:
    """Describe a number or a supported schedule as JSON-ready data.

    :param schedule: a number, an SB3 schedule or one of the package's schedules
    :return: the number itself, or a dict with a ``type`` key and the schedule's fields
    """
    if isinstance(schedule, (int, float)) and not isinstance(schedule, bool):
        return float(schedule)
    if isinstance(schedule, SerializableSchedule):
        return schedule.to_json()
    if isinstance(schedule, FloatSchedule):
        return {"type": "FloatSchedule", "value_schedule": schedule_to_json(schedule.value_schedule)}
    for type_name, (cls, fields) in _SB3_SCHEDULES.items():
        if type(schedule) is cls:
            return {"type": type_name, **{field: float(getattr(schedule, field)) for field in fields}}
    raise TypeError(f"{type(schedule).__name__} cannot be stored in a model file")


def schedule_from_json(data: Any, name: str = "schedule") -> float | Callable[[float], float]:
    """Rebuild a number or a schedule from :func:`schedule_to_json`'s output.

    Anything malformed raises a ``ValueError`` naming ``name``; no other class is ever looked up.

    :param data: the JSON data
    :param name: the field being read, used in error messages
    :return: the number or schedule object
    """
    if isinstance(data, (int, float)) and not isinstance(data, bool):
        return _as_value(name, data)
    if not isinstance(data, dict) or not isinstance(data.get("type"), str):
        raise ValueError(f"{name} must be a number or a schedule object, got {shown(data)}")
    type_name = data["type"]
    fields = {key: value for key, value in data.items() if key != "type"}
    if type_name == "FloatSchedule":
        _expect_fields(name, type_name, fields, ("value_schedule",))
        inner = fields["value_schedule"]
        # FloatSchedule unwraps a FloatSchedule given to it, so none is ever saved nested.
        if isinstance(inner, dict) and inner.get("type") == "FloatSchedule":
            raise ValueError(f"{name}.value_schedule cannot be another FloatSchedule")
        return FloatSchedule(schedule_from_json(inner, f"{name}.value_schedule"))
    if type_name in _SB3_SCHEDULES:
        cls, expected = _SB3_SCHEDULES[type_name]
        _expect_fields(name, type_name, fields, expected)
        values = {key: _as_value(f"{name}.{key}", fields[key]) for key in expected}
        # LinearSchedule divides by end_fraction.
        if values.get("end_fraction", 1.0) <= 0.0:
            raise ValueError(f"{name}.end_fraction must be positive, got {values['end_fraction']}")
        return cls(**values)
    own = SerializableSchedule.registry.get(type_name)
    if own is None:
        raise ValueError(f"{name} has an unknown schedule type {shown(type_name)}")
    _expect_fields(name, type_name, fields, own.json_fields)
    try:
        return own(**fields)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} ({type_name}) is invalid: {error}") from None


def _expect_fields(name: str, type_name: str, fields: dict[str, Any], expected: tuple[str, ...]) -> None:
    if set(fields) != set(expected):
        raise ValueError(
            f"{name} ({type_name}) must have the fields {sorted(expected)}, got {shown(sorted(fields))}"
        )


def _as_value(name: str, value: Any) -> float:
    try:
        return _number(name, value)
    except (TypeError, ValueError) as error:
        raise ValueError(str(error)) from None


def schedule_bounds(schedule: Any) -> tuple[float, float]:
    """The smallest and the largest value a number or a storable schedule can take.

    :param schedule: a number, an SB3 schedule or one of the package's schedules
    :return: ``(smallest, largest)``
    """
    if isinstance(schedule, FloatSchedule):
        return schedule_bounds(schedule.value_schedule)
    if isinstance(schedule, (int, float, np.integer, np.floating)) and not isinstance(schedule, bool):
        return float(schedule), float(schedule)
    ends: tuple[float, ...]
    if type(schedule) is ConstantSchedule:
        ends = (schedule.val,)
    elif type(schedule) is LinearSchedule or isinstance(schedule, ExponentialSchedule):
        ends = (schedule.start, schedule.end)
    elif isinstance(schedule, CountdownSchedule):
        # Driven by its count, not by the progress: its two ends are initial and final.
        ends = (schedule.initial, schedule.final)
    elif isinstance(schedule, PerVisitStepSize):
        ends = (schedule.floor, schedule.initial)
    else:
        # Every other storable schedule is monotone in the progress, so its ends bound it.
        ends = (schedule(1.0), schedule(0.0))
    return float(min(ends)), float(max(ends))


def check_step_size(name: str, value: Any, warn_above_one: bool = False) -> None:
    """Check a step size, a number or a schedule: every value it takes lies in [0, 1].

    A step size above 1 overshoots the target at every update; 0 is allowed (a schedule that ends
    at 0, as rl-zoo's ``lin_0.5`` does). The constructor refuses a value above 1; a file saved by an
    older version with one loads with a ``UserWarning`` (``warn_above_one``).

    :param name: the argument's name, for the message
    :param value: a number or a storable schedule (see :func:`check_schedule`)
    :param warn_above_one: warn instead of refusing values above 1 (negative ones stay refused)
    :raises ValueError: if a value lies below 0, or above 1 without ``warn_above_one``
    """
    if not callable(value):
        check_finite(name, value)
    low, high = schedule_bounds(value)
    if low >= 0.0 and (high <= 1.0 or warn_above_one):
        if high > 1.0:
            warnings.warn(
                f"{name} reaches {high}, above 1: a step size above 1 overshoots the target at every "
                f"update. It is kept as saved; load(..., custom_objects={{{name!r}: ...}}) replaces it",
                UserWarning,
                stacklevel=2,
            )
        return
    if not callable(value):
        raise ValueError(f"{name} must lie in [0, 1], got {low}")
    raise ValueError(f"{name} must stay in [0, 1], got values {low} to {high}")
