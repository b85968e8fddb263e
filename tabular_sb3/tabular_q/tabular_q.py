"""TabularQ: Q-learning on a table, as a Stable-Baselines3 algorithm."""

from __future__ import annotations

import io
import os
import pathlib
import sys
import time
from collections import deque
from collections.abc import Iterable
from typing import Any, ClassVar, TypeVar, cast

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from gymnasium.vector import VectorEnv
from stable_baselines3.common.base_class import BaseAlgorithm, maybe_make_env
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import (
    ConstantSchedule,
    LinearSchedule,
    check_for_correct_spaces,
    safe_mean,
)
from stable_baselines3.common.vec_env import VecEnv

from tabular_sb3.common.archive import system_info, write_archive
from tabular_sb3.common.checks import check_int, check_range, shown
from tabular_sb3.common.discretizer import Discretizer
from tabular_sb3.common.env_ids import LoadedEnvSpec
from tabular_sb3.common.presets import EnvSpec, SuccessCriterion, get_preset
from tabular_sb3.common.schedules import PerVisitStepSize, check_schedule, check_step_size, step_size_parts
from tabular_sb3.common.tile_coding import TileCoder, find_tile_coder
from tabular_sb3.common.wrappers import describe_grid_difference, find_discretizer
from tabular_sb3.tabular_q import batched as vector
from tabular_sb3.tabular_q.exploration import EpsilonGreedy
from tabular_sb3.tabular_q.load_state import build_model, model_state_from_data, read_model_file
from tabular_sb3.tabular_q.policies import TabularPolicy, check_spaces
from tabular_sb3.tabular_q.save_schema import excluded_fields, model_to_data
from tabular_sb3.tabular_q.updates import QLearning, TDStats, make_rule
from tabular_sb3.tabular_q.vector_adapter import VectorEnvAdapter

__all__ = ["TabularQ"]

SelfTabularQ = TypeVar("SelfTabularQ", bound="TabularQ")

