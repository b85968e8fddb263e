"""rl-zoo3 launcher: ``python -m tabular_sb3.zoo {train,enjoy,record_video} --algo tabular_q ...``.

rl-zoo3's scripts accept only the ``--algo`` names in ``rl_zoo3.utils.ALGOS``, so this puts the
registry's algorithms there (:func:`register`), then runs rl-zoo3's own script in this process
with the package's hyperparameter files (the ``zoo`` extra; ``docs/guide/zoo.md`` lists what else
the launcher does and why).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.resources
import io
import pathlib
import runpy
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

import torch as th
from gymnasium.vector import VectorEnv
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.common.utils import ConstantSchedule, LinearSchedule

from tabular_sb3.algorithms import TABULAR_ALGORITHMS, get_algorithm
from tabular_sb3.common.schedules import (
    ExponentialSchedule,
    PerVisitStepSize,
    schedule_from_json,
    schedule_to_json,
)
from tabular_sb3.common.tabular.base import TabularAlgorithm
from tabular_sb3.extras import MissingExtraError, require
from tabular_sb3.tabular_q import TabularQ

__all__ = [
    "ALGO",
    "ENTRY_POINTS",
    "YML_SCHEDULES",
    "ZooTabularQ",
    "hyperparams_path",
    "learning_rate_from_yml",
    "main",
    "register",
    "zoo_algorithm",
]

ALGO = "tabular_q"
"""The name TabularQ has in rl-zoo3's algorithm table, its ``--algo`` value and run folders; the
other registry algorithms have their registry names."""
ENTRY_POINTS = ("train", "enjoy", "record_video")
"""The rl-zoo3 scripts the launcher runs."""
YML_SCHEDULES: dict[str, Callable[..., Schedule]] = {
    "PerVisitStepSize": PerVisitStepSize,
    "ExponentialSchedule": ExponentialSchedule,
    "LinearSchedule": LinearSchedule,
    "ConstantSchedule": ConstantSchedule,
}
"""The schedule classes a yml ``learning_rate`` may name: a closed list, nothing is imported by name."""
_LINEAR_PREFIX = "lin_"
# What rl-zoo3's enjoy and record_video put in custom_objects, for SB3 files whose pickled
# schedules no longer unpickle.
_ZOO_CUSTOM_OBJECTS = ("learning_rate", "lr_schedule", "clip_range")


def learning_rate_from_yml(value: Any) -> float | Schedule:
    """The TabularQ ``learning_rate`` a yml value (or a ``-params learning_rate:...``) stands for.

    rl-zoo3 turns ``"lin_0.5"`` into a closure-like object that TabularQ refuses, since a model file
    could not store it, and it refuses a mapping outright; so the launcher converts the value
    before rl-zoo3 sees it:

    - a number: that constant step size;
    - ``"lin_X"``: rl-zoo3's linear decay from X to 0 over training, as SB3's
      ``LinearSchedule(X, 0.0, 1.0)``, which takes the same values and saves as JSON;
    - a mapping of one class name from :data:`YML_SCHEDULES` to its keyword arguments, e.g.
      ``{PerVisitStepSize: {initial: 0.5, power: 1.0, offset: 500}}``: that schedule.

    :param value: the yml value
    :return: a number or a schedule that TabularQ saves
    :raises ValueError: for anything else, naming the forms above

    >>> learning_rate_from_yml("lin_0.5")(0.5)
    0.25
    >>> learning_rate_from_yml({"PerVisitStepSize": {"initial": 0.5, "offset": 500}})
    PerVisitStepSize(initial=0.5, power=1.0, floor=0.0, offset=500.0)
    """
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, str):
        return _linear_from_string(value)
    if isinstance(value, Mapping) and len(value) == 1:
        ((name, kwargs),) = value.items()
        if name in YML_SCHEDULES and (kwargs is None or isinstance(kwargs, Mapping)):
            try:
                schedule = YML_SCHEDULES[name](**(kwargs or {}))
                # What the model file could not load back (e.g. end_fraction=0) is refused now.
                schedule_from_json(schedule_to_json(schedule))
            except (TypeError, ValueError) as error:
                raise ValueError(f"learning_rate: {name}({dict(kwargs or {})}) is invalid: {error}") from None
            return schedule
    raise ValueError(
        f"learning_rate must be a number, 'lin_X' or a mapping of one of {sorted(YML_SCHEDULES)} to its "
        f"keyword arguments (e.g. {{PerVisitStepSize: {{initial: 0.5, offset: 500}}}}), got {value!r}"
    )


def _linear_from_string(text: str) -> Schedule:
    number = text[len(_LINEAR_PREFIX) :] if text.startswith(_LINEAR_PREFIX) else None
    try:
        start = float(number) if number is not None else None
    except ValueError:
        start = None
    if start is None or not start > 0.0 or start == float("inf"):
        raise ValueError(
            f"learning_rate: {text!r} is not 'lin_X' with X > 0 (rl-zoo3's linear decay from X to 0); "
            "give a number or a schedule mapping instead"
        )
    return LinearSchedule(start, 0.0, 1.0)


class ZooTabularQ(TabularQ):
    """TabularQ as rl-zoo3's scripts build and load it; its files are TabularQ files.

    The launcher puts this class in rl-zoo3's table: it is :class:`~tabular_sb3.TabularQ` with a
    :meth:`load` that takes what rl-zoo3 passes. A model it saves is an ordinary TabularQ file,
    which ``TabularQ.load`` reads.
    """

    @classmethod
    def load(
        cls,
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | VectorEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        max_table_bytes: int | None = None,
        **kwargs: Any,
    ) -> ZooTabularQ:
        """``TabularQ.load``, less two things rl-zoo3 passes that do not apply to a table.

        - ``enjoy`` and ``record_video`` pass ``custom_objects={"learning_rate": 0.0,
          "lr_schedule": ..., "clip_range": ...}``, which SB3 needs for files whose pickled
          schedules no longer unpickle. A TabularQ file stores its schedules as JSON, and TabularQ
          refuses a zero step size, so these entries are dropped: the file's own values are kept.
        - ``train -i`` (continue training) passes every hyperparameter of the yml as an override;
          ``q_init`` only says how a new table starts, so it is dropped: the loaded table is kept.

        :param path: the model file
        :param env: as in ``TabularQ.load``
        :param device: as in ``TabularQ.load``
        :param custom_objects: as in ``TabularQ.load``, less the entries above
        :param print_system_info: as in ``TabularQ.load``
        :param force_reset: as in ``TabularQ.load``
        :param max_table_bytes: as in ``TabularQ.load``
        :param kwargs: as in ``TabularQ.load``, less ``q_init``
        :return: the model
        """
        kept = _kept_custom_objects(custom_objects)
        kwargs.pop("q_init", None)
        return super().load(
            path,
            env=env,
            device=device,
            custom_objects=kept,
            print_system_info=print_system_info,
            force_reset=force_reset,
            max_table_bytes=max_table_bytes,
            **kwargs,
        )


def _kept_custom_objects(custom_objects: dict[str, Any] | None) -> dict[str, Any]:
    """``custom_objects`` less what rl-zoo3 passes for SB3's pickled schedules (see ZooTabularQ.load)."""
    return {key: value for key, value in (custom_objects or {}).items() if key not in _ZOO_CUSTOM_OBJECTS}


