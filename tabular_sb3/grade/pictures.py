"""A graded submission's picture: its greedy policy, beside the optimal one where there is one.

- FrozenLake, CliffWalking, Taxi (an exact optimum): the greedy policy over its state values, the
  states where it is not optimal outlined, beside the optimal actions over V*
  (:func:`~tabular_sb3.plotting.toy_text_maps.plot_policy_comparison`);
- a 2-D grid (MountainCar under a preset): the greedy policy map over the real axes
  (:func:`~tabular_sb3.plotting.plot_policy_map`);
- anything else: no picture.

Needs matplotlib (the ``plot`` extra); every PNG is written through
:func:`~tabular_sb3.common.files.write_atomically`.
"""

from __future__ import annotations

import pathlib
import re
from typing import Any

from tabular_sb3.common.files import write_atomically
from tabular_sb3.grade.target import GradingTarget

__all__ = ["PICTURE_DPI", "can_draw", "picture_name", "write_picture"]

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


def _figure(target: GradingTarget, title: str) -> Any:
    from tabular_sb3.plotting import plot_policy_map
    from tabular_sb3.plotting.toy_text_maps import model_layout, plot_policy_comparison

    model = target.model
    layout = model_layout(model)
    if target.optimum is not None and layout is not None:
        return plot_policy_comparison(model, target.optimum, layout=layout, title=title)
    figure = plot_policy_map(model, mask_unvisited=False, title=f"{title}: greedy policy")
    return figure


def write_picture(target: GradingTarget, path: pathlib.Path, title: str) -> None:
    """Draw the table the target's model holds and write it to ``path`` as a PNG.

    :param target: the target, its model holding the submission's table
    :param path: the PNG file
    :param title: the picture's title (the submission's name)
    """
    figure = _figure(target, title)
    write_atomically(path, lambda file: figure.savefig(file, format="png", dpi=PICTURE_DPI))
