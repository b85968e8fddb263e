"""Drawing FrozenLake, CliffWalking and Taxi: the states as the env's own map, with arrows.

A toy-text env's observation is the state itself, so its table has no discretizer to draw over:
:func:`draw_toy_text` places each state on the env's map instead (:mod:`tabular_sb3.common.toy_text`),
one panel for FrozenLake and CliffWalking, and Taxi's 5 x 4 small multiples (one panel per passenger
location and destination, the taxi's position the cell), all in one axes. The maps of a model are
in :mod:`tabular_sb3.plotting.toy_text_maps`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.cm import ScalarMappable
from matplotlib.collections import LineCollection
from matplotlib.colors import Normalize, to_rgba
from matplotlib.figure import Figure

from tabular_sb3.common.toy_text import ToyTextLayout

__all__ = ["VALUE_CMAP", "draw_toy_text", "is_small", "toy_text_axes"]

# One panel's size in inches per cell; Taxi's small multiples get less room per cell.
_INCHES_PER_CELL = 0.62
_INCHES_PER_SMALL_CELL = 0.3
VALUE_CMAP = "RdYlGn"  # red for low values, green for high: read at a glance
_BLOCKED = "0.3"
_GOAL = "gold"
_UNVISITED = "0.82"
_DIFFERS = "#d62728"
# Outlines of the states not optimal: blue, which the red-to-green cells never are.
_OUTLINE = "#1f3cff"


class _Canvas:
    """Every panel of a layout on one axes: panel ``p``'s cell ``(r, c)`` is at ``(x0[p] + c, y0[p] + r)``.

    One image, one set of arrows and one set of lines for all of Taxi's 20 panels: drawing 20 axes
    took seconds a figure.
    """

    def __init__(self, layout: ToyTextLayout) -> None:
        rows, cols = layout.shape
        panel_rows, panel_cols = layout.panel_grid
        gap = 1 if layout.n_panels > 1 else 0
        panels = np.arange(layout.n_panels)
        self.layout = layout
        self.y0 = (panels // panel_cols) * (rows + gap)
        self.x0 = (panels % panel_cols) * (cols + gap)
        self.height = panel_rows * (rows + gap) - gap
        self.width = panel_cols * (cols + gap) - gap
        self.x = self.x0[layout.panel] + layout.col
        self.y = self.y0[layout.panel] + layout.row
        self.blocked = layout.blocked[layout.panel, layout.row, layout.col]
        self.used = ~layout.unused[layout.panel]
        self.small = is_small(layout)

    def image(self, colours: np.ndarray, hidden: np.ndarray) -> np.ndarray:
        """The RGBA image: each state's colour, grey where hidden, blocked cells dark, gaps white."""
        layout = self.layout
        rgba = np.ones((self.height, self.width, 4))
        rgba[self.y, self.x] = np.where(hidden[:, None], to_rgba(_UNVISITED), colours)
        letters = layout.labels[layout.panel, layout.row, layout.col]
        blocked_colours = np.array([to_rgba(_GOAL if letter == "G" else _BLOCKED) for letter in letters])
        rgba[self.y[self.blocked], self.x[self.blocked]] = blocked_colours[self.blocked]
        rgba[self.y[~self.used], self.x[~self.used]] = 1.0
        return rgba

    def frame(self, ax: Axes) -> None:
        """White lines between the cells and a grey frame around each used panel."""
        rows, cols = self.layout.shape
        inner, outer = [], []
        for panel in np.nonzero(~self.layout.unused)[0]:
            left, top = self.x0[panel] - 0.5, self.y0[panel] - 0.5
            inner += [[(left + k, top), (left + k, top + rows)] for k in range(1, cols)]
            inner += [[(left, top + k), (left + cols, top + k)] for k in range(1, rows)]
            outer.append(
                [(left, top), (left + cols, top), (left + cols, top + rows), (left, top + rows), (left, top)]
            )
        ax.add_collection(LineCollection(inner, colors="white", linewidths=0.8, zorder=2))
        ax.add_collection(LineCollection(outer, colors="0.45", linewidths=0.8, zorder=2))
        walls = [
            [(self.x0[p] + c + 0.5, self.y0[p] + r - 0.5), (self.x0[p] + c + 0.5, self.y0[p] + r + 0.5)]
            for p in np.nonzero(~self.layout.unused)[0]
            for r, c in self.layout.walls
        ]
        if walls:
            ax.add_collection(
                LineCollection(walls, colors="black", linewidths=2.5 if not self.small else 1.8, zorder=4)
            )
        # Room above and left of Taxi's panels for the headers.
        ax.set_xlim(-1.6 if self.small else -0.5, self.width - 0.5)
        ax.set_ylim(self.height - 0.5, -1.5 if self.small else -0.5)
        ax.set_axis_off()

    def letters(self, ax: Axes) -> None:
        """The special cells' letters, Taxi's destinations in red, its passengers as blue dots, titles.

        Each letter is one scatter of a text marker: hundreds of Text artists (Taxi's panels) took
        seconds to lay out and draw.
        """
        layout = self.layout
        size = 6 if self.small else 10
        letters = layout.labels[layout.panel, layout.row, layout.col]
        labelled = (letters != "") & self.used
        goal = np.array(
            [
                bool(layout.targets) and layout.targets[p] == (r, c)
                for p, r, c in zip(layout.panel, layout.row, layout.col, strict=True)
            ]
        )
        for letter in sorted(set(letters[labelled].tolist())):
            on = labelled & (letters == letter)
            inside = on & self.blocked  # a hole, the cliff, the goal: the letter fills the cell
            colour = "black" if letter == "G" else "white"
            _marks(ax, self.x[inside], self.y[inside], letter, size, colour)
            for is_goal, colour in ((False, "black"), (True, _DIFFERS)):
                corner = on & ~self.blocked & (goal == is_goal)
                _marks(ax, self.x[corner] - 0.32, self.y[corner] - 0.32, letter, size - 1, colour)
        sources = [(p, s) for p, s in enumerate(layout.sources) if s is not None and not layout.unused[p]]
        if sources:
            ax.scatter(
                [self.x0[p] + s[1] + 0.3 for p, s in sources],
                [self.y0[p] + s[0] + 0.3 for p, s in sources],
                s=9,
                color="tab:blue",
                zorder=4,
            )
        self.headers(ax)

    def headers(self, ax: Axes) -> None:
        """Small multiples' headers: a title above each column of panels, one left of each row."""
        layout, (rows, cols) = self.layout, self.layout.shape
        for column, title in enumerate(layout.col_titles):
            x = self.x0[column] + cols / 2 - 0.5
            ax.text(x, -0.7, title, ha="center", va="bottom", fontsize=7).set_in_layout(False)
        panel_cols = layout.panel_grid[1]
        for row, title in enumerate(layout.row_titles):
            y = self.y0[row * panel_cols] + rows / 2 - 0.5
            text = ax.text(-0.8, y, title, ha="right", va="center", fontsize=7, rotation=90)
            text.set_in_layout(False)

    def arrows(self, ax: Axes, chosen: np.ndarray) -> None:
        """An arrow per chosen (state, action), Taxi's P and D as letters; several in a cell start
        at its centre, a single one is centred."""
        layout = self.layout
        states, actions = np.nonzero(chosen & (self.used & ~self.blocked)[:, None])
        per_state = np.bincount(states, minlength=layout.n_states)[states]
        moves = np.array([layout.moves[a] or (0, 0) for a in actions], dtype=np.float64).reshape(-1, 2)
        is_move = np.array([layout.moves[a] is not None for a in actions], dtype=bool)
        for alone in (True, False):
            pick = is_move & ((per_state == 1) == alone)
            if pick.any():
                length = 0.62 if alone else 0.42
                ax.quiver(
                    self.x[states[pick]],
                    self.y[states[pick]],
                    moves[pick, 1] * length,
                    moves[pick, 0] * length,
                    angles="xy",
                    scale_units="xy",
                    scale=1,
                    units="xy",
                    pivot="middle" if alone else "tail",
                    width=0.07,
                    headwidth=3.2,
                    headlength=3.2,
                    headaxislength=2.8,
                    zorder=5,
                )
        offset = np.where(per_state == 1, 0.0, 0.28)
        for action, mark in layout.marks.items():
            pick = ~is_move & (actions == action)
            x, y = self.x[states[pick]] + offset[pick], self.y[states[pick]] - offset[pick]
            _marks(ax, x, y, rf"\mathbf{{{mark}}}", 7 if self.small else 11, "black", zorder=6)

    def outline(self, ax: Axes, states: np.ndarray) -> None:
        """A blue square around each of ``states``."""
        corners = 0.46 * np.array([(-1, -1), (1, -1), (1, 1), (-1, 1), (-1, -1)], dtype=np.float64)
        centres = np.stack([self.x[states], self.y[states]], axis=-1).astype(np.float64)
        squares = list(centres[:, None, :] + corners[None])
        ax.add_collection(
            LineCollection(squares, colors=_OUTLINE, linewidths=1.6 if self.small else 2.2, zorder=6)
        )


