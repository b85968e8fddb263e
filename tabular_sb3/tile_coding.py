"""The old import path of :mod:`tabular_sb3.common.tile_coding`, where the code now lives."""

from tabular_sb3.common.tile_coding import (
    TileCoder,
    TileCoding,
    TileSpace,
    find_tile_coder,
)

__all__ = [
    "TileCoder",
    "TileCoding",
    "TileSpace",
    "find_tile_coder",
]
