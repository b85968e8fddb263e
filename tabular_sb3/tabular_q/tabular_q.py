"""TabularQ: Q-learning on a table, as a Stable-Baselines3 algorithm."""

from __future__ import annotations

import io
import pathlib
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium.vector import VectorEnv
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import (
    check_for_correct_spaces,
)

from tabular_sb3.common.archive import system_info
from tabular_sb3.common.checks import check_int
from tabular_sb3.common.tile_coding import find_tile_coder
from tabular_sb3.common.wrappers import find_discretizer
from tabular_sb3.tabular_q import batched as vector
from tabular_sb3.tabular_q.construction import (
    EXPLORATION_ARGUMENTS,
    LOAD_OVERRIDES,
    check_learn_arguments,
    check_plain_arguments,
    exploration_schedule,
    hyperparameters,
    refuse_extra_arguments,
    resolve_env,
    split_policy_and_env,
)
from tabular_sb3.tabular_q.environments import EnvHandling
from tabular_sb3.tabular_q.exploration import EpsilonGreedy
from tabular_sb3.tabular_q.load_state import build_model, model_state_from_data, read_model_file
from tabular_sb3.tabular_q.online import OnlineLearning
from tabular_sb3.tabular_q.persistence import Persistence
from tabular_sb3.tabular_q.policies import TabularPolicy
from tabular_sb3.tabular_q.updates import TDStats
from tabular_sb3.tabular_q.vector_adapter import VectorEnvAdapter

__all__ = ["TabularQ"]

SelfTabularQ = TypeVar("SelfTabularQ", bound="TabularQ")


# set_parameters also takes a model file, which BaseAlgorithm's signature does not name.
class TabularQ(  # type: ignore[misc]
    OnlineLearning, vector.BatchedLearning, EnvHandling, Persistence, BaseAlgorithm
):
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
        refuse_extra_arguments(kwargs)
        policy, env = split_policy_and_env(policy, env, self.policy_aliases)
        check_plain_arguments(verbose, seed, tensorboard_log, policy_kwargs, stats_window_size)
        env, self.env_spec, preset_values = resolve_env(env, preset, verbose)
        if env is None and _init_setup_model:
            raise TypeError(f"{type(self).__name__} needs an env to size its table (or use load(path))")
        given = {
            "learning_rate": learning_rate,
            "gamma": gamma,
            "exploration_fraction": exploration_fraction,
            "exploration_initial_eps": exploration_initial_eps,
            "exploration_final_eps": exploration_final_eps,
            "q_init": q_init,
            "trace_lambda": trace_lambda,
        }
        values = hyperparameters(given, preset_values, type(self).__name__, self.supports_traces)
        self.q_init = values["q_init"]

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
        self._init_state(values, seed)

        if _init_setup_model:
            self._setup_model()
        if isinstance(self.env, VectorEnvAdapter):
            vector.check_supported(self)

    def _init_state(self, values: dict[str, Any], seed: int | None) -> None:
        """The hyperparameters as attributes, and the state a new model starts from."""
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
        self.exploration_schedule = exploration_schedule(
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

        As in SB3, the schedules are functions of the current call's progress; see "Resuming" on
        the algorithm's docs page for when split calls equal one.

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
        check_learn_arguments(callback, tb_log_name, reset_num_timesteps, progress_bar)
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
        unknown = set(kwargs) - LOAD_OVERRIDES - {"policy_kwargs"}
        if unknown:
            raise TypeError(f"load() cannot change {sorted(unknown)}; it can change {sorted(LOAD_OVERRIDES)}")
        data, arrays = read_model_file(path, cls, max_table_bytes)
        state = model_state_from_data(data, arrays, custom_objects or {}, cls.extra_tables)
        if print_system_info:
            print("== SAVED SYSTEM INFO ==")
            print(data.get("system_info", "(not stored)"))
            print("== CURRENT SYSTEM INFO ==")
            print(system_info())
        rebuild_exploration = bool(EXPLORATION_ARGUMENTS & set(kwargs))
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