def draw_toy_text(
    ax: Axes,
    layout: ToyTextLayout,
    colours: Sequence[float] | np.ndarray,
    *,
    norm: Normalize | None = None,
    colour_label: str = "",
    arrows: np.ndarray | None = None,
    highlight: np.ndarray | None = None,
    grey: np.ndarray | None = None,
    numbers: bool = False,
    cmap: str = VALUE_CMAP,
    cax: Axes | None = None,
) -> Any:
    """Draw a number per state as coloured cells of the env's map, with arrows for actions.

    Every panel goes into ``ax`` (Taxi's 5 x 4 small multiples included), with a colour bar beside it.

    :param ax: the axes to draw into
    :param layout: the env's layout
    :param colours: one number per state, coloured by ``cmap``
    :param norm: the colour scale (default: from the shown states' minimum to maximum)
    :param colour_label: the colour bar's label
    :param arrows: a mask ``(n_states, n_actions)`` of the actions to draw in each state
    :param highlight: a mask of the states to outline (in blue)
    :param grey: a mask of the states to grey out (never visited)
    :param numbers: write each state's number in its cell
    :param cmap: a matplotlib colormap name
    :param cax: the colour bar's axes (default: room taken from ``ax``)
    :return: the colour bar
    """
    canvas = _Canvas(layout)
    values = np.asarray(colours, dtype=np.float64)
    hidden = np.zeros(layout.n_states, dtype=bool) if grey is None else np.asarray(grey, dtype=bool)
    shown = values[canvas.used & ~canvas.blocked & ~hidden]
    if norm is None:
        low, high = (float(shown.min()), float(shown.max())) if shown.size else (0.0, 1.0)
        norm = Normalize(low, high if high > low else low + 1.0)
    colour_map = colormaps[cmap]
    # As bytes: a float RGBA image is normalized and resampled in floats, a third of a Taxi picture.
    rgba = np.round(canvas.image(colour_map(norm(values)), hidden) * 255).astype(np.uint8)
    ax.imshow(rgba, interpolation="nearest", zorder=1)
    canvas.frame(ax)
    canvas.letters(ax)
    if numbers:
        for s in np.nonzero(canvas.used & ~canvas.blocked & ~hidden)[0]:
            text = ax.text(canvas.x[s], canvas.y[s] + 0.3, f"{values[s]:.2g}", ha="center", va="center")
            text.set(fontsize=6, zorder=3, in_layout=False)
    if arrows is not None:
        canvas.arrows(ax, np.asarray(arrows, dtype=bool) & ~hidden[:, None])
    if highlight is not None:
        canvas.outline(ax, np.nonzero(np.asarray(highlight, dtype=bool))[0])
    mappable = ScalarMappable(norm=norm, cmap=colour_map)
    if cax is not None:
        return ax.figure.colorbar(mappable, cax=cax, label=colour_label)
    return ax.figure.colorbar(mappable, ax=ax, label=colour_label, shrink=0.7 if canvas.small else 1.0)


