"""A Gymnasium ``VectorEnv`` presented as an SB3 ``VecEnv``, with each autoreset mode made explicit.

SB3's VecEnvs reset an env in the step that ends its episode: ``dones[i]`` is True, the returned
observation is the next episode's first one, and the last one is in
``infos[i]["terminal_observation"]``. Gymnasium's vector envs declare one of three autoreset modes in
``metadata["autoreset_mode"]``, and :class:`VectorEnvAdapter` maps each to SB3's reading:

- ``SAME_STEP``: SB3's own rule; the final observation comes from ``info["final_obs"]``.
- ``DISABLED``: the adapter resets the finished envs itself, with
  ``env.reset(options={"reset_mask": dones})``, right after the step, so again SB3's rule.
- ``NEXT_STEP`` (Gymnasium's default, and the only mode of its vector CartPole): the step that ends
  env ``i``'s episode reports ``dones[i]``, with the last observation both as ``new_obs[i]`` and as
  ``terminal_observation``; the next step only resets env ``i`` (its action is ignored, its reward is
  0) and returns the new first observation. That step is **no transition**: the adapter marks it in
  :attr:`VectorStep.real` (False) and in ``infos[i]["autoreset_step"]``, it adds nothing to the
  episode's length or return, and ``TabularQ`` neither learns from it nor counts it in
  ``num_timesteps``.

Episode statistics are kept by the adapter, as SB3's ``Monitor`` keeps them:
``infos[i]["episode"] = {"r": return, "l": length, "t": seconds since the adapter was made}`` at each
episode end, with ``infos[i]["TimeLimit.truncated"]`` (truncated and not terminated).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from stable_baselines3.common.env_util import is_wrapped
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn

from tabular_sb3.common import kernels
from tabular_sb3.common.vector_step import VectorStep

__all__ = ["VectorEnvAdapter"]

_NO_ENVS = np.zeros(0, dtype=np.intp)
_FINAL = ("final_obs", "final_info")  # a SAME_STEP info's keys about the episode that ended
_NO_ENVS.flags.writeable = False


class VectorEnvAdapter(VecEnv):
    """A Gymnasium ``VectorEnv`` as an SB3 ``VecEnv``, for ``TabularQ`` and SB3's tools.

    ``TabularQ(vector_env)`` wraps a Gymnasium vector env in this adapter by itself; wrap it by
    hand to use it elsewhere. The module docstring gives the rule for each autoreset mode. A
    Gymnasium vector env with no ``autoreset_mode`` in its metadata is taken to be ``NEXT_STEP``
    (with a warning), as Gymnasium's own wrappers take it.

    A native vector env (Gymnasium's ``CartPoleVectorEnv``) has no sub-envs: ``get_attr`` and
    ``env_method`` reach the vector env (through its wrappers) and give the one answer for every
    index. A ``SyncVectorEnv``'s sub-envs answer ``env_is_wrapped``.

    Through SB3's ``step``, a ``NEXT_STEP`` reset step is an ordinary step with reward 0 and
    ``infos[i]["autoreset_step"] = True``: an SB3 algorithm other than ``TabularQ`` would learn
    from it, so give those ``SAME_STEP`` or ``DISABLED`` vector envs.

    :param env: the Gymnasium vector env (with its wrappers, e.g. a
        :class:`~tabular_sb3.vector.DiscretizeVectorObservation`)

    >>> import gymnasium as gym
    >>> from tabular_sb3.vector import DiscretizeVectorObservation
    >>> envs = gym.make_vec("CartPole-v1", num_envs=2, vectorization_mode="vector_entry_point")
    >>> grid = {"low": [-2.4, -3, -0.21, -3.5], "high": [2.4, 3, 0.21, 3.5]}
    >>> envs = DiscretizeVectorObservation(envs, (1, 1, 6, 12), **grid)
    >>> venv = VectorEnvAdapter(envs)
    >>> venv.num_envs, venv.observation_space, venv.autoreset_mode
    (2, Discrete(72), <AutoresetMode.NEXT_STEP: 'NextStep'>)
    >>> venv.seed(0)
    [0, 1]
    >>> obs = venv.reset()
    >>> obs, rewards, dones, infos = venv.step(np.array([1, 0]))
    >>> obs.shape, rewards.tolist(), dones.tolist()
    ((2,), [1.0, 1.0], [False, False])
    """

    def __init__(self, env: VectorEnv) -> None:
        if not isinstance(env, VectorEnv):
            raise TypeError(f"VectorEnvAdapter needs a gymnasium.vector.VectorEnv, got {type(env).__name__}")
        if not isinstance(env.num_envs, int) or env.num_envs < 1:
            raise ValueError(f"the vector env must hold at least one env, got num_envs={env.num_envs!r}")
        mode = env.metadata.get("autoreset_mode")
        if mode is None:
            warnings.warn(
                f"{env} has no 'autoreset_mode' in its metadata; taking it to be NEXT_STEP, "
                "as Gymnasium does",
                stacklevel=2,
            )
            mode = AutoresetMode.NEXT_STEP
        self.autoreset_mode = AutoresetMode(mode)
        self.venv = env
        self._actions: np.ndarray | None = None
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._pending_reset = np.zeros(self.num_envs, dtype=np.bool_)
        self._no_resets = np.zeros(self.num_envs, dtype=np.bool_)  # what SAME_STEP and DISABLED pend
        self._no_resets.flags.writeable = False
        self._returns = np.zeros(self.num_envs, dtype=np.float64)
        # Episode lengths as the step count minus each episode's start: one addition per step.
        self._steps = 0
        self._starts = np.zeros(self.num_envs, dtype=np.int64)
        self._started = time.time()

    # ------------------------------------------------------------------ stepping
    def reset(self) -> Any:
        """Reset every env (with the seed from :meth:`seed` and the options from ``set_options``).

        :return: the first observations
        """
        seed = self._seeds[0]  # a vector env takes one seed for the whole batch
        options = self._options[0] or None
        obs, info = self.venv.reset(seed=seed, options=options)
        self._reset_seeds()
        self._reset_options()
        split = _split_infos(info, self.num_envs)
        self.reset_infos = [split.get(i, {}) for i in range(self.num_envs)]
        # A new array: the last one is the previous step's dones, which the caller may still hold.
        self._pending_reset = np.zeros(self.num_envs, dtype=np.bool_)
        self._returns[:] = 0.0
        self._starts[:] = self._steps
        return obs

    @property
    def resetting(self) -> np.ndarray:
        """Which envs the next step only resets (``NEXT_STEP``: their episode ended), a copy."""
        next_step = self.autoreset_mode is AutoresetMode.NEXT_STEP
        return self._pending_reset.copy() if next_step else np.zeros(self.num_envs, dtype=np.bool_)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise ValueError("step_wait() needs step_async(actions) first")
        step = self.step_batch(self._actions)
        self._actions = None
        return step.obs, step.rewards, step.dones, step.infos(self.num_envs)

    def step_batch(self, actions: np.ndarray) -> VectorStep:
        """Step every env and apply the autoreset rule (see the module docstring).

        This is what ``TabularQ``'s vector loop calls: the arrays of a step, without SB3's list of
        info dicts (:meth:`VectorStep.infos` builds it).

        :param actions: one action per env
        :return: the step
        """
        obs, rewards, terminated, truncated, info = self.venv.step(actions)
        # Native vector envs already return these types; others are converted.
        if type(rewards) is not np.ndarray or rewards.dtype != np.float32:
            rewards = np.asarray(rewards, dtype=np.float32)
        if type(terminated) is not np.ndarray or terminated.dtype != np.bool_:
            terminated = np.asarray(terminated, dtype=np.bool_)
        if type(truncated) is not np.ndarray or truncated.dtype != np.bool_:
            truncated = np.asarray(truncated, dtype=np.bool_)
        # Checked before any kernel reads them: a wrong length would read or write out of bounds.
        expected = (self.num_envs,)
        if rewards.shape != expected or terminated.shape != expected or truncated.shape != expected:
            _refuse_step_arrays(expected, rewards=rewards, terminated=terminated, truncated=truncated)
        if type(obs) is not np.ndarray or obs.shape[:1] != expected:
            _check_observations(obs, self.num_envs)
        dones, real, n_done, n_resetting = self._flags(terminated, truncated, rewards)
        n_real = self.num_envs - n_resetting
        self._steps += 1
        env_infos = _split_infos(info, self.num_envs) if info else {}
        if not n_done:
            if self.autoreset_mode is AutoresetMode.NEXT_STEP:
                self._pending_reset = dones
            return VectorStep(
                obs, rewards, terminated, truncated, dones, real, n_real, _NO_ENVS, None, [], env_infos
            )

        done_index = dones.nonzero()[0]
        episodes = self._finish_episodes(done_index)
        obs, terminal_obs = self._terminal_observations(obs, info, dones, done_index, env_infos)
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            self._pending_reset = dones
        return VectorStep(
            obs,
            rewards,
            terminated,
            truncated,
            dones,
            real,
            n_real,
            done_index,
            terminal_obs,
            episodes,
            env_infos,
        )

    def _finish_episodes(self, done_index: np.ndarray) -> list[dict[str, Any]]:
        """The Monitor-style records of the episodes that just ended, and their counters reset."""
        now = round(time.time() - self._started, 6)
        steps = self._steps
        # An episode's length counts the steps after its start; under NEXT_STEP the reset step
        # that follows is not one of the next episode's steps, so that episode starts one later.
        next_start = steps + (self.autoreset_mode is AutoresetMode.NEXT_STEP)
        returns, starts = self._returns, self._starts
        episodes = []
        # A few episodes end per step: each is finished on its own.
        for i in done_index.tolist():
            episodes.append({"r": round(returns.item(i), 6), "l": steps - starts.item(i), "t": now})
            returns[i] = 0.0
            starts[i] = next_start
        return episodes

    def _terminal_observations(
        self, obs: Any, info: dict[str, Any], dones: np.ndarray, done_index: np.ndarray, env_infos: dict
    ) -> tuple[Any, Any]:
        """The observations to go on from, and the ended episodes' last ones (None under NEXT_STEP)."""
        terminal_obs = None
        if self.autoreset_mode is AutoresetMode.SAME_STEP:
            terminal_obs = _final_observations(info, done_index)
            for i in done_index.tolist():
                # The next episode's first info (its action mask), kept as DISABLED and SB3 keep it.
                self.reset_infos[i] = {k: v for k, v in env_infos.get(i, {}).items() if k not in _FINAL}
                env_infos.get(i, {}).pop("final_obs", None)
                final_info = env_infos.get(i, {}).pop("final_info", None)
                if final_info:  # the episode's last step's info, as SB3 reports it
                    env_infos[i] = {**env_infos.get(i, {}), **final_info}
        elif self.autoreset_mode is AutoresetMode.DISABLED:
            terminal_obs = _take(obs, done_index)
            obs, reset_info = self.venv.reset(options={"reset_mask": dones.copy()})
            for i, extra in _split_infos(reset_info, self.num_envs).items():
                if dones[i]:
                    self.reset_infos[i] = extra
        return obs, terminal_obs

    def _flags(
        self, terminated: np.ndarray, truncated: np.ndarray, rewards: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray | None, int, int]:
        """``dones``, ``real`` (None when every env made a transition), the number of dones and of
        reset steps; the episode returns grow by the rewards."""
        pending = self._pending_reset if self.autoreset_mode is AutoresetMode.NEXT_STEP else self._no_resets
        if kernels.AVAILABLE:
            dones = np.empty(self.num_envs, dtype=np.bool_)
            real = np.empty(self.num_envs, dtype=np.bool_)
            n_done, n_resetting = kernels.step_flags(
                terminated, truncated, rewards, self._returns, pending, dones, real
            )
            return dones, real if n_resetting else None, n_done, n_resetting
        n_resetting = int(np.count_nonzero(pending))
        dones = terminated | truncated
        self._returns += rewards
        return dones, ~pending if n_resetting else None, int(np.count_nonzero(dones)), n_resetting

    def close(self) -> None:
        self.venv.close()

    # --------------------------------------------------------------- attributes
    def _layers(self) -> list[Any]:
        layers: list[Any] = []
        layer: Any = self.venv
        while layer is not None:
            layers.append(layer)
            layer = getattr(layer, "env", None) if isinstance(layer, gym.vector.VectorWrapper) else None
        return layers

    def _find(self, attr_name: str) -> Any:
        for layer in self._layers():
            try:
                return getattr(layer, attr_name)
            except AttributeError:
                continue
        raise AttributeError(f"{self.venv} has no attribute {attr_name!r}")

    def _count(self, indices: VecEnvIndices) -> int:
        return len(self._get_indices(indices))

    def _get_indices(self, indices: VecEnvIndices) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The vector env's attribute (found through its wrappers), once per index.

        :param attr_name: the attribute
        :param indices: the envs asked (they all share the vector env's answer)
        """
        return [self._find(attr_name)] * self._count(indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute on the outermost layer that has it (else on the outermost one).

        :param attr_name: the attribute
        :param value: its new value
        :param indices: accepted for SB3's signature: the vector env is one object
        """
        for layer in self._layers():
            if hasattr(layer, attr_name):
                setattr(layer, attr_name, value)
                return
        setattr(self.venv, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        """Call a method of the vector env once; its result is given for every index.

        :param method_name: the method
        :param method_args: its positional arguments
        :param indices: the envs asked
        :param method_kwargs: its keyword arguments
        """
        result = self._find(method_name)(*method_args, **method_kwargs)
        return [result] * self._count(indices)

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """Whether the sub-envs (of a ``SyncVectorEnv``) or the vector env is wrapped in ``wrapper_class``.

        :param wrapper_class: a ``gym.Wrapper`` or ``gymnasium.vector.VectorWrapper`` class
        :param indices: the envs asked
        """
        chosen = self._get_indices(indices)
        envs = getattr(self._layers()[-1], "envs", None)
        if isinstance(envs, (list, tuple)) and len(envs) == self.num_envs:
            return [is_wrapped(envs[i], wrapper_class) for i in chosen]
        wrapped = any(isinstance(layer, wrapper_class) for layer in self._layers())
        return [wrapped] * len(chosen)

    def get_images(self) -> Sequence[np.ndarray | None]:
        frames: Any = self.venv.render()
        return list(frames) if frames is not None else [None] * self.num_envs

    def __repr__(self) -> str:
        return f"VectorEnvAdapter({self.venv}, autoreset_mode={self.autoreset_mode.name})"


def _take(obs: Any, index: np.ndarray) -> Any:
    """Rows ``index`` of a batched observation (a copy: the env may reuse its buffers)."""
    if isinstance(obs, tuple):
        return tuple(np.asarray(part)[index] for part in obs)
    return np.asarray(obs)[index]


def _final_observations(info: dict[str, Any], done_index: np.ndarray) -> np.ndarray:
    final = info.get("final_obs")
    if final is None:
        raise ValueError(
            "a SAME_STEP vector env ended an episode without info['final_obs']: the adapter needs the "
            "final observation to bootstrap from"
        )
    return np.stack([np.asarray(final[i]) for i in done_index.tolist()])


def _refuse_step_arrays(expected: tuple[int], **arrays: np.ndarray) -> None:
    for name, array in arrays.items():
        if array.shape != expected:
            raise ValueError(
                f"the vector env's step returned {name} of shape {array.shape}; "
                f"expected {expected}, one per env"
            )


def _check_observations(obs: Any, n_envs: int) -> None:
    """Refuse a batch of observations that does not hold one per env (each part of a tuple)."""
    for part in obs if isinstance(obs, tuple) else (obs,):
        length = len(part) if hasattr(part, "__len__") else None
        if length != n_envs:
            shape = getattr(part, "shape", None)
            raise ValueError(
                f"the vector env returned observations of shape {shape} (length {length}); "
                f"expected {n_envs}, one per env"
            )


def _split_infos(info: dict[str, Any], n_envs: int) -> dict[int, dict[str, Any]]:
    """Gymnasium's batched info dict (values with ``_key`` masks) as per-env dicts, for envs with any."""
    out: dict[int, dict[str, Any]] = {}
    for key, value in info.items():
        if key.startswith("_"):
            continue
        if isinstance(value, dict):
            for i, entry in _split_infos(value, n_envs).items():
                out.setdefault(i, {})[key] = entry
            continue
        mask = info.get(f"_{key}")
        if mask is not None and np.shape(mask) != (n_envs,):
            raise ValueError(
                f"the vector env's info mask '_{key}' has shape {np.shape(mask)}; expected ({n_envs},)"
            )
        try:
            for i in np.flatnonzero(mask).tolist() if mask is not None else range(n_envs):
                out.setdefault(i, {})[key] = value[i]
        except (IndexError, TypeError, KeyError):
            raise ValueError(
                f"the vector env's info[{key!r}] does not hold a value per env ({n_envs})"
            ) from None
    return out
