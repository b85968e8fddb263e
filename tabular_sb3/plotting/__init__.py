"""Pictures of a tabular model: value and greedy-policy maps, state visits and learning curves.

This package needs matplotlib, the ``plot`` extra: ``pip install "tabular-sb3[plot]"``. The rest of the
package never imports it, so training runs without matplotlib.

Every function draws into ``ax`` when one is given (to put several plots in one figure) and otherwise
into a new figure, and returns the figure. Figures are :class:`matplotlib.figure.Figure` objects made
without pyplot, so they work headless and never pile up in pyplot's list of open figures; save one
with ``fig.savefig("value.png")``.

The maps are drawn over the model's grid (``model.discretizer``) with the real axis values: each cell
spans its bin's bounds. Q-values are read through ``model.q_values`` at the cell centres, so a model
that represents its values some other way (tile coding, say) can be drawn over any grid given as
``discretizer=``.

The package: :mod:`~tabular_sb3.plotting.grid` (the grid and the values read at its cells),
:mod:`~tabular_sb3.plotting.maps`, :mod:`~tabular_sb3.plotting.curves` and
:mod:`~tabular_sb3.plotting.callback`.
"""

from __future__ import annotations

# Checked first, so that a missing matplotlib is named with the extra that installs it.
try:
    import matplotlib  # noqa: F401
except ImportError as error:
    raise ModuleNotFoundError(
        'tabular_sb3.plotting needs matplotlib, which the "plot" extra installs: '
        'pip install "tabular-sb3[plot]"',
        name="matplotlib",
    ) from error

from tabular_sb3.plotting.callback import TabularFigureCallback
from tabular_sb3.plotting.curves import plot_learning_curve, plot_success_rate
from tabular_sb3.plotting.grid import grid_q_values
from tabular_sb3.plotting.maps import plot_policy_map, plot_value_map, plot_visit_map

__all__ = [
    "TabularFigureCallback",
    "grid_q_values",
    "plot_learning_curve",
    "plot_policy_map",
    "plot_success_rate",
    "plot_value_map",
    "plot_visit_map",
]