# DQN arguments that only make sense with a replay buffer or a network.
_DQN_ONLY_ARGUMENTS = frozenset(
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
_EXPLORATION_ARGUMENTS = frozenset(
    {"exploration_fraction", "exploration_initial_eps", "exploration_final_eps"}
)
# What load(**kwargs) may change: the constructor's hyperparameters, checked by the constructor.
_LOAD_OVERRIDES = _EXPLORATION_ARGUMENTS | {
    "learning_rate",
    "gamma",
    "trace_lambda",
    "verbose",
    "tensorboard_log",
    "seed",
}
# Library defaults; an env id's preset overrides them, and explicit arguments override both.
_DEFAULTS: dict[str, Any] = {
    "learning_rate": 0.1,
    "gamma": 0.99,
    "exploration_fraction": 0.1,
    "exploration_initial_eps": 1.0,
    "exploration_final_eps": 0.05,
    "q_init": 0.0,
    "trace_lambda": 0.0,
}
_NETWORK_POLICIES = frozenset({"MlpPolicy", "CnnPolicy", "MultiInputPolicy"})


class TabularQ(vector.BatchedLearning, BaseAlgorithm):
    """Tabular Q-learning (Watkins, 1989) with DQN's interface.

    The model keeps one action value per (observation, action) pair in ``q_table`` and updates it
    after every env step with ``Q(s, a) += lr * (r + gamma * max_a' Q(s', a') - Q(s, a))``. There is
    no replay buffer and no network, so DQN's buffer and network arguments are refused.

    ``TabularQ(env)`` and ``TabularQ("TabularPolicy", env)`` are equivalent: the first argument is
    the policy only if it names one. Terminal and truncated episodes, exploration, greedy ties,
    Gymnasium vector envs and when callbacks fire are described on the algorithm's docs page
    (``docs/modules/tabular_q.md``).

    :param policy: the policy class or alias, ``"TabularPolicy"``, or the env when no policy is named
    :param env: the environment to learn from: a ``gym.Env``, a ``VecEnv``, a Gymnasium
        ``VectorEnv`` with discrete observations, or a registered env id.
        An id with a preset (``tabular_sb3.presets``) is built by it: ``TabularQ("MountainCar-v0")``
        discretizes MountainCar and takes the preset's hyperparameters as defaults
    :param learning_rate: the step size, a float or a schedule of the remaining progress (1 to 0):
        SB3's ``ConstantSchedule``, ``LinearSchedule``, ``FloatSchedule`` or a
        ``tabular_sb3.schedules`` class. Other callables are refused, since the model file could not
        store them. None (the default, as for the hyperparameters below): the preset's value, else 0.1
    :param gamma: the discount factor, in [0, 1] (default: the preset's, else 0.99)
    :param exploration_fraction: fraction of training over which epsilon decays, in [0, 1]
        (default: the preset's, else 0.1)
    :param exploration_initial_eps: initial probability of a random action, in [0, 1]
        (default: the preset's, else 1.0)
    :param exploration_final_eps: final probability of a random action, in [0, 1]
        (default: the preset's, else 0.05)
    :param q_init: initial action values: a constant, or a ``(low, high)`` pair drawn uniformly
        from the model's generator, as the course lab's ``(-1, 1)`` (default: the preset's, else 0.0)
    :param trace_lambda: lambda of Watkins's Q(lambda) with replacing eligibility traces, in [0, 1];
        0 (the default, unless the preset sets it) is one-step Q-learning. Traces are cut after
        exploratory actions and cleared at episode ends; a time-limit truncation still bootstraps
    :param stats_window_size: episodes averaged in ``rollout/ep_rew_mean`` and ``rollout/ep_len_mean``
    :param tensorboard_log: the folder for TensorBoard runs (None: no TensorBoard)
    :param policy_kwargs: arguments of :class:`TabularPolicy` (``dtype``, ``max_table_bytes``)
    :param verbose: 0 silent, 1 training logs, 2 debug
    :param seed: seed for the model's generator and SB3's ``set_random_seed``
    :param device: accepted as in SB3 (``"auto"`` included); the table always lives on the CPU
    :param preset: the preset of an env id to use (default ``"default"``), e.g. ``"lab"`` for the
        course lab's exact settings; only with an env id
    :param _init_setup_model: whether to build the table now (``load`` builds it later)

    >>> from tabular_sb3 import TabularQ
    >>> model = TabularQ("FrozenLake-v1", seed=0).learn(2_000)
    >>> model.q_table.shape
    (16, 4)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"TabularPolicy": TabularPolicy}
    #: the name a saved file records, and ``--algo``/``--algos`` accept (see ``tabular_sb3.algorithms``)
    algorithm_name: ClassVar[str] = "tabular_q"
    #: Whether ``trace_lambda > 0`` is an algorithm of the family (a preset's lambda is dropped if not).
    supports_traces: ClassVar[bool] = True
    #: Whether the vector path (a Gymnasium VectorEnv) has a batched form of the update rule.
    batched_rule: ClassVar[bool] = True
    #: arrays of ``q_table``'s shape and dtype, attributes of the model, saved and loaded beside it
    extra_tables: ClassVar[tuple[str, ...]] = ()
    policy: TabularPolicy
    exploration_schedule: Schedule

    def __init__(
        self,
        policy: str | type[TabularPolicy] | GymEnv | VectorEnv = "TabularPolicy",
        env: GymEnv | VectorEnv | str | None = None,
        learning_rate: float | Schedule | None = None,
        gamma: float | None = None,
        exploration_fraction: float | None = None,
        exploration_initial_eps: float | None = None,
        exploration_final_eps: float | None = None,
        q_init: float | tuple[float, float] | None = None,
        trace_lambda: float | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        preset: str | None = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        _refuse_extra_arguments(kwargs)
        policy, env = self._split_policy_and_env(policy, env)
        check_int("verbose", verbose, low=0)
        if seed is not None:
            # SB3's set_random_seed seeds numpy's legacy generator, which takes 32-bit seeds.
            check_int("seed", seed, low=0, high=2**32 - 1)
        if tensorboard_log is not None and not isinstance(tensorboard_log, (str, os.PathLike)):
            raise TypeError(f"tensorboard_log must be a folder path or None, got {tensorboard_log!r}")
        if policy_kwargs is not None and not isinstance(policy_kwargs, dict):
            raise TypeError(f"policy_kwargs must be a dict or None, got {policy_kwargs!r}")
        check_int("stats_window_size", stats_window_size, low=1)
        env, self.env_spec, preset_values = self._resolve_env(env, preset, verbose)
        if env is None and _init_setup_model:
            raise TypeError("TabularQ needs an env to size its table: TabularQ(env), or TabularQ.load(path)")
        given = {
            "learning_rate": learning_rate,
            "gamma": gamma,
            "exploration_fraction": exploration_fraction,
            "exploration_initial_eps": exploration_initial_eps,
            "exploration_final_eps": exploration_final_eps,
            "q_init": q_init,
            "trace_lambda": trace_lambda,
        }
        values = {**_DEFAULTS, **preset_values, **{k: v for k, v in given.items() if v is not None}}
        if not self.supports_traces:
            values["trace_lambda"] = _no_traces(type(self).__name__, trace_lambda)
        check_schedule("learning_rate", values["learning_rate"])
        check_step_size("learning_rate", values["learning_rate"])
        check_range("gamma", values["gamma"], 0.0, 1.0)
        for name in (
            "exploration_fraction",
            "exploration_initial_eps",
            "exploration_final_eps",
            "trace_lambda",
        ):
            check_range(name, values[name], 0.0, 1.0)
        self.q_init = _check_q_init(values["q_init"])

        super().__init__(
            policy=policy,  # type: ignore[arg-type]
            env=env,
            learning_rate=values["learning_rate"],
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device="cpu",
            support_multi_env=True,
            seed=seed,
        )
        self.device = th.device("cpu")
        self.gamma = float(values["gamma"])
        self.exploration_fraction = float(values["exploration_fraction"])
        self.exploration_initial_eps = float(values["exploration_initial_eps"])
        self.exploration_final_eps = float(values["exploration_final_eps"])
        self.trace_lambda = float(values["trace_lambda"])
        self._traces: np.ndarray | None = None
        self._pending_updates: list[Any] | None = None  # SARSA's transitions awaiting their next action
        self._continues_episode = False
        self.exploration_rate = self.exploration_initial_eps
        self.discretizer = find_discretizer(self.env) if self.env is not None else None
        self.tile_coder = find_tile_coder(self.env) if self.env is not None else None
        self._active_explorer: EpsilonGreedy | None = None  # learn's, while it runs
        self._td_stats = TDStats()
        self._updates_at_rate_record = 0
        self._applied_rate: float | None = None  # the last mean per-visit step size logged
        self._rng = np.random.default_rng(seed)
        self._pending_draws: list[float] = []

        if _init_setup_model:
            self._setup_model()
        if isinstance(self.env, VectorEnvAdapter):
            vector.check_supported(self)

    # --------------------------------------------------------------- construction
    @classmethod
    def _split_policy_and_env(cls, policy: Any, env: Any) -> tuple[Any, Any]:
        """Apply the dispatch rule: the first argument is a policy only if it names one."""
        if isinstance(policy, type):
            if not issubclass(policy, TabularPolicy):
                raise TypeError(f"policy must be TabularPolicy or a subclass of it, got {policy.__name__}")
            return policy, env
        if isinstance(policy, str) and policy in cls.policy_aliases:
            return policy, env
        if isinstance(policy, str) and policy in _NETWORK_POLICIES:
            raise TypeError(
                f"{policy!r} is a neural-network policy; TabularQ's policy is 'TabularPolicy', "
                "and it can be left out: TabularQ(env)"
            )
        if env is not None:
            raise TypeError(
                f"TabularQ got an env twice: {policy!r} as its first argument (it is not a policy) "
                f"and env={env!r}"
            )
        return "TabularPolicy", policy

    @staticmethod
    def _resolve_env(
        env: GymEnv | VectorEnv | str | None, preset: str | None, verbose: int
    ) -> tuple[GymEnv | None, EnvSpec | None, dict[str, Any]]:
        """Build the env, and find its spec and preset hyperparameters.

        An env id with a preset is built by the preset (discretizer and all); an id without one goes
        through ``gym.make`` as in SB3; an env object is used as it is.
        """
        if env is None or not isinstance(env, str):
            if preset is not None:
                raise TypeError(
                    f"preset={preset!r} needs an env id, e.g. TabularQ('MountainCar-v0', preset=...)"
                )
            if env is None:
                return None, None, {}
            adapted: GymEnv = vector.vector_env_for_table(env)
            check_spaces(adapted.observation_space, adapted.action_space)
            return adapted, None, {}
        found = get_preset(env, preset or "default")
        if found is None:
            if preset is not None:
                raise ValueError(f"{env} has no presets, so preset={preset!r} cannot apply")
            made = maybe_make_env(env, verbose)
            if not isinstance(made.action_space, spaces.Discrete):
                raise TypeError(f"TabularQ needs a Discrete action space, and {env} has {made.action_space}")
            if isinstance(made.observation_space, spaces.Box):
                raise TypeError(
                    f"{env} has a Box observation space ({made.observation_space}) and no preset: "
                    f"discretize it, e.g. TabularQ(DiscretizeObservation(gym.make({env!r}), bins=10))"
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

    @staticmethod
    def _wrap_env(env: GymEnv | VectorEnv, verbose: int = 0, monitor_wrapper: bool = True) -> VecEnv:
        # SB3 would put a Gymnasium vector env in a Monitor and a DummyVecEnv, as if it were one env.
        return BaseAlgorithm._wrap_env(vector.vector_env_for_table(env), verbose, monitor_wrapper)

    def make_env(self, allow_import: bool = False, **make_kwargs: Any) -> gym.Env:
        """Build a new env like the one this model was trained on (preset, discretizer and all).

        For a loaded model the env id comes from the file, so it is made only if Gymnasium's
        registry has it and it names no module (``"module:Env"`` would import ``module``).

        :param allow_import: for a loaded model, make an id that names a module or is not
            registered (only for a file you trust)
        :param make_kwargs: extra ``gym.make`` arguments, e.g. ``render_mode="rgb_array"``
        :return: the env (not vectorized)
        """
        if self.env_spec is None:
            raise ValueError(
                "this model was built from an env object, not an env id, so it cannot rebuild its env; "
                "build it yourself, with the same DiscretizeObservation"
            )
        if isinstance(self.env_spec, LoadedEnvSpec):
            return self.env_spec.make_env(allow_import=allow_import, **make_kwargs)
        return self.env_spec.make_env(**make_kwargs)

    @property
    def success_criterion(self) -> SuccessCriterion | None:
        """The success criterion of the model's preset (None without a preset)."""
        return None if self.env_spec is None else self.env_spec.success

    def _check_same_discretizer(self, env: GymEnv) -> None:
        """Refuse an env whose discretizer or tile coder differs from the model's, even when the
        spaces are equal."""
        if self.tile_coder is not None:
            coder = find_tile_coder(env)
            if coder != self.tile_coder:
                raise ValueError(
                    f"the env's TileCoding ({coder!r}) differs from the model's ({self.tile_coder!r})"
                )
        if self.discretizer is None:
            return
        found = find_discretizer(env)
        if found is None:
            raise ValueError(
                f"the model was trained through DiscretizeObservation ({self.discretizer!r}), "
                "but the env has no DiscretizeObservation"
            )
        if found != self.discretizer:
            difference = describe_grid_difference(self.discretizer.config(), found.config())
            raise ValueError(f"the env's DiscretizeObservation differs from the model's: {difference}")

    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        self.policy = self.policy_class(  # type: ignore[assignment]
            self.observation_space, self.action_space, self.lr_schedule, **self.policy_kwargs
        )
        if isinstance(self.q_init, tuple):
            low, high = self.q_init
            self.policy.q_table[...] = self._rng.uniform(low, high, size=self.policy.q_table.shape)
        else:
            self.policy.q_table.fill(self.q_init)
        self.exploration_schedule = _exploration_schedule(
            self.exploration_initial_eps, self.exploration_final_eps, self.exploration_fraction
        )
        self._sync_encoder()

    def set_random_seed(self, seed: int | None = None) -> None:
        """Seed SB3's generators (as ``BaseAlgorithm`` does) and the model's own generator.

        :param seed: the seed; None leaves every generator as it is
        """
        super().set_random_seed(seed)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            self._pending_draws = []

    @property
    def q_table(self) -> np.ndarray:
        """The action values, shaped ``(*observation_sizes, n_actions)``; the last axis is the actions."""
        return self.policy.q_table

    # ------------------------------------------------------------------ prediction
    def predict(
        self,
        observation: Any,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Epsilon-greedy actions with the current ``exploration_rate``, or greedy ones.

        Greedy (``deterministic=True``) ties go to the lowest action index, as ``numpy.argmax``.
        Epsilon-greedy actions are drawn as ``learn`` draws them (:class:`EpsilonGreedy`: one
        decision per observation, ties at random, from the model's generator), so the draws are
        part of the stream that a saved model resumes exactly.

        :param observation: one observation or a batch (VecEnv observations are batches), as the
            training env gives them. Integer input is always read as encoded observations (table
            rows, or tile indices): ``[0, 0, 0, 0]`` on a discretized CartPole is four of them.
            Floating-point input is read as raw observations of the env *before* the model's
            discretizer or tile coder, of the raw shape or a batch of it, and encoded first, so
            ``EvalCallback(gym.make(env_id))`` works; another shape is refused
        :param state: unused (no recurrent state), returned as given
        :param episode_start: unused
        :param deterministic: greedy actions if True
        :return: the actions (an array of shape ``()`` for one observation, as DQN's) and ``state``
        """
        rows, vectorized = self.policy.obs_to_index(observation)
        if deterministic:
            actions = self.policy.greedy_actions(rows)
        else:
            actions = self._explore(rows.reshape(len(rows), -1).tolist())
        return (actions if vectorized else actions.reshape(())), state

    def _explore(self, states: list[list[int]]) -> np.ndarray:
        """Epsilon-greedy actions (action-space values) for states given as their active rows."""
        explorer = self._active_explorer or EpsilonGreedy(
            self.policy.n_actions, self._rng, self._pending_draws
        )
        values_of = self.policy.state_values
        chosen = [explorer.choose(rows, self.exploration_rate, values_of) for rows in states]
        if explorer is not self._active_explorer:
            self._pending_draws = explorer.pending()
        return np.array(chosen, dtype=np.int64) + self.policy.action_start

    def q_values(self, observation: Any) -> np.ndarray:
        """The action values of each observation.

        :param observation: one observation or a batch, encoded or raw (as in :meth:`predict`)
        :return: shape ``(n_actions,)`` for one observation, ``(batch, n_actions)`` for a batch
        """
        rows, vectorized = self.policy.obs_to_index(observation)
        values = self.policy.values(rows)
        return values if vectorized else values[0]

    def _sync_encoder(self) -> None:
        """Give the policy a copy of the model's tile coder or discretizer for raw observations.

        A copy, so that predicting never touches the training env's clip counts.
        """
        source: Discretizer | TileCoder | None = (
            self.tile_coder if self.tile_coder is not None else self.discretizer
        )
        encoder: Any = None
        self.policy.raw_width = None if source is None else source.n_dims
        if source is not None:
            copy = type(source).from_config(source.config())
            if isinstance(copy, TileCoder):
                encoder = copy.encode_batch
            elif isinstance(self.observation_space, spaces.MultiDiscrete):
                encoder = copy.indices_batch
            else:
                encoder = copy.index_batch
        self.policy.encoder = encoder

    # ---------------------------------------------------------------------- learn
    def learn(
        self: SelfTabularQ,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "TabularQ",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfTabularQ:
        """Learn for ``total_timesteps`` env steps (summed over the VecEnv's envs).

        **Resuming.** As in SB3, the schedules (``learning_rate``, ``exploration_schedule``) are
        functions of the progress of the current call, ``1 - num_timesteps / total``, where the
        total is this call's: ``total_timesteps``, plus ``num_timesteps`` when
        ``reset_num_timesteps=False``. So ``learn(N)`` and ``learn(N // 2)`` followed by
        ``learn(N // 2, reset_num_timesteps=False)`` give bit-identical models (with one env) only
        when both schedules are constant (e.g. a float learning rate and ``exploration_fraction=0``);
        with a decaying schedule, the first call already decays over its own ``N // 2`` steps.

        :param total_timesteps: env steps to learn for; with ``reset_num_timesteps=False`` they
            are added to ``num_timesteps``. At least this many are taken (the last VecEnv step may
            go past it by up to ``n_envs - 1``)
        :param callback: callback(s) called at every step, as in SB3
        :param log_interval: dump the logs every ``log_interval`` episodes (None: never); on a
            Gymnasium vector env, every ``log_interval * 1000`` vector steps' worth of timesteps
            and when ``learn`` returns (:data:`tabular_sb3.vector.LOG_EVERY_VECTOR_STEPS`)
        :param tb_log_name: the TensorBoard run name (``TabularQ_1``, ...)
        :param reset_num_timesteps: restart the counters and the TensorBoard run (the table is kept)
        :param progress_bar: display a progress bar (tqdm and rich)
        :return: the model itself
        """
        check_int("total_timesteps", total_timesteps, low=1)
        if log_interval is not None:
            check_int("log_interval", log_interval, low=1)
        if self.env is None:
            raise ValueError(
                "learn() needs an environment: pass one to TabularQ(env) or TabularQ.load(path, env=env), "
                "or call model.set_env(env)"
            )
        _check_learn_arguments(callback, tb_log_name, reset_num_timesteps, progress_bar)
        on_vector_env = isinstance(self.env, VectorEnvAdapter)
        if on_vector_env:
            vector.check_supported(self)
        # Every argument is checked: from here on, learning changes the model.
        # The env is about to be reset unless this call continues the last one: no episode goes on.
        self._continues_episode = not (reset_num_timesteps or self._last_obs is None)
        if not self._continues_episode:
            self._traces = None
        total_timesteps, callback = self._setup_learn(
            int(total_timesteps), callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
        self.exploration_rate = self.exploration_schedule(self._current_progress_remaining)
        callback.on_training_start(locals(), globals())
        if on_vector_env:
            self._learn_batched(callback, total_timesteps, log_interval)
        else:
            self._learn_online(callback, total_timesteps, log_interval)
        self._record_train()
        callback.on_training_end()
        return self

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        if progress_bar and isinstance(self.env, VectorEnvAdapter):
            # SB3's bar advances n_envs per step; a NEXT_STEP reset step is no timestep here.
            if isinstance(callback, list):
                callback = CallbackList(callback)
            elif not isinstance(callback, BaseCallback):
                callback = ConvertCallback(callback)
            callback = CallbackList([callback, vector.TimestepProgressBar()])
            progress_bar = False
        return super()._init_callback(callback, progress_bar)

    def _learn_online(self, callback: BaseCallback, total_timesteps: int, log_interval: int | None) -> None:
        """The SB3-path loop, for a VecEnv of any size: act, step, run the callbacks, learn.

        Like DQN, each step's callbacks run before its transition is learned, and the model's
        state is that of a stopped training (``on_step`` returning False) whatever ends the loop:
        ``_last_obs`` is the env's current observation from the moment it is stepped.
        """
        env = cast(VecEnv, self.env)  # learn() checked it is set
        policy = self.policy
        step_size, constant_lr = step_size_parts(self.lr_schedule)
        explorer = self._active_explorer = EpsilonGreedy(policy.n_actions, self._rng, self._pending_draws)
        rule = self._make_rule(env.num_envs, step_size, explorer)
        # The rule's row caches must see every write: refuse writes from elsewhere meanwhile.
        policy.q_table.flags.writeable = policy.visits.flags.writeable = False
        try:
            in_rollout = self._steps(
                env, callback, total_timesteps, log_interval, rule, explorer, constant_lr
            )
        finally:
            policy.q_table.flags.writeable = policy.visits.flags.writeable = True
            self._active_explorer = None
            self._pending_draws = explorer.pending()
            self._traces = rule.trace_state()
            self._pending_updates = rule.pending_state()
        if in_rollout:
            callback.on_rollout_end()

    def _make_rule(
        self, n_envs: int, step_size: PerVisitStepSize | None, explorer: EpsilonGreedy
    ) -> QLearning:
        """The update rule of one ``learn`` call: the seam where the tabular algorithms differ.

        :param n_envs: the number of envs
        :param step_size: per-visit step sizes, or None for the loop's ``lr``
        :param explorer: the call's explorer (its draws are the model's random stream)
        """
        return make_rule(
            **self._rule_arguments(step_size),
            trace_lambda=self.trace_lambda,
            n_envs=n_envs,
            traces=self._traces,
        )

    def _rule_arguments(self, step_size: PerVisitStepSize | None) -> dict[str, Any]:
        """The arguments every rule of the family takes: the table, its counts and the loss record."""
        policy = self.policy
        return {
            "q_rows": policy.q_rows,
            "visits": policy.visits,
            "gamma": self.gamma,
            "stats": self._td_stats,
            "step_size": step_size,
            "one_row": not policy.tiled,
        }

    def _steps(
        self,
        env: VecEnv,
        callback: BaseCallback,
        total_timesteps: int,
        log_interval: int | None,
        rule: QLearning,
        explorer: EpsilonGreedy,
        constant_lr: float | None,
    ) -> bool:
        """Step until ``total_timesteps`` or a callback stops; returns whether a rollout is open."""
        choose_all, values, action_start = explorer.choose_all, rule.values, self.policy.action_start
        to_rows, hooks_choice, n_envs = self.policy.feature_rows, rule.hooks_choice, env.num_envs
        # One dict updated in place: a fresh locals() per step would cost more than the update.
        step_locals: dict[str, Any] = {"self": self, "env": env, "callback": callback}
        step_locals.update(total_timesteps=total_timesteps, log_interval=log_interval)
        rows = to_rows(self._last_obs)
        in_rollout = False
        while self.num_timesteps < total_timesteps:
            if not in_rollout:
                callback.on_rollout_start()
                in_rollout = True
            chosen, greedy = choose_all(rows, self.exploration_rate, values)
            if hooks_choice:
                self._after_choice(rule, chosen, greedy)
            actions = np.array(chosen) + action_start if action_start else np.array(chosen)
            new_obs, rewards, dones, infos = env.step(actions)
            self.num_timesteps += n_envs
            self._last_obs = new_obs

            step_locals["actions"] = actions
            step_locals["new_obs"] = new_obs
            step_locals["rewards"] = rewards
            step_locals["dones"] = dones
            step_locals["infos"] = infos
            callback.update_locals(step_locals)
            if not callback.on_step():
                return in_rollout

            progress = 1.0 - self.num_timesteps / total_timesteps
            self._current_progress_remaining = progress
            lr = constant_lr if constant_lr is not None else self.lr_schedule(progress)
            next_rows = to_rows(new_obs)
            n_done = self._learn_step(rule, rows, chosen, rewards, next_rows, dones, infos, lr)
            rows = next_rows
            self.exploration_rate = self.exploration_schedule(progress)
            if n_done:
                self._episodes_ended(n_done, log_interval)
                self._record_train()
                callback.on_rollout_end()
                in_rollout = False
        return in_rollout

    def _learn_step(
        self,
        rule: QLearning,
        rows: list[list[int]],
        chosen: list[int],
        rewards: np.ndarray,
        next_rows: list[list[int]],
        dones: np.ndarray,
        infos: list[dict[str, Any]],
        lr: float,
    ) -> int:
        """Learn one VecEnv step's transitions; returns how many episodes ended in it."""
        if len(rows) == 1 and not dones.item():  # SB3's usual single env, mid-episode: no lists
            try:
                rule.update(0, rows[0], chosen[0], rewards.item(), next_rows[0], lr)
            except FloatingPointError as error:
                raise self._non_finite_update(error, 0) from None
            self._n_updates += 1
            return 0
        done_list = dones.tolist()
        n_done = done_list.count(True)
        if n_done:
            self._update_info_buffer(infos, dones)
        update = rule.update
        for i, (state, action, reward, done) in enumerate(
            zip(rows, chosen, rewards.tolist(), done_list, strict=True)
        ):
            try:
                if done:
                    rule.update_final(i, state, action, reward, self._bootstrap_rows(infos[i]), lr)
                else:
                    update(i, state, action, reward, next_rows[i], lr)
            except FloatingPointError as error:
                raise self._non_finite_update(error, i) from None
            if done and rule.traces:
                rule.end_episode(i)
        self._n_updates += len(done_list)
        return n_done

    def _after_choice(self, rule: QLearning, chosen: list[int], greedy: list[bool]) -> None:
        """The rule's hook once the next actions are chosen (a waiting update may fail there)."""
        try:
            rule.after_actions(chosen, greedy)
        except FloatingPointError as error:
            raise self._non_finite_update(error, 0) from None

    def _episodes_ended(self, n_done: int, log_interval: int | None) -> None:
        """Count the episodes that ended in a step, dumping the logs every ``log_interval`` of them."""
        for _ in range(n_done):
            self._episode_num += 1
            if log_interval is not None and self._episode_num % log_interval == 0:
                self.dump_logs()

    def _non_finite_update(self, error: FloatingPointError, env_index: int) -> ValueError:
        return ValueError(
            f"non-finite TD update at timestep {self.num_timesteps} (env {env_index}): {error}; "
            "the table was left as it was before this transition"
        )

    def _bootstrap_rows(self, info: dict[str, Any]) -> list[int] | None:
        """The state to bootstrap from at an episode's end: the terminal observation if truncated."""
        if info.get("TimeLimit.truncated", False) and "terminal_observation" in info:
            return self.policy.feature_rows(info["terminal_observation"])[0]
        return None

    # -------------------------------------------------------------------- logging
    def dump_logs(self) -> None:
        """Write the logs, with DQN's keys and DQN's choice of what goes to TensorBoard."""
        ep_info_buffer = self.ep_info_buffer if self.ep_info_buffer is not None else deque()
        ep_success_buffer = self.ep_success_buffer if self.ep_success_buffer is not None else deque()
        time_elapsed = max((time.time_ns() - self.start_time) / 1e9, sys.float_info.epsilon)
        fps = int((self.num_timesteps - self._num_timesteps_at_start) / time_elapsed)
        self.logger.record("time/episodes", self._episode_num, exclude="tensorboard")
        if len(ep_info_buffer) > 0 and len(ep_info_buffer[0]) > 0:
            self.logger.record("rollout/ep_rew_mean", safe_mean([info["r"] for info in ep_info_buffer]))
            self.logger.record("rollout/ep_len_mean", safe_mean([info["l"] for info in ep_info_buffer]))
        self.logger.record("rollout/exploration_rate", self.exploration_rate)
        self.logger.record("time/fps", fps)
        self.logger.record("time/time_elapsed", int(time_elapsed), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        if len(ep_success_buffer) > 0:
            self.logger.record("rollout/success_rate", safe_mean(list(ep_success_buffer)))
        self._record_train()
        self._td_stats.reset()
        self.logger.record(
            "tabular/visited_fraction", float(np.count_nonzero(self.policy.visits)) / self.policy.visits.size
        )
        self.logger.dump(step=self.num_timesteps)

    def _record_train(self) -> None:
        """Record DQN's ``train/*`` keys, as DQN's ``train()`` does: at rollout ends, when
        ``learn`` returns and in :meth:`dump_logs`. ``train/n_updates`` counts TD updates, one a
        transition (DQN's counts gradient steps); ``train/loss`` is the mean Huber loss of the TD
        errors since the last dump; ``train/learning_rate`` is the schedule's value, or with
        per-visit step sizes the mean step size applied since the last record."""
        self.logger.record("train/learning_rate", self._applied_learning_rate())
        loss = self._td_stats.mean_loss()
        if loss is not None:
            self.logger.record("train/loss", loss)
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")

    def _applied_learning_rate(self) -> float:
        """The schedule's current value, or the mean per-visit step size applied since the last call."""
        scheduled = float(self.lr_schedule(self._current_progress_remaining))
        stats, updates = self._td_stats, self._n_updates - self._updates_at_rate_record
        self._updates_at_rate_record = self._n_updates
        rate_sum, stats.rate_sum = stats.rate_sum, 0.0
        if step_size_parts(self.lr_schedule)[0] is None:
            return scheduled
        if updates > 0:
            # Each update applies one step size per active row: n_tilings of them under tile coding.
            self._applied_rate = rate_sum / (
                updates * (self.policy.observation_sizes[0] if self.policy.tiled else 1)
            )
        return scheduled if self._applied_rate is None else self._applied_rate

    # ------------------------------------------------------------------ env changes
    def set_env(self, env: GymEnv | VectorEnv, force_reset: bool = True) -> None:
        """Use another env with the same spaces and number of envs (a ``ValueError`` otherwise).

        :param env: the new env
        :param force_reset: reset it before the next ``learn`` (False keeps the last observation,
            for continuing on the same env object)
        """
        env = self._wrap_env(env, self.verbose)
        if env.num_envs != self.n_envs:
            raise ValueError(
                f"set_env needs {self.n_envs} envs like the model, got {env.num_envs}; "
                f"use {type(self).__name__}.load(path, env=env) to change the number of envs"
            )
        check_for_correct_spaces(env, self.observation_space, self.action_space)
        self._check_same_discretizer(env)
        super().set_env(env, force_reset=force_reset)

    # --------------------------------------------------------------- save and load
    def get_parameters(self) -> dict[str, dict]:
        """The table, as ``{"policy": {"q_table": array, "visits": array}}`` (copies)."""
        return {"policy": {"q_table": self.policy.q_table.copy(), "visits": self.policy.visits.copy()}}

    def set_parameters(  # type: ignore[override]
        self,
        load_path_or_dict: str | pathlib.Path | io.BufferedIOBase | dict[str, dict],
        exact_match: bool = True,
        device: th.device | str = "auto",
    ) -> None:
        """Set the table from :meth:`get_parameters`'s dict or from a saved model file.

        :param load_path_or_dict: a dict like ``get_parameters()``'s, or a path or file object
        :param exact_match: require both ``q_table`` and ``visits`` (otherwise either may be given)
        :param device: accepted for SB3's signature; the table lives on the CPU
        """
        if isinstance(load_path_or_dict, dict):
            params = load_path_or_dict
        else:
            data, arrays = read_model_file(load_path_or_dict, type(self), self.policy.max_table_bytes)
            # The whole file is checked, so a file that load() refuses is refused here too.
            model_state_from_data(data, arrays, {}, self.extra_tables)
            params = {"policy": {"q_table": arrays["q_table"], "visits": arrays["visits"]}}
        if set(params) != {"policy"} or not isinstance(params["policy"], dict):
            raise ValueError(
                "parameters must be {'policy': {'q_table': ..., 'visits': ...}}, "
                f"got keys {sorted(params)}"
            )
        given = params["policy"]
        unknown = set(given) - {"q_table", "visits"}
        if unknown or (exact_match and set(given) != {"q_table", "visits"}):
            raise ValueError(f"policy parameters must be 'q_table' and 'visits', got {sorted(given)}")
        arrays = {"q_table": self.policy.q_table, "visits": self.policy.visits, **given}
        self.policy.set_arrays({name: np.asarray(array) for name, array in arrays.items()})

    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
    ) -> None:
        """Save the model to a zip of JSON and ``.npy`` members; nothing is pickled.

        As in SB3, ``.zip`` is appended to a path without a suffix. A path is written atomically:
        the previous file stays intact if saving fails.

        :param path: a path or a writable binary file object
        :param exclude: saved attributes to leave out, as in SB3: any hyperparameter or state field
            (``gamma``, ``_rng``, ``_traces``, ...); names the file does not hold are ignored, and the
            table's own fields (``q_table``, the spaces, ...) are refused. ``load`` gives an excluded
            field the preset's value if the file names a preset, the constructor's default otherwise
        :param include: names to keep even if ``exclude`` lists them; nothing is excluded by default
        """
        excluded = excluded_fields(type(self), exclude, include)
        data, arrays = model_to_data(self, excluded)
        write_archive(path, data, arrays, kind="model")

    @classmethod
    def load(
        cls: type[SelfTabularQ],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | VectorEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        max_table_bytes: int | None = None,
        **kwargs: Any,
    ) -> SelfTabularQ:
        """Load a model saved by :meth:`save`. Loading never runs code from the file.

        :param path: a path (``.zip`` is tried too) or a readable binary file object
        :param env: the env to continue on; its spaces must equal the saved ones
        :param device: accepted for SB3's signature; the table lives on the CPU
        :param custom_objects: saved fields to take from this dict instead of the file
        :param print_system_info: print the saving system's and this system's versions
        :param force_reset: reset ``env`` before the next ``learn`` (False continues from the saved
            last observation, for the same env object)
        :param max_table_bytes: accept tables up to this size (default: the library's limit)
        :param kwargs: constructor hyperparameters to change on the loaded model (e.g. ``gamma=0.9``)
        :return: the model
        """
        unknown = set(kwargs) - _LOAD_OVERRIDES - {"policy_kwargs"}
        if unknown:
            raise TypeError(
                f"load() cannot change {sorted(unknown)}; it can change {sorted(_LOAD_OVERRIDES)}"
            )
        data, arrays = read_model_file(path, cls, max_table_bytes)
        state = model_state_from_data(data, arrays, custom_objects or {}, cls.extra_tables)
        if print_system_info:
            print("== SAVED SYSTEM INFO ==")
            print(data.get("system_info", "(not stored)"))
            print("== CURRENT SYSTEM INFO ==")
            print(system_info())
        rebuild_exploration = bool(_EXPLORATION_ARGUMENTS & set(kwargs))
        model = build_model(cls, state, arrays, kwargs, device, rebuild_exploration)
        if env is not None:
            wrapped = cls._wrap_env(env, model.verbose)
            check_for_correct_spaces(wrapped, model.observation_space, model.action_space)
            model._check_same_discretizer(wrapped)
            if force_reset or wrapped.num_envs != model.n_envs:
                model._last_obs = None
            model.env = wrapped
            model.n_envs = wrapped.num_envs
        return model


def _exploration_schedule(initial: float, final: float, fraction: float) -> Schedule:
    # SB3's LinearSchedule divides by end_fraction, so a zero fraction means "final from the start".
    if fraction == 0.0:
        return ConstantSchedule(final)
    return LinearSchedule(initial, final, fraction)


def _refuse_extra_arguments(kwargs: dict[str, Any]) -> None:
    if not kwargs:
        return
    dqn_only = sorted(set(kwargs) & _DQN_ONLY_ARGUMENTS)
    if dqn_only:
        raise TypeError(
            f"TabularQ has no replay buffer or network, so it does not take DQN's {', '.join(dqn_only)}"
        )
    raise TypeError(f"TabularQ got unexpected keyword arguments: {', '.join(sorted(kwargs))}")


def _check_learn_arguments(
    callback: Any, tb_log_name: Any, reset_num_timesteps: Any, progress_bar: Any
) -> None:
    """Refuse ``learn``'s bad arguments before anything of the model changes."""
    callbacks = callback if isinstance(callback, list) else [callback]
    for item in callbacks:
        if item is not None and not isinstance(item, BaseCallback) and not callable(item):
            raise TypeError(
                "callback must be a BaseCallback, a list of them, a callable(locals, globals) or None, "
                f"got {type(item).__name__} {shown(item)}"
            )
    if not isinstance(tb_log_name, str):
        raise TypeError(f"tb_log_name must be a str, got {type(tb_log_name).__name__} {shown(tb_log_name)}")
    for name, value in (("reset_num_timesteps", reset_num_timesteps), ("progress_bar", progress_bar)):
        if not isinstance(value, (bool, np.bool_)):
            raise TypeError(f"{name} must be a bool, got {type(value).__name__} {shown(value)}")


def _no_traces(algorithm: str, trace_lambda: Any) -> float:
    """0.0 for an algorithm without eligibility traces, refusing an explicit lambda above 0."""
    if trace_lambda is not None:
        check_range("trace_lambda", trace_lambda, 0.0, 1.0)
        if trace_lambda > 0.0:
            raise ValueError(
                f"{algorithm} has no eligibility traces: trace_lambda must be 0, got {trace_lambda} "
                "(TabularQ and TabularSARSA take trace_lambda > 0)"
            )
    return 0.0


def _check_q_init(q_init: Any) -> float | tuple[float, float]:
    if isinstance(q_init, (tuple, list)):
        if len(q_init) != 2:
            raise ValueError(f"q_init must be a number or a (low, high) pair, got {q_init!r}")
        low, high = q_init
        check_range("q_init low", low, -np.inf, None)
        check_range("q_init high", high, -np.inf, None)
        if low > high:
            raise ValueError(f"q_init must have low <= high, got ({low}, {high})")
        return float(low), float(high)
    check_range("q_init", q_init, -np.inf, None)
    return float(q_init)