_ZOO_CLASSES: dict[type[TabularAlgorithm], type[TabularAlgorithm]] = {TabularQ: ZooTabularQ}


def zoo_algorithm(name: str) -> type[TabularAlgorithm]:
    """The class the launcher puts in rl-zoo3's table for a registry algorithm.

    ``tabular_q`` gets :class:`ZooTabularQ`; another algorithm ``Class`` gets ``ZooClass``, a
    subclass whose ``load`` drops what ZooTabularQ's drops. Its files are ``Class`` files.

    :param name: a registry name
    :raises ValueError: for a name the registry does not hold
    """
    algorithm = get_algorithm(name)
    if algorithm not in _ZOO_CLASSES:

        def load(cls: type[TabularAlgorithm], path: Any, *args: Any, **kwargs: Any) -> TabularAlgorithm:
            kwargs["custom_objects"] = _kept_custom_objects(kwargs.get("custom_objects"))
            kwargs.pop("q_init", None)
            # The algorithm's own load, given the subclass, as super().load would be.
            return algorithm.load.__func__(cls, path, *args, **kwargs)  # type: ignore[attr-defined]

        attributes = {
            "load": classmethod(load),
            "__module__": __name__,
            "__doc__": f"{algorithm.__name__} for rl-zoo3.",
        }
        _ZOO_CLASSES[algorithm] = type(f"Zoo{algorithm.__name__}", (algorithm,), attributes)
    return _ZOO_CLASSES[algorithm]


def _zoo(module: str) -> Any:
    return require(module, "zoo", "python -m tabular_sb3.zoo")


def register() -> None:
    """Add every registry algorithm to rl-zoo3's algorithm table under its name (:func:`zoo_algorithm`:
    ``tabular_q`` is :class:`ZooTabularQ`).

    ``rl_zoo3.ALGOS`` and ``rl_zoo3.utils.ALGOS`` are one dict, which every rl-zoo3 script reads
    when it parses its arguments, so this must run first.

    :raises MissingExtraError: without rl-zoo3 (the ``zoo`` extra)
    """
    table = _zoo("rl_zoo3.utils").ALGOS
    for name in TABULAR_ALGORITHMS:
        table[name] = zoo_algorithm(name)


