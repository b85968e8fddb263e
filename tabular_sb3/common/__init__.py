"""The building blocks below the algorithm: they import nothing of ``tabular_q`` or the applications.

- the grid: :mod:`.grid` (its parts, parsed and checked), :mod:`.grid_config`, :mod:`.grid_batch`,
  :mod:`.discretizer` (``Discretizer``) and the wrappers around it, :mod:`.wrappers` and
  :mod:`.vector_wrappers`;
- :mod:`.tile_coding`, :mod:`.schedules`, :mod:`.presets`;
- the callbacks that drive TabularQ and DQN alike, :mod:`.callbacks` and :mod:`.eval_callback`;
- :mod:`.checks` (argument checks) and :mod:`.files` (atomic file writes).
"""
