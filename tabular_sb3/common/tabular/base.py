"""The tabular base class: what every algorithm of the family shares, as one SB3 ``BaseAlgorithm``.

:class:`TabularAlgorithm` owns construction and its checks, env handling, ``predict``, the two
learn loops (:mod:`~tabular_sb3.common.tabular.sb3_path` for SB3 VecEnvs and
:mod:`~tabular_sb3.common.tabular.vector_path` for Gymnasium vector envs), DQN's logs and the
model file. An algorithm subclasses it and gives its update rule through :meth:`_make_rule`
(a :class:`~tabular_sb3.common.tabular.rule.TDRule`); everything else is written here once.
"""

from __future__ import annotations

import io
import pathlib
from collections.abc import Iterable
from typing import Any, ClassVar, TypeVar

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium.vector import VectorEnv
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.vec_env import VecEnv

from tabular_sb3.common import masks
from tabular_sb3.common.archive import write_archive
from tabular_sb3.common.env_ids import LoadedEnvSpec
from tabular_sb3.common.env_spec import SuccessCriterion
from tabular_sb3.common.tabular import arguments as args
from tabular_sb3.common.tabular import (
    field_names,
    logs,
    masked_loop,
    model_file,
    model_load,
    sb3_path,
    vector_path,
)
from tabular_sb3.common.tabular.batched_write import BatchedWrite
from tabular_sb3.common.tabular.explorer import BatchedEpsilonGreedy, EpsilonGreedy
from tabular_sb3.common.tabular.policies import TabularPolicy
from tabular_sb3.common.tabular.rule import ScalarWrite, TDRule
from tabular_sb3.common.tabular.td_write import TDStats
from tabular_sb3.common.tile_coding import find_tile_coder
from tabular_sb3.common.vector_adapter import VectorEnvAdapter
from tabular_sb3.common.wrappers import find_discretizer

__all__ = ["TabularAlgorithm"]

SelfTabular = TypeVar("SelfTabular", bound="TabularAlgorithm")


