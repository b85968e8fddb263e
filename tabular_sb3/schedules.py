"""The old import path of :mod:`tabular_sb3.common.schedules`, where the code now lives."""

from tabular_sb3.common.schedules import (
    CountdownSchedule,
    ExponentialSchedule,
    PerVisitStepSize,
    SerializableSchedule,
    check_schedule,
    check_step_size,
    schedule_bounds,
    schedule_from_json,
    schedule_to_json,
    step_size_parts,
)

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
    "step_size_parts",
]