def _marks(
    ax: Axes, x: np.ndarray, y: np.ndarray, letter: str, size: float, colour: str, zorder: int = 3
) -> None:
    """A letter at each ``(x, y)``, as one scatter of a mathtext marker about ``size`` points high."""
    if len(x):
        ax.scatter(
            x, y, marker=f"${letter}$", s=(size * 1.15) ** 2, color=colour, linewidths=0, zorder=zorder
        )


def toy_text_axes(
    layout: ToyTextLayout, blocks: int = 1, scale: float = 1.0, suptitle: bool = False
) -> tuple[Figure, list[tuple[Axes, Axes]]]:
    """A figure with ``blocks`` maps of the layout side by side, each with its colour bar's axes.

    The axes are placed in inches, so no layout engine measures the hundreds of artists of Taxi's
    small multiples (constrained layout took most of a second a figure).

    :param layout: the env's layout
    :param blocks: the maps side by side
    :param scale: a factor on the size (TensorBoard's pictures are smaller)
    :param suptitle: leave room above for a figure title
    :return: the figure and, per block, its map's and colour bar's axes
    """
    canvas = _Canvas(layout)
    inches = (_INCHES_PER_SMALL_CELL if canvas.small else _INCHES_PER_CELL) * scale
    # The data extent set by frame(): Taxi's headers take 1.1 columns at the left and 1 row on top.
    map_width = (canvas.width + (1.1 if canvas.small else 0.0)) * inches
    map_height = (canvas.height + (1.0 if canvas.small else 0.0)) * inches
    pad, bar, bar_room, top = 0.12, 0.14, 0.85, 0.35 + (0.35 if suptitle else 0.0)
    block = pad + map_width + pad + bar + bar_room
    width, height = block * blocks, map_height + top + pad
    figure = Figure(figsize=(width, height))
    placed = []
    for index in range(blocks):
        left = index * block + pad
        ax = figure.add_axes((left / width, pad / height, map_width / width, map_height / height))
        bar_height = map_height * (0.7 if canvas.small else 0.9)
        bottom = pad + (map_height - bar_height) / 2
        cax = figure.add_axes(
            ((left + map_width + pad) / width, bottom / height, bar / width, bar_height / height)
        )
        placed.append((ax, cax))
    return figure, placed


def is_small(layout: ToyTextLayout) -> bool:
    """Whether the layout is drawn as small multiples (Taxi's panels), with smaller letters."""
    return layout.n_panels > 1