class TabularAlgorithm(BaseAlgorithm):
    """The base of the tabular algorithms: a table of action values with DQN's interface.

    Subclasses set :attr:`algorithm_name` and give their update rule in :meth:`_make_rule`; the
    arguments are those of :class:`~tabular_sb3.TabularQ`, which documents them.

    :param args: :class:`~tabular_sb3.TabularQ`'s positional arguments (``policy``, ``env``)
    :param kwargs: :class:`~tabular_sb3.TabularQ`'s keyword arguments (``learning_rate``, ``gamma``,
        ..., ``preset``); ``_init_setup_model=False`` leaves the table to be built later (``load``)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"TabularPolicy": TabularPolicy}
    #: The name a saved file records, and ``--algo``/``--algos`` accept (``tabular_sb3.algorithms``).
    algorithm_name: ClassVar[str] = ""
    #: Whether ``trace_lambda > 0`` is an algorithm of the family (a preset's lambda is dropped if not).
    supports_traces: ClassVar[bool] = False
    #: Whether the rule has a batched form, for the vector path (a Gymnasium VectorEnv).
    batched_rule: ClassVar[bool] = True
    #: Whether the rule learns under action masks (False: ``learn`` refuses a masked env up front).
    supports_masks: ClassVar[bool] = True
    #: Whether it learns on tile-coded observations (False: refused as the table is built).
    supports_tile_coding: ClassVar[bool] = True
    #: Arrays of ``q_table``'s shape and dtype, attributes of the model, saved and loaded beside it.
    extra_tables: ClassVar[tuple[str, ...]] = ()
    #: The algorithm's own ``data`` fields, for the state its rule keeps across ``learn`` calls.
    extra_fields: ClassVar[dict[str, model_file.Field]] = {}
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
        name = type(self).__name__
        args.refuse_extra_arguments(kwargs, name)
        policy, env = args.split_policy_and_env(policy, env, self.policy_aliases, name)
        args.check_plain_arguments(verbose, seed, tensorboard_log, policy_kwargs, stats_window_size)
        env, self.env_spec, preset_values = args.resolve_env(env, preset, verbose, name)
        if env is None and _init_setup_model:
            raise TypeError(f"{name} needs an env to size its table (or use {name}.load(path))")
        given = {
            "learning_rate": learning_rate,
            "gamma": gamma,
            "exploration_fraction": exploration_fraction,
            "exploration_initial_eps": exploration_initial_eps,
            "exploration_final_eps": exploration_final_eps,
            "q_init": q_init,
            "trace_lambda": trace_lambda,
        }
        values = args.hyperparameters(given, preset_values, name, self.supports_traces)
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
        self._init_state(values, seed)
        if _init_setup_model:
            self._setup_model()
        if isinstance(self.env, VectorEnvAdapter):
            vector_path.check_supported(self)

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
        self._reset_unlearned = False  # a call reset the env, and stopped before its loop began
        self.exploration_rate = self.exploration_initial_eps
        self.discretizer = find_discretizer(self.env) if self.env is not None else None
        self.tile_coder = find_tile_coder(self.env) if self.env is not None else None
        self._active_explorer: EpsilonGreedy | None = None  # learn's, while it runs
        self._td_stats = TDStats()
        self._updates_at_rate_record = 0
        self._applied_rate: float | None = None  # the last mean per-visit step size logged
        self._rng = np.random.default_rng(seed)
        self._pending_draws: list[float] = []
        self._use_masking: bool | str = True  # learn's choice of masks (common/masks.py)
        self._last_masks: np.ndarray | None = None  # the masks of _last_obs, when learn read them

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
        args.check_tile_coding(self)
        self.exploration_schedule = args.exploration_schedule(
            self.exploration_initial_eps, self.exploration_final_eps, self.exploration_fraction
        )
        self._sync_encoder()

    def set_random_seed(self, seed: int | None = None) -> None:
        """Seed SB3's generators and the model's own.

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

    # ------------------------------------------------------------------ the update rule
    def _make_rule(
        self, explorer: EpsilonGreedy | BatchedEpsilonGreedy, write: ScalarWrite | BatchedWrite
    ) -> TDRule:
        """The algorithm's update rule for one ``learn`` call, on the ``write`` the loop built: scalar
        (the SB3 path, with traces when ``trace_lambda > 0``) or batched (the vector path)."""
        raise NotImplementedError(f"{type(self).__name__} gives no update rule")

    @classmethod
    def _check_extra_tables(cls, tables: dict[str, np.ndarray]) -> None:
        """Refuse (``ValueError``) a file's ``q_table`` and :attr:`extra_tables` that disagree."""

    # ------------------------------------------------------------------ prediction
    def predict(
        self,
        observation: Any,
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
        action_masks: np.ndarray | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """Epsilon-greedy actions with the current ``exploration_rate`` (drawn as ``learn`` draws
        them), or greedy ones (ties to the lowest action, as ``numpy.argmax``); with
        ``action_masks``, among each observation's valid actions only, as ``MaskablePPO.predict``.

        :param observation: one observation or a batch: encoded (table rows, tile indices), or raw
            observations of the env before the model's discretizer or tile coder
        :param state: unused (no recurrent state), returned as given
        :param episode_start: unused
        :param deterministic: greedy actions if True
        :param action_masks: one flag per action (True: valid) for each observation, shaped
            ``(n_actions,)`` or ``(batch, n_actions)``; None: every action is valid
        :return: the actions (an array of shape ``()`` for one observation, as DQN's) and ``state``
        """
        rows, vectorized = self.policy.obs_to_index(observation)
        if action_masks is not None:
            actions = masked_loop.predict_masked(self, rows, deterministic, action_masks)
        elif deterministic:
            actions = self.policy.greedy_actions(rows)
        else:
            actions = self._explore(rows.reshape(len(rows), -1).tolist())
        return (actions if vectorized else actions.reshape(())), state

    def _explore(self, states: list[list[int]], valid: list[list[int]] | None = None) -> np.ndarray:
        """Epsilon-greedy actions for states given as their active rows (among the ``valid`` ones),
        from the running ``learn``'s explorer or one that resumes the model's pending draws."""
        explorer = self._active_explorer or EpsilonGreedy(
            self.policy.n_actions, self._rng, self._pending_draws
        )
        epsilon, values_of = self.exploration_rate, self.policy.state_values
        if valid is None:
            chosen = [explorer.choose(rows, epsilon, values_of) for rows in states]
        else:
            pairs = zip(states, valid, strict=True)
            chosen = [explorer.choose_valid(rows, epsilon, values_of, actions) for rows, actions in pairs]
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

    # ------------------------------------------------------------------ learn
    def learn(
        self: SelfTabular,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
        use_masking: bool | str = True,
    ) -> SelfTabular:
        """Learn for ``total_timesteps`` env steps (summed over the VecEnv's envs).

        :param total_timesteps: env steps to learn for (added to ``num_timesteps`` when it is not reset)
        :param callback: callback(s) called at every step, as in SB3
        :param log_interval: dump the logs every ``log_interval`` episodes (None: never; on a
            Gymnasium vector env, every ``log_interval * 1000`` vector steps)
        :param tb_log_name: the TensorBoard run name (default: the class name, as ``TabularQ_1``)
        :param reset_num_timesteps: restart the counters and the TensorBoard run (the table is kept)
        :param progress_bar: display a progress bar (tqdm and rich)
        :param use_masking: True: mask actions with the env's ``action_masks()`` when it has one
            (sb3-contrib's convention); ``"info"``: with ``info["action_mask"]`` (Gymnasium's,
            Taxi-v4); False: no masks
        :return: the model itself
        """
        tb_log_name = type(self).__name__ if tb_log_name is None else tb_log_name
        args.check_learn_arguments(
            self, total_timesteps, log_interval, callback, tb_log_name, reset_num_timesteps, progress_bar
        )
        masking = masks.check_use_masking(use_masking)
        on_vector_env = isinstance(self.env, VectorEnvAdapter)
        if on_vector_env:
            vector_path.check_supported(self)
        args.check_masks_supported(self, masking, on_vector_env)
        self._use_masking = masking
        # Every argument is checked: from here on, learning changes the model.
        # The env is reset unless this call continues the last one's episodes: no episode goes on
        # then, nor after a call that reset the env and stopped before its loop (a callback raising).
        self._continues_episode = not (reset_num_timesteps or self._last_obs is None or self._reset_unlearned)
        if not self._continues_episode:
            self._traces = None
            self._reset_unlearned = True
        total_timesteps, callback = self._setup_learn(
            int(total_timesteps), callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
        self.exploration_rate = self.exploration_schedule(self._current_progress_remaining)
        callback.on_training_start(locals(), globals())
        self._reset_unlearned = False
        if on_vector_env:
            vector_path.learn_vector(self, callback, total_timesteps, log_interval)
        else:
            sb3_path.learn_vec_env(self, callback, total_timesteps, log_interval)
        self._record_train()
        callback.on_training_end()
        return self

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        if progress_bar and isinstance(self.env, VectorEnvAdapter):
            callback, progress_bar = vector_path.with_progress_bar(callback), False
        return super()._init_callback(callback, progress_bar)

    def dump_logs(self) -> None:
        """Write the logs, with DQN's keys and DQN's choice of what goes to TensorBoard."""
        logs.dump_logs(self)

    def _record_train(self, exact: bool = True) -> None:
        """Record DQN's ``train/*`` keys (:func:`~tabular_sb3.common.tabular.logs.record_train`)."""
        logs.record_train(self, exact)

    # ------------------------------------------------------------------ envs
    @staticmethod
    def _wrap_env(env: GymEnv | VectorEnv, verbose: int = 0, monitor_wrapper: bool = True) -> VecEnv:
        # SB3 would put a Gymnasium vector env in a Monitor and a DummyVecEnv, as if it were one env.
        return BaseAlgorithm._wrap_env(vector_path.vector_env_for_table(env), verbose, monitor_wrapper)

    def set_env(self, env: GymEnv | VectorEnv, force_reset: bool = True) -> None:
        """Use another env with the same spaces and number of envs (a ``ValueError`` otherwise).

        :param env: the new env
        :param force_reset: reset it before the next ``learn`` (False: go on from the last observation)
        """
        env = self._wrap_env(env, self.verbose)
        if env.num_envs != self.n_envs:
            raise ValueError(
                f"set_env needs {self.n_envs} envs like the model, got {env.num_envs}; "
                f"use {type(self).__name__}.load(path, env=env) to change the number of envs"
            )
        self._check_env(env)
        super().set_env(env, force_reset=force_reset)

    def _check_env(self, env: VecEnv) -> None:
        """Refuse an env whose spaces, discretizer or tile coder differ from the model's."""
        args.check_env(self, env)

    def make_env(self, allow_import: bool = False, **make_kwargs: Any) -> gym.Env:
        """Build a new env like the one this model was trained on (preset, discretizer and all).

        :param allow_import: for a loaded model, also make an id that names a module or is not
            registered (only for a file you trust: ``"module:Env"`` imports ``module``)
        :param make_kwargs: extra ``gym.make`` arguments, e.g. ``render_mode="rgb_array"``
        :return: the env (not vectorized)
        """
        if self.env_spec is None:
            raise ValueError(
                "this model was built from an env object, not an env id, so it cannot rebuild its env; "
                "build it yourself, with the same DiscretizeObservation"
            )
        if isinstance(self.env_spec, LoadedEnvSpec):  # a loaded spec checks its id first
            make_kwargs["allow_import"] = allow_import
        return self.env_spec.make_env(**make_kwargs)

    @property
    def success_criterion(self) -> SuccessCriterion | None:
        """The success criterion of the model's preset (None without a preset)."""
        return None if self.env_spec is None else self.env_spec.success

    def _sync_encoder(self) -> None:
        """Let ``predict`` encode raw observations with the model's tile coder or discretizer."""
        self.policy.rows.encode_with(self.tile_coder if self.tile_coder is not None else self.discretizer)

    # ------------------------------------------------------------------ save and load
    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
    ) -> None:
        """Save the model to a zip of JSON and ``.npy`` members (nothing pickled), atomically; as in
        SB3, ``.zip`` is appended to a path without a suffix.

        :param path: a path or a writable binary file object
        :param exclude: saved attributes to leave out, as in SB3 (``gamma``, ``_rng``, ...); ``load``
            gives them the preset's value, else the default; the table's own fields are refused
        :param include: names to keep even if ``exclude`` lists them
        """
        excluded = field_names.excluded_fields(type(self), exclude, include)
        data, arrays = model_file.model_to_file(self, excluded)
        write_archive(path, data, arrays, kind="model")

    @classmethod
    def load(
        cls: type[SelfTabular],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | VectorEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        max_table_bytes: int | None = None,
        **kwargs: Any,
    ) -> SelfTabular:
        """Load a model saved by :meth:`save`. Loading never runs code from the file.

        :param path: a path (``.zip`` is tried too) or a readable binary file object
        :param env: the env to continue on; its spaces must equal the saved ones
        :param device: accepted for SB3's signature; the table lives on the CPU
        :param custom_objects: fields to take from this dict instead of the file, checked alike
        :param print_system_info: print the saving system's and this system's versions
        :param force_reset: reset ``env`` before the next ``learn`` (False: the saved last observation)
        :param max_table_bytes: accept tables up to this size (default: the library's limit)
        :param kwargs: hyperparameters to change on the loaded model (e.g. ``gamma=0.9``)
        :return: the model
        """
        args.check_load_overrides(kwargs)
        rebuild_exploration = bool(args.EXPLORATION_ARGUMENTS & set(kwargs))
        options = (device, custom_objects, print_system_info, force_reset, max_table_bytes, kwargs)
        return model_load.load_model(cls, path, env, *options, rebuild_exploration)  # type: ignore[return-value]

    def get_parameters(self) -> dict[str, dict]:
        """The table, as ``{"policy": {"q_table": array, "visits": array}}`` (copies)."""
        return {"policy": {"q_table": self.policy.q_table.copy(), "visits": self.policy.visits.copy()}}

    # BaseAlgorithm's signature names torch tensors; a table takes numpy arrays.
    def set_parameters(  # type: ignore[override]
        self,
        load_path_or_dict: str | pathlib.Path | io.BufferedIOBase | dict[str, dict],
        exact_match: bool = True,
        device: th.device | str = "auto",
    ) -> None:
        """Set the table from :meth:`get_parameters`'s dict or from a saved model file.

        :param load_path_or_dict: a dict like ``get_parameters()``'s, or a model file (checked whole)
        :param exact_match: require both ``q_table`` and ``visits`` (otherwise either may be given)
        :param device: accepted for SB3's signature; the table lives on the CPU
        """
        if isinstance(load_path_or_dict, dict):
            given = args.parameters_dict(load_path_or_dict, exact_match)
        else:
            limit = self.policy.max_table_bytes
            arrays = model_load.read_model_file(load_path_or_dict, type(self), None, limit).arrays
            given = {name: arrays[name] for name in ("q_table", "visits")}
        self.policy.set_arrays(given)
        # Tables derived from q_table (Double Q's) start again from it.
        for name in self.extra_tables:
            setattr(self, name, self.policy.q_table.copy())
