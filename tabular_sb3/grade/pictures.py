"""A graded submission's picture: its greedy policy, beside the optimal one where there is one.

- FrozenLake, CliffWalking, Taxi (an exact optimum): the greedy policy over its state values, the
  states where it is not optimal outlined, beside the optimal actions over V*
  (as :func:`~tabular_sb3.plotting.toy_text_maps.plot_policy_comparison` draws them);
- a 2-D grid (MountainCar under a preset): the greedy policy map over the real axes
  (:func:`~tabular_sb3.plotting.plot_policy_map`);
- anything else: no picture.

The optimal half is the same for every submission: :class:`Painter` renders it once and puts each
submission's half beside it, pixel for pixel (a Taxi picture is 40 maps; drawing all of them for
every student took a second each). Needs matplotlib (the ``plot`` extra); every PNG is written
through :func:`~tabular_sb3.common.files.write_atomically`.
"""

from __future__ import annotations

import io
import pathlib
import re
from typing import Any

import numpy as np

from tabular_sb3.common.files import write_atomically
from tabular_sb3.grade.target import GradingTarget

__all__ = ["PICTURE_DPI", "Painter", "can_draw", "picture_name"]

#: The pictures' resolution: enough for Taxi's 5 x 4 small multiples on a screen.
PICTURE_DPI = 80
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def picture_name(index: int, submission: str) -> str:
    """The picture's file name: the submission's position and a file-safe form of its name.

    :param index: the submission's position in the grades, from 1
    :param submission: its name
    """
    stem = _UNSAFE.sub("_", pathlib.PurePath(submission).name).strip("._") or "submission"
    return f"{index:03d}-{stem[:60]}.png"


def can_draw(target: GradingTarget) -> bool:
    """Whether the target's tables have a picture (an exact optimum, or a 2-D grid)."""
    grid = getattr(target.model, "discretizer", None)
    return target.optimum is not None or (grid is not None and grid.n_dims == 2)


def _pixels(figure: Any) -> np.ndarray:
    """The figure rendered at :data:`PICTURE_DPI`, as RGBA bytes ``(height, width, 4)``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    figure.set_dpi(PICTURE_DPI)
    canvas = FigureCanvasAgg(figure)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba()).copy()


class Painter:
    """Draws the pictures of one target's submissions, the optimal half rendered once.

    :param target: the target, whose model holds each submission's table in turn
    """

    def __init__(self, target: GradingTarget) -> None:
        from tabular_sb3.plotting.toy_text_maps import model_layout

        self.target = target
        self.layout = model_layout(target.model) if target.optimum is not None else None
        self._optimal: np.ndarray | None = None

    def _half(self, layout: Any, optimum: Any, title: str, greedy: bool) -> np.ndarray:
        from tabular_sb3.plotting.toy_text import toy_text_axes
        from tabular_sb3.plotting.toy_text_maps import draw_greedy_side, draw_optimal_side

        figure, ((ax, cax),) = toy_text_axes(layout, 1, suptitle=True)
        if greedy:
            q_values = np.asarray(self.target.model.q_values(np.arange(layout.n_states)), dtype=np.float64)
            draw_greedy_side(ax, cax, layout, q_values, optimum)
        else:
            draw_optimal_side(ax, cax, layout, optimum)
        figure.suptitle(title, y=1.0 - 0.08 / figure.get_figheight(), va="top")
        return _pixels(figure)

    def picture(self, title: str) -> bytes:
        """The PNG of the table the target's model holds now.

        :param title: the picture's title (the submission's name)
        """
        layout, optimum = self.layout, self.target.optimum
        if layout is None or optimum is None:
            from tabular_sb3.plotting import plot_policy_map

            model, named = self.target.model, f"{title}: greedy policy"
            image = _pixels(plot_policy_map(model, mask_unvisited=False, title=named))
        else:
            if self._optimal is None:
                named = f"The optimum (gamma = {self.target.gamma:g})"
                self._optimal = self._half(layout, optimum, named, greedy=False)
            image = np.hstack([self._half(layout, optimum, title, greedy=True), self._optimal])
        from matplotlib.image import imsave

        buffer = io.BytesIO()
        # zlib's fastest level: a third of the time of the default's, a quarter more bytes.
        imsave(buffer, image, format="png", pil_kwargs={"compress_level": 1})
        return buffer.getvalue()

    def write(self, path: pathlib.Path, title: str) -> None:
        """Draw the table the target's model holds and write it to ``path`` as a PNG.

        :param path: the PNG file
        :param title: the picture's title (the submission's name)
        """
        content = self.picture(title)
        write_atomically(path, lambda file: file.write(content))
