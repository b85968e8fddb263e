"""The envelope of a grid's plain-JSON config (format, version, mode and field types)."""

from __future__ import annotations

from collections.abc import Mapping

from tabular_sb3.common.checks import shown

__all__ = ["CONFIG_FIELDS", "CONFIG_FORMAT", "CONFIG_VERSION", "check_config"]

CONFIG_FORMAT = "tabular_sb3.Discretizer"
CONFIG_VERSION = 1
#: The fields of a config, by grid mode.
CONFIG_FIELDS = {
    "uniform": {"format", "version", "mode", "bins", "low", "high"},
    "edges": {"format", "version", "mode", "bins", "low", "high", "edges"},
    "spacing": {"format", "version", "mode", "bins", "low", "high", "spacing", "dtype"},
}


def check_config(config: object) -> None:
    """Check a grid config's envelope and field types, naming the field that is missing, unknown or invalid.

    The values themselves are checked by the ``Discretizer`` built from it.
    """
    if not isinstance(config, Mapping):
        raise ValueError(f"config must be a mapping, got {type(config).__name__}")
    if config.get("format") != CONFIG_FORMAT:
        raise ValueError(
            f"config field 'format' must be {CONFIG_FORMAT!r}, got {shown(config.get('format'))}"
        )
    if config.get("version") != CONFIG_VERSION:
        raise ValueError(
            f"config field 'version' must be {CONFIG_VERSION}, got {shown(config.get('version'))}"
        )
    mode = config.get("mode")
    if mode not in CONFIG_FIELDS:
        raise ValueError(f"config field 'mode' must be one of {sorted(CONFIG_FIELDS)}, got {shown(mode)}")
    expected = CONFIG_FIELDS[mode]
    missing, unknown = sorted(expected - set(config)), sorted(set(config) - expected)
    if missing or unknown:
        raise ValueError(
            f"config for mode {mode!r}: missing field(s) {missing}, unknown field(s) {shown(unknown)}"
        )
    for name in ("bins", "low", "high", "edges", "spacing"):
        if name in config and not isinstance(config[name], list):
            raise ValueError(f"config field {name!r} must be a list, got {type(config[name]).__name__}")
    if "dtype" in config and not isinstance(config["dtype"], str):
        raise ValueError(f"config field 'dtype' must be a string, got {shown(config['dtype'])}")
