"""The one module of argument checks of the tabular algorithms: what the constructor, ``learn``,
``load`` and ``set_parameters`` check and resolve before anything of the model changes (the env,
which a preset builds from an env id, and the hyperparameters' defaults). Messages name the class
in use.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import VectorEnv
from stable_baselines3.common.base_class import maybe_make_env
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import GymEnv, Schedule
from stable_baselines3.common.utils import ConstantSchedule, LinearSchedule, check_for_correct_spaces

from tabular_sb3.common import masks
from tabular_sb3.common.checks import MAX_VISITS, check_int, check_range, shown
from tabular_sb3.common.env_spec import EnvSpec
from tabular_sb3.common.presets import get_preset
from tabular_sb3.common.schedules import check_schedule, check_step_size
from tabular_sb3.common.table_spaces import check_spaces
from tabular_sb3.common.tabular.masked_vector import vector_mask_source
from tabular_sb3.common.tabular.policies import TabularPolicy
from tabular_sb3.common.tabular.vector_path import vector_env_for_table
from tabular_sb3.common.tile_coding import find_tile_coder
from tabular_sb3.common.wrappers import describe_grid_difference, find_discretizer

__all__ = [
    "DEFAULTS",
    "EXPLORATION_ARGUMENTS",
    "LOAD_OVERRIDES",
    "check_env",
    "check_learn_arguments",
    "check_load_overrides",
    "check_masks_supported",
    "check_plain_arguments",
    "check_tile_coding",
    "exploration_schedule",
    "hyperparameters",
    "parameters_dict",
    "refuse_extra_arguments",
    "resolve_env",
    "split_policy_and_env",
]

# DQN arguments that only make sense with a replay buffer or a network.
DQN_ONLY_ARGUMENTS = frozenset(
    {
        "buffer_size",
        "learning_starts",
        "batch_size",
        "tau",
        "train_freq",
        "gradient_steps",
        "replay_buffer_class",
        "replay_buffer_kwargs",
        "optimize_memory_usage",
        "n_steps",
        "target_update_interval",
        "max_grad_norm",
    }
)
EXPLORATION_ARGUMENTS = frozenset(
    {"exploration_fraction", "exploration_initial_eps", "exploration_final_eps"}
)
# What load(**kwargs) may change: the constructor's hyperparameters, checked by the constructor.
LOAD_OVERRIDES = EXPLORATION_ARGUMENTS | {
    "learning_rate",
    "gamma",
    "trace_lambda",
    "verbose",
    "tensorboard_log",
    "seed",
}
# Library defaults; an env id's preset overrides them, and explicit arguments override both.
DEFAULTS: dict[str, Any] = {
    "learning_rate": 0.1,
    "gamma": 0.99,
    "exploration_fraction": 0.1,
    "exploration_initial_eps": 1.0,
    "exploration_final_eps": 0.05,
    "q_init": 0.0,
    "trace_lambda": 0.0,
}
NETWORK_POLICIES = frozenset({"MlpPolicy", "CnnPolicy", "MultiInputPolicy"})


def split_policy_and_env(policy: Any, env: Any, aliases: Any, name: str) -> tuple[Any, Any]:
    """Apply the dispatch rule: the first argument is a policy only if it names one.

    :param policy: the constructor's first argument
    :param env: its ``env`` argument
    :param aliases: the class's ``policy_aliases``
    :param name: the class name, for the messages
    :return: the policy and the env
    """
    if isinstance(policy, type):
        if not issubclass(policy, TabularPolicy):
            raise TypeError(f"policy must be TabularPolicy or a subclass of it, got {policy.__name__}")
        return policy, env
    if isinstance(policy, str) and policy in aliases:
        return policy, env
    if isinstance(policy, str) and policy in NETWORK_POLICIES:
        raise TypeError(
            f"{policy!r} is a neural-network policy; {name}'s policy is 'TabularPolicy', "
            f"and it can be left out: {name}(env)"
        )
    if env is not None:
        raise TypeError(
            f"{name} got an env twice: {policy!r} as its first argument (it is not a policy) and env={env!r}"
        )
    return "TabularPolicy", policy


def resolve_env(
    env: GymEnv | VectorEnv | str | None, preset: str | None, verbose: int, name: str
) -> tuple[GymEnv | None, EnvSpec | None, dict[str, Any]]:
    """Build the env, and find its spec and preset hyperparameters.

    An env id with a preset is built by the preset (discretizer and all); an id without one goes
    through ``gym.make`` as in SB3; an env object is used as it is.

    :param env: the constructor's env: an env, a vector env, an env id or None
    :param preset: the preset's name, only with an env id
    :param verbose: print the preset's description from 1
    :param name: the class name, for the messages
    :return: the env, its spec (for an env id) and the preset's hyperparameters
    """
    if env is None or not isinstance(env, str):
        if preset is not None:
            raise TypeError(f"preset={preset!r} needs an env id, e.g. {name}('MountainCar-v0', preset=...)")
        if env is None:
            return None, None, {}
        adapted: GymEnv = vector_env_for_table(env)
        try:
            check_spaces(adapted.observation_space, adapted.action_space)
        except TypeError as error:
            raise TypeError(f"{error}{preset_hint(adapted, name)}") from None
        return adapted, None, {}
    found = get_preset(env, preset or "default")
    if found is None:
        if preset is not None:
            raise ValueError(f"{env} has no presets, so preset={preset!r} cannot apply")
        made = maybe_make_env(env, verbose)
        if not isinstance(made.action_space, spaces.Discrete):
            raise TypeError(f"{name} needs a Discrete action space, and {env} has {made.action_space}")
        if isinstance(made.observation_space, spaces.Box):
            raise TypeError(
                f"{env} has a Box observation space ({made.observation_space}) and no preset: "
                f"discretize it, e.g. {name}(DiscretizeObservation(gym.make({env!r}), bins=10))"
            )
        check_spaces(made.observation_space, made.action_space)
        return made, EnvSpec(env_id=env), {}
    spec = found.env_spec()
    if verbose >= 1:
        print(f"Creating {env} with its {found.name!r} preset: {found.description}")
    try:
        made = spec.make_env(render_mode="rgb_array")
    except TypeError:
        made = spec.make_env()
    return made, spec, dict(found.hyperparameters)


def hyperparameters(
    given: dict[str, Any], preset_values: dict[str, Any], algorithm: str, supports_traces: bool
) -> dict[str, Any]:
    """The constructor's hyperparameters: explicit ones over the preset's over the library's, checked.

    :param given: the constructor's arguments (None: not given)
    :param preset_values: the preset's hyperparameters
    :param algorithm: the class name, for the messages
    :param supports_traces: whether ``trace_lambda > 0`` is allowed (else a preset's is dropped)
    :return: every hyperparameter of :data:`DEFAULTS`, ``q_init`` as :func:`check_q_init` returns it
    """
    values = {**DEFAULTS, **preset_values, **{k: v for k, v in given.items() if v is not None}}
    if not supports_traces:
        values["trace_lambda"] = no_traces(algorithm, given.get("trace_lambda"))
    check_schedule("learning_rate", values["learning_rate"])
    check_step_size("learning_rate", values["learning_rate"])
    check_range("gamma", values["gamma"], 0.0, 1.0)
    for name in ("exploration_fraction", "exploration_initial_eps", "exploration_final_eps", "trace_lambda"):
        check_range(name, values[name], 0.0, 1.0)
    values["q_init"] = check_q_init(values["q_init"])
    return values


def check_plain_arguments(
    verbose: Any, seed: Any, tensorboard_log: Any, policy_kwargs: Any, stats_window_size: Any
) -> None:
    """Refuse the constructor's bad arguments that no preset sets, before anything is built."""
    check_int("verbose", verbose, low=0)
    if seed is not None:
        # SB3's set_random_seed seeds numpy's legacy generator, which takes 32-bit seeds.
        check_int("seed", seed, low=0, high=2**32 - 1)
    if tensorboard_log is not None and not isinstance(tensorboard_log, (str, os.PathLike)):
        raise TypeError(f"tensorboard_log must be a folder path or None, got {tensorboard_log!r}")
    if policy_kwargs is not None and not isinstance(policy_kwargs, dict):
        raise TypeError(f"policy_kwargs must be a dict or None, got {policy_kwargs!r}")
    check_int("stats_window_size", stats_window_size, low=1)


def exploration_schedule(initial: float, final: float, fraction: float) -> Schedule:
    # SB3's LinearSchedule divides by end_fraction, so a zero fraction means "final from the start".
    if fraction == 0.0:
        return ConstantSchedule(final)
    return LinearSchedule(initial, final, fraction)


def preset_hint(env: Any, name: str) -> str:
    """How to build an env whose id has a preset, when the env given was built without it
    (``make_vec_env("CartPole-v1")`` gives raw observations); empty if there is none.

    :param env: the env given
    :param name: the class name, for the message
    """
    try:
        spec = env.get_attr("spec", [0])[0] if hasattr(env, "get_attr") else getattr(env, "spec", None)
    except Exception:  # an env that cannot say: no hint
        return ""
    env_id = getattr(spec, "id", None)
    if not isinstance(env_id, str) or get_preset(env_id) is None:
        return ""
    n_envs = getattr(env, "num_envs", 1)
    return (
        f"; {env_id} has a preset that discretizes it: use {name}({env_id!r}), or for SB3's VecEnv "
        f"make_vec_env({name}({env_id!r}).make_env, n_envs={n_envs})"
    )


def check_env(model: Any, env: Any) -> None:
    """Refuse an env whose spaces, discretizer or tile coder differ from the model's; a space
    mismatch points to the preset's env (SB3's ``check_for_correct_spaces`` message first).

    :param model: the model
    :param env: the new env (a VecEnv)
    """
    try:
        check_for_correct_spaces(env, model.observation_space, model.action_space)
    except ValueError as error:
        raise ValueError(f"{error}{preset_hint(env, type(model).__name__)}") from None
    if model.tile_coder is not None:
        coder = find_tile_coder(env)
        if coder != model.tile_coder:
            raise ValueError(
                f"the env's TileCoding ({coder!r}) differs from the model's ({model.tile_coder!r})"
            )
    if model.discretizer is None:
        return
    found = find_discretizer(env)
    if found is None:
        raise ValueError(
            f"the model was trained through DiscretizeObservation ({model.discretizer!r}), "
            "but the env has no DiscretizeObservation"
        )
    if found != model.discretizer:
        difference = describe_grid_difference(model.discretizer.config(), found.config())
        raise ValueError(f"the env's DiscretizeObservation differs from the model's: {difference}")


def refuse_extra_arguments(kwargs: dict[str, Any], name: str) -> None:
    """Refuse keyword arguments the constructor does not take, naming DQN's that a table has no use for."""
    if not kwargs:
        return
    dqn_only = sorted(set(kwargs) & DQN_ONLY_ARGUMENTS)
    if dqn_only:
        raise TypeError(
            f"{name} has no replay buffer or network, so it does not take DQN's {', '.join(dqn_only)}"
        )
    raise TypeError(f"{name} got unexpected keyword arguments: {', '.join(sorted(kwargs))}")


def check_load_overrides(kwargs: dict[str, Any]) -> None:
    """Refuse ``load(**kwargs)`` names that ``load`` cannot change."""
    unknown = set(kwargs) - LOAD_OVERRIDES - {"policy_kwargs"}
    if unknown:
        raise TypeError(f"load() cannot change {sorted(unknown)}; it can change {sorted(LOAD_OVERRIDES)}")


def parameters_dict(params: dict[str, Any], exact_match: bool) -> dict[str, np.ndarray]:
    """The arrays of a ``set_parameters`` dict, ``{"policy": {"q_table": ..., "visits": ...}}``."""
    if set(params) != {"policy"} or not isinstance(params["policy"], dict):
        raise ValueError(
            f"parameters must be {{'policy': {{'q_table': ..., 'visits': ...}}}}, got keys {sorted(params)}"
        )
    given = params["policy"]
    unknown = set(given) - {"q_table", "visits"}
    if unknown or (exact_match and set(given) != {"q_table", "visits"}):
        raise ValueError(f"policy parameters must be 'q_table' and 'visits', got {sorted(given)}")
    return {name: np.asarray(array) for name, array in given.items()}


def check_learn_arguments(
    model: Any,
    total_timesteps: Any,
    log_interval: Any,
    callback: Any,
    tb_log_name: Any,
    reset_num_timesteps: Any,
    progress_bar: Any,
) -> None:
    """Refuse ``learn``'s bad arguments before anything of the model changes."""
    name = type(model).__name__
    # Counters are int64 in numpy and in the model file: a total that could not be counted is refused.
    check_int("total_timesteps", total_timesteps, low=1, high=MAX_VISITS)
    if log_interval is not None:
        check_int("log_interval", log_interval, low=1)
    if model.env is None:
        raise ValueError(
            f"learn() needs an environment: pass one to {name}(env) or {name}.load(path, env=env), "
            "or call model.set_env(env)"
        )
    callbacks = callback if isinstance(callback, list) else [callback]
    for item in callbacks:
        if item is not None and not isinstance(item, BaseCallback) and not callable(item):
            raise TypeError(
                "callback must be a BaseCallback, a list of them, a callable(locals, globals) or None, "
                f"got {type(item).__name__} {shown(item)}"
            )
    if not isinstance(tb_log_name, str):
        raise TypeError(f"tb_log_name must be a str, got {type(tb_log_name).__name__} {shown(tb_log_name)}")
    for argument, value in (("reset_num_timesteps", reset_num_timesteps), ("progress_bar", progress_bar)):
        if not isinstance(value, (bool, np.bool_)):
            raise TypeError(f"{argument} must be a bool, got {type(value).__name__} {shown(value)}")
    if not reset_num_timesteps and model.num_timesteps + total_timesteps > MAX_VISITS:
        raise ValueError(
            f"total_timesteps={total_timesteps} added to num_timesteps={model.num_timesteps} passes 2**62"
        )


def no_traces(algorithm: str, trace_lambda: Any) -> float:
    """0.0 for an algorithm without eligibility traces, refusing an explicit lambda above 0."""
    if trace_lambda is not None:
        check_range("trace_lambda", trace_lambda, 0.0, 1.0)
        if trace_lambda > 0.0:
            raise ValueError(
                f"{algorithm} has no eligibility traces: trace_lambda must be 0, got {trace_lambda} "
                "(TabularQ and TabularSARSA take trace_lambda > 0)"
            )
    return 0.0


def check_q_init(q_init: Any) -> float | tuple[float, float]:
    if isinstance(q_init, (tuple, list)):
        if len(q_init) != 2:
            raise ValueError(f"q_init must be a number or a (low, high) pair, got {q_init!r}")
        low, high = q_init
        check_range("q_init low", low, -np.inf, None)
        check_range("q_init high", high, -np.inf, None)
        if low > high:
            raise ValueError(f"q_init must have low <= high, got ({low}, {high})")
        if not np.isfinite(float(high) - float(low)):
            raise ValueError(f"q_init's range ({low}, {high}) is wider than a float can hold")
        return float(low), float(high)
    check_range("q_init", q_init, -np.inf, None)
    return float(q_init)


def check_masks_supported(model: Any, use_masking: bool | str, on_vector_env: bool) -> None:
    """Refuse, before ``learn`` changes anything, an env with action masks (under ``use_masking``)
    for an algorithm whose rule does not keep its bootstraps to the valid actions.

    :param model: the model about to learn (its class's ``supports_masks``)
    :param use_masking: ``learn``'s checked choice
    :param on_vector_env: whether the env is a Gymnasium vector env's adapter
    :raises ValueError: naming ``use_masking=False``
    """
    if type(model).supports_masks:
        return
    env = model.env
    source = vector_mask_source(env, use_masking) if on_vector_env else masks.mask_source(env, use_masking)
    if source is not None:
        raise ValueError(
            f"{type(model).__name__} does not learn under action masks yet, and the env has them: "
            "call learn(..., use_masking=False) to ignore them"
        )


def check_tile_coding(model: Any) -> None:
    """Refuse tile-coded observations for an algorithm that learns on one state per observation
    (its class's ``supports_tile_coding`` is False: Dyna-Q's model of each pair's next state).

    :param model: the model whose table was just built
    :raises ValueError: naming ``DiscretizeObservation`` as the way out
    """
    if not type(model).supports_tile_coding and (model.policy.tiled or model.tile_coder is not None):
        raise ValueError(
            f"{type(model).__name__} needs discrete states (observations or a grid): a tile-coded "
            "observation is several overlapping tiles, not one state; use DiscretizeObservation "
            "instead of TileCoding"
        )