@contextlib.contextmanager
def hyperparams_path(algo: str = ALGO) -> Iterator[pathlib.Path]:
    """The package's ``ALGO.yml`` as a file path, for rl-zoo3's ``--conf-file``: ``tabular_q.yml``
    for an algorithm without a yml of its own (it takes TabularQ's presets too).

    :param algo: a registry name
    :raises ValueError: for a name the registry does not hold
    """
    get_algorithm(algo)
    folder = importlib.resources.files("tabular_sb3") / "hyperparams"
    resource = folder / f"{algo}.yml"
    if not resource.is_file():
        resource = folder / f"{ALGO}.yml"
    with importlib.resources.as_file(resource) as path:
        yield path


def _experiment_manager_class() -> type:
    """rl-zoo3's ``ExperimentManager``, converting TabularQ's yml values (see the module docstring).

    Built on demand, since rl-zoo3 is optional; used for the registry's algorithms only.
    """
    manager: Any = _zoo("rl_zoo3.exp_manager").ExperimentManager

    class TabularExperimentManager(manager):
        def _preprocess_hyperparams(self, hyperparams: dict[str, Any]) -> Any:
            # Taken out first: rl-zoo3 refuses a mapping and turns "lin_X" into an unsavable closure.
            learning_rate = hyperparams.pop("learning_rate", None)
            processed, *rest = super()._preprocess_hyperparams(hyperparams)
            if learning_rate is not None:
                processed["learning_rate"] = learning_rate_from_yml(learning_rate)
            if self._eval_env_kwargs_args is None:
                self.eval_env_kwargs = self.env_kwargs
            return (processed, *rest)

    return TabularExperimentManager


def _train_options(arguments: list[str]) -> argparse.Namespace:
    """The few train options the launcher looks at; rl-zoo3 parses them all again."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--algo", default="ppo")
    pre.add_argument("-conf", "--conf-file", default=None)
    pre.add_argument("-optimize", "--optimize-hyperparameters", action="store_true")
    return pre.parse_known_args(arguments)[0]


def _run_train(arguments: list[str]) -> int:
    train_module = _zoo("rl_zoo3.train")
    options = _train_options(arguments)
    if options.algo not in TABULAR_ALGORITHMS:
        _with_argv("train", arguments, train_module.train)
        return 0
    if options.optimize_hyperparameters:
        print(
            f"error: rl-zoo3's -optimize has no search space for {options.algo}; use tabular-sb3 tune "
            f"ENV_ID --algo {options.algo} (see the guide's rl-zoo3 page)",
            file=sys.stderr,
        )
        return 2
    with contextlib.ExitStack() as stack:
        if options.conf_file is None:
            conf = stack.enter_context(hyperparams_path(options.algo))
            arguments = [*arguments, "--conf-file", str(conf)]
        # rl-zoo3's train() builds `ExperimentManager` by its name in rl_zoo3.train.
        original = train_module.ExperimentManager
        train_module.ExperimentManager = _experiment_manager_class()
        stack.callback(setattr, train_module, "ExperimentManager", original)
        _with_argv("train", arguments, train_module.train)
    return 0


def _with_argv(script: str, arguments: list[str], run: Callable[[], Any]) -> None:
    """Run an rl-zoo3 script, which parses ``sys.argv``, with ``arguments``."""
    saved = sys.argv
    sys.argv = [f"tabular_sb3.zoo {script}", *arguments]
    try:
        run()
    finally:
        sys.argv = saved


def _usage() -> str:
    return (
        "usage: python -m tabular_sb3.zoo {train,enjoy,record_video} --algo tabular_q --env ENV_ID [...]\n"
        f"Runs rl-zoo3's script of that name with the tabular algorithms registered as --algo "
        f"{', '.join(TABULAR_ALGORITHMS)}; the other options are rl-zoo3's (python -m tabular_sb3.zoo "
        "train --help lists them)."
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run an rl-zoo3 script with the registry's algorithms registered.

    :param argv: the script's name (``train``, ``enjoy`` or ``record_video``), then its arguments
        (default: ``sys.argv[1:]``)
    :return: the exit code (rl-zoo3's scripts exit through ``SystemExit`` on bad arguments)
    """
    arguments = list(sys.argv[1:] if argv is None else argv)
    if not arguments or arguments[0] in ("-h", "--help"):
        print(_usage())
        return 0 if arguments else 2
    script, rest = arguments[0], arguments[1:]
    if script not in ENTRY_POINTS:
        print(
            f"error: unknown script {script!r}; choose from {', '.join(ENTRY_POINTS)}\n{_usage()}",
            file=sys.stderr,
        )
        return 2
    try:
        register()
        if script == "train":
            return _run_train(rest)
        if script == "enjoy":
            _with_argv(script, rest, _zoo("rl_zoo3.enjoy").enjoy)
        else:
            # record_video keeps its code under `if __name__ == "__main__":`: run it as a script.
            _with_argv(script, rest, lambda: runpy.run_module("rl_zoo3.record_video", run_name="__main__"))
    except MissingExtraError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # the docs' doctest walk imports every module: do not run there
    raise SystemExit(main())
