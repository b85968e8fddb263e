"""What a compare run writes to TensorBoard besides SB3's and the evaluation callback's scalars.

- TabularQ's table as pictures at the last evaluation (:class:`EvalFigures`): the value map, the greedy
  policy and the visit counts, drawn by :mod:`tabular_sb3.plotting`, under ``tabular/`` in the
  Images tab, at the step of the evaluation's ``eval/`` scalars.
- The final evaluation (:func:`log_final_evaluation`): ``eval/final_mean_reward`` and
  ``eval/final_std_reward`` (and ``eval/final_success_rate``), at the run's last step.
"""

from __future__ import annotations

import glob
import pathlib
import re
import shutil
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Figure as LoggerFigure
from stable_baselines3.common.logger import TensorBoardOutputFormat

__all__ = [
    "FIGURE_DRAWS",
    "FIGURE_TAGS",
    "EvalFigures",
    "log_final_evaluation",
    "remove_earlier_attempts",
    "table_maps",
]

FIGURE_TAGS = ("tabular/value", "tabular/policy", "tabular/visits")
# Figures go to TensorBoard only, as TabularFigureCallback logs them.
_NOT_TENSORBOARD = ("stdout", "log", "json", "csv")
# Smaller than plotting's default figure, at a screen's resolution: TensorBoard shows them small.
_FIGURE_SIZE = (5.2, 3.9)
_FIGURE_DPI = 80
#: The most evaluations whose maps :class:`EvalFigures` draws in a run: the last one only, since
#: three maps cost more than a TabularQ run's training on a loaded machine (22 s against 13 s).
FIGURE_DRAWS = 1
Draw = Callable[..., Any]


def _grid(model: Any) -> Any:
    """The grid the maps are drawn over, as plotting chooses it; None for a model without one."""
    discretizer = getattr(model, "discretizer", None)
    if discretizer is not None:
        return discretizer
    coder = getattr(model, "tile_coder", None)
    # plotting draws a tile-coded model over a finer grid of the same dimensions.
    return None if coder is None else coder


def table_maps(model: Any) -> list[tuple[str, Draw, dict[str, Any]]]:
    """The maps of a model's table: ``(name, plotting function, its keyword arguments)``.

    On a 2-D grid (or tiling), the value, the greedy policy and the visits, as
    :class:`~tabular_sb3.plotting.TabularFigureCallback` chooses them. On a grid of more dimensions,
    the visits over the two dimensions with the most bins (CartPole's preset: the pole's angle and
    angular velocity; its cart dimensions have one bin). FrozenLake, CliffWalking and Taxi: the
    three maps on the env's own map. No maps for another table without a grid.

    :param model: a TabularQ
    """
    from tabular_sb3.plotting import plot_policy_map, plot_value_map, plot_visit_map
    from tabular_sb3.plotting.toy_text_maps import model_layout

    grid = _grid(model)
    if grid is None and model_layout(model) is not None:
        # FrozenLake, CliffWalking, Taxi: drawn on the env's map (Taxi's 20 panels in one axes).
        maps: list[tuple[str, Draw, dict[str, Any]]] = [
            ("value", plot_value_map, {}),
            ("policy", plot_policy_map, {}),
        ]
        if getattr(model.policy, "visits", None) is not None:
            maps.append(("visits", plot_visit_map, {}))
        return maps
    if grid is None:
        return []
    bins = [int(n) for n in (grid.bins if hasattr(grid, "bins") else grid.tiles)]
    if len(bins) == 2:
        return [
            ("value", plot_value_map, {}),
            ("policy", plot_policy_map, {}),
            ("visits", plot_visit_map, {}),
        ]
    if len(bins) < 2:
        return []
    finest = sorted(sorted(range(len(bins)), key=lambda d: -bins[d])[:2])
    return [("visits", plot_visit_map, {"dims": (finest[0], finest[1])})]


def _has_tensorboard(callback: BaseCallback) -> bool:
    return any(isinstance(output, TensorBoardOutputFormat) for output in callback.logger.output_formats)


