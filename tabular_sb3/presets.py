"""The old import path of :mod:`tabular_sb3.common.presets`, where the code now lives."""

from tabular_sb3.common.presets import (
    PRESETS,
    EnvSpec,
    Preset,
    SuccessCriterion,
    get_preset,
    preset_names,
)

__all__ = ["PRESETS", "EnvSpec", "Preset", "SuccessCriterion", "get_preset", "preset_names"]
