"""The maps logged to TensorBoard while training (:class:`TabularFigureCallback`)."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from matplotlib.figure import Figure
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Figure as LoggerFigure
from stable_baselines3.common.logger import TensorBoardOutputFormat

from tabular_sb3.common.discretizer import Discretizer
from tabular_sb3.plotting.grid import (
    _grid_of,
)
from tabular_sb3.plotting.maps import plot_policy_map, plot_value_map, plot_visit_map
from tabular_sb3.plotting.toy_text_maps import model_layout

__all__ = ["TabularFigureCallback"]

_PLOTS = ("value", "policy", "visits")


class TabularFigureCallback(BaseCallback):
    """Log the value, policy and visit maps to TensorBoard as images, every ``every_dumps`` dumps.

    The figures are recorded just before the logger writes (it is wrapped while training), so they
    share the step of the scalars of that dump and appear under TensorBoard's Images tab as
    ``tabular/value``, ``tabular/policy`` and ``tabular/visits``. They go to TensorBoard only
    (SB3's ``Figure``, excluded from stdout, log, json and csv), and are not drawn at all when the
    logger has no TensorBoard output. The model dumps every ``log_interval`` episodes (``learn``'s
    argument), so the maps are logged every ``every_dumps * log_interval`` episodes.

    :param every_dumps: log the figures at every ``every_dumps``-th dump of the logger
    :param plots: which maps to log, among ``"value"``, ``"policy"`` and ``"visits"`` (default: all
        three on a 2-D grid and on the map of FrozenLake, CliffWalking or Taxi, the visits over the
        first two dimensions otherwise)
    :param plot_kwargs: keyword arguments per map, e.g. ``{"visits": {"dims": (2, 3)}}``
    :param discretizer: the grid to draw over (default: the model's)
    :param verbose: verbosity

    >>> from tabular_sb3 import TabularQ
    >>> model = TabularQ("MountainCar-v0", preset="lab", seed=0, tensorboard_log="runs")
    >>> callback = TabularFigureCallback(every_dumps=2)
    >>> model = model.learn(1_000, callback=callback, log_interval=1)  # 5 episodes, 5 dumps
    >>> callback.n_dumps, callback.n_logged
    (5, 2)
    """

    def __init__(
        self,
        every_dumps: int = 10,
        plots: Sequence[str] | None = None,
        plot_kwargs: Mapping[str, Mapping[str, Any]] | None = None,
        discretizer: Discretizer | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if isinstance(every_dumps, bool) or not isinstance(every_dumps, int) or every_dumps < 1:
            raise ValueError(f"every_dumps must be a positive int, got {every_dumps!r}")
        unknown = sorted(set(plots or ()) - set(_PLOTS)) + sorted(set(plot_kwargs or {}) - set(_PLOTS))
        if unknown:
            raise ValueError(f"unknown plots {unknown}: choose among {list(_PLOTS)}")
        self.every_dumps = every_dumps
        self.plots = None if plots is None else tuple(plots)
        self.plot_kwargs = {name: dict(kwargs) for name, kwargs in (plot_kwargs or {}).items()}
        self.discretizer = discretizer
        self.n_dumps = 0
        self.n_logged = 0
        self._chosen: tuple[str, ...] = ()
        self._wrapped: Any = None

    def _on_training_start(self) -> None:
        # A FrozenLake, CliffWalking or Taxi table is drawn on the env's map, without a grid.
        on_map = self.discretizer is None and model_layout(self.model) is not None
        grid = None if on_map else _grid_of(self.model, self.discretizer)  # fail now, not at a dump
        two_dims = grid is None or grid.n_dims == 2
        self._chosen = self.plots if self.plots is not None else (_PLOTS if two_dims else ("visits",))
        logger = self.logger
        original = logger.dump

        def dump(step: int = 0) -> None:
            self.n_dumps += 1
            if self.n_dumps % self.every_dumps == 0:
                self._record_figures(grid)
            original(step)

        # An instance attribute shadows the method for this logger only; removed when training ends.
        logger.dump = dump  # type: ignore[method-assign]
        self._wrapped = logger

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        if self._wrapped is not None:
            del self._wrapped.dump
            self._wrapped = None

    def _record_figures(self, grid: Discretizer | None) -> None:
        if not any(isinstance(output, TensorBoardOutputFormat) for output in self.logger.output_formats):
            return  # nowhere to show them: do not spend time drawing
        draw: dict[str, Callable[..., Figure]] = {
            "value": plot_value_map,
            "policy": plot_policy_map,
            "visits": plot_visit_map,
        }
        for name in self._chosen:
            kwargs: dict[str, Any] = {"discretizer": grid, **self.plot_kwargs.get(name, {})}
            if name == "visits" and grid is not None and grid.n_dims != 2:
                kwargs.setdefault("dims", (0, 1))
            figure = draw[name](self.model, **kwargs)
            self.logger.record(
                f"tabular/{name}",
                LoggerFigure(figure, close=True),
                exclude=("stdout", "log", "json", "csv"),
            )
        self.n_logged += 1