class EvalFigures(BaseCallback):
    """Log a TabularQ's maps (:func:`table_maps`) to TensorBoard after the last evaluation (or a few).

    Given as ``PeriodicEvalCallback(callback_after_eval=...)``: it runs inside the evaluation, so
    its drawing never counts as training time (the runner takes it out of the evaluation's time
    too). The evaluation has already dumped its scalars; the figures are dumped at the same step,
    so the Images tab's slider and the ``eval/`` curves share their steps. Drawing reads the table
    and changes nothing in the model.

    Drawing three maps takes longer than a TabularQ evaluation, so it draws at no more than
    ``draws`` evaluations, not at each: the first one past each equal share of the budget, and the
    last evaluation of the budget in any case (when the budget is not a multiple of the
    evaluations' period, the last share is never reached).

    :param draws: the most evaluations drawn, >= 1 (1: the last one only)
    """

    def __init__(self, draws: int = FIGURE_DRAWS) -> None:
        super().__init__(verbose=0)
        if isinstance(draws, bool) or not isinstance(draws, int) or draws < 1:
            raise ValueError(f"draws must be a positive int, got {draws!r}")
        self.draws = draws
        self.maps: list[tuple[str, Draw, dict[str, Any]]] = []
        self.n_logged = 0
        # After each evaluation, the seconds spent drawing so far: the runner takes them out of
        # the evaluations' wall_time, which measures training and evaluating only.
        self.seconds_after: list[float] = []

    def _init_callback(self) -> None:
        self.maps = table_maps(self.model)

    def _due(self) -> bool:
        """Whether this evaluation is past the next of ``draws`` equal shares of the budget, or the
        budget's last (the evaluation callback's next one is due past the budget)."""
        if self.n_logged >= self.draws:
            return False
        total = max(1, int(getattr(self.model, "_total_timesteps", 0) or 0))
        share = -(-total * (self.n_logged + 1) // self.draws)  # ceil: the last share is the budget
        # PeriodicEvalCallback sets its next step before it evaluates (eval_freq is 1 meanwhile).
        next_due = getattr(self.parent, "_next_due", None)
        by_steps = getattr(self.parent, "eval_every_episodes", None) is None
        last = by_steps and isinstance(next_due, int) and next_due > total
        return self.num_timesteps >= share or last

    def _on_step(self) -> bool:
        started = time.perf_counter()
        if self.maps and _has_tensorboard(self) and self._due():
            self._log_maps()
        spent = time.perf_counter() - started
        self.seconds_after.append((self.seconds_after[-1] if self.seconds_after else 0.0) + spent)
        return True

    def _log_maps(self) -> None:
        from matplotlib.figure import Figure

        for name, draw, kwargs in self.maps:
            figure = Figure(figsize=_FIGURE_SIZE, dpi=_FIGURE_DPI, layout="constrained")
            draw(self.model, ax=figure.add_subplot(), **kwargs)
            self.logger.record(f"tabular/{name}", LoggerFigure(figure, close=True), exclude=_NOT_TENSORBOARD)
        self.logger.dump(self.num_timesteps)
        self.n_logged += 1


def log_final_evaluation(model: BaseAlgorithm, final: Mapping[str, Any]) -> None:
    """Write the final evaluation to the model's logger at its last step, then close the logger.

    :param model: the trained model, whose logger is still the training's
    :param final: the final evaluation's record (``PeriodicEvalCallback.evaluate_once``)
    """
    logger = model.logger
    logger.record("eval/final_mean_reward", float(final["mean_reward"]))
    logger.record("eval/final_std_reward", float(final["std_reward"]))
    logger.record("eval/final_mean_ep_length", float(final["mean_ep_length"]))
    if final.get("success_rate") is not None:
        logger.record("eval/final_success_rate", float(np.float64(final["success_rate"])))
    logger.dump(model.num_timesteps)
    logger.close()


def remove_earlier_attempts(root: pathlib.Path, name: str) -> None:
    """Remove ``root/NAME_N`` folders (N a number): an earlier attempt's logs, which an executed run
    replaces, and which would make SB3 name this attempt ``NAME_2``.

    :param root: the ``tensorboard_log`` folder
    :param name: the run's ``tb_log_name``
    """
    pattern = re.compile(rf"{re.escape(name)}_[0-9]+")
    for path in root.glob(f"{glob.escape(name)}_*"):
        if not pattern.fullmatch(path.name):
            continue
        if path.is_symlink():  # a planted link: removed, never followed (rmtree would refuse it)
            path.unlink()
        elif path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
