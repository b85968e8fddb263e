"""NStepSARSA: on-policy n-step SARSA (Sutton & Barto, section 7.2).

The pair taken at time ``t`` moves towards the n-step return::

    G = R_{t+1} + gamma R_{t+2} + ... + gamma^(n-1) R_{t+n} + gamma^n Q(S_{t+n}, A_{t+n})

learned once ``A_{t+n}`` is chosen (from the table before the update, as the book's pseudocode
does). So each env keeps a window of up to ``n`` transitions waiting. When an episode ends the
window is flushed with the truncated returns, oldest first: no bootstrap if it terminated, and at
a time-limit truncation the epsilon-greedy expectation at the last observation, as
:class:`~tabular_sb3.TabularSARSA` does (no next action of that episode will be taken). With
``n_steps=1`` it is TabularSARSA, bit for bit. The windows are saved in the model file
(:data:`WINDOWS_FIELD`) and resumed exactly.
"""

from __future__ import annotations

from typing import Any, ClassVar

from tabular_sb3.common.archive import InvalidModelFile
from tabular_sb3.common.checks import check_int
from tabular_sb3.common.file_fields import file_int
from tabular_sb3.common.tabular.base import TabularAlgorithm
from tabular_sb3.common.tabular.batched_write import BatchedWrite
from tabular_sb3.common.tabular.explorer import BatchedEpsilonGreedy, EpsilonGreedy, expected_value
from tabular_sb3.common.tabular.file_checks import Stored, waiting_transition
from tabular_sb3.common.tabular.model_file import Field
from tabular_sb3.common.tabular.rule import ScalarWrite, TDRule

__all__ = ["MAX_N_STEPS", "WINDOWS_FIELD", "NStepSARSA", "NStepSARSARule"]

#: A transition in a window: ``(rows, action, reward, next_rows, lr)``, as SARSA's waiting one.
Transition = tuple[list[int], int, float, list[int], float]
#: The largest ``n_steps``: a window longer than any episode is already a Monte Carlo return.
MAX_N_STEPS = 10_000
#: The model file's field holding the windows: one list of transitions per env, oldest first.
WINDOWS_FIELD = "n_step_windows"
_KEYS = ("rows", "action", "reward", "next_rows", "lr")


class NStepSARSARule(TDRule):
    """n-step SARSA's rule on the SB3 path: each env's window waits for the action ``n`` steps on.

    The return is summed as the book writes it, ``sum_k gamma**k R_(t+k+1)``, then the bootstrap
    ``gamma**n Q(S_(t+n), A_(t+n))`` added; each update reads the table as it is then.
    """

    hooks_choice = True

    def __init__(self, model: NStepSARSA, explorer: EpsilonGreedy, write: ScalarWrite) -> None:
        super().__init__(model, explorer, write)
        self.n = model.n_steps
        self.powers = [self.gamma**k for k in range(self.n + 1)]
        self.windows: list[list[Transition]] = model._windows

    def start(self) -> None:
        """Go on with the windows a previous call left if this one continues its episodes; else
        flush them with the expectation (their episodes will not go on)."""
        model: NStepSARSA = self.model  # type: ignore[assignment]
        saved = model._windows
        if model._continues_episode and len(saved) == model.n_envs:
            self.windows = saved
            return
        self.windows = model._windows = [[] for _ in range(model.n_envs)]
        for env, window in enumerate(saved):
            if window:
                self._flush(env if env < model.n_envs else 0, window, window[-1][3])

    def _discounted(self, window: list[Transition]) -> float:
        """``sum_k gamma**k R_(t+k+1)`` over the window's rewards, oldest first."""
        powers = self.powers
        total = window[0][2]
        for k in range(1, len(window)):
            total += powers[k] * window[k][2]
        return total

    def _write(self, env: int, window: list[Transition], target: float, following: list[int] | None) -> None:
        """Write the window's oldest transition towards ``target``, then drop it from the window."""
        rows, action, _, _, lr = window[0]
        self.table.write(env, rows, action, target, lr, following)
        del window[0]

    def _flush(self, env: int, window: list[Transition], following: list[int] | None) -> None:
        """Learn every transition of an ended episode's window: bootstrap from the epsilon-greedy
        expectation at ``following`` (a truncation), or not at all (None: it terminated)."""
        while window:
            target = self._discounted(window)
            if following is not None:
                target += self.powers[len(window)] * expected_value(self.values(following), self.epsilon())
            self._write(env, window, target, following)

    def learn(
        self, env: int, rows: list[int], action: int, reward: float, next_rows: list[int] | None, lr: float
    ) -> None:
        self.windows[env].append((rows, action, reward, next_rows, lr))  # type: ignore[arg-type]

    def learn_final(
        self, env: int, rows: list[int], action: int, reward: float, next_rows: list[int] | None, lr: float
    ) -> None:
        window = self.windows[env]
        window.append((rows, action, reward, next_rows, lr))  # type: ignore[arg-type]
        self._flush(env, window, next_rows)
        self.table.end_episode(env)

    def after_actions(self, chosen: list[int] | None, greedy: list[bool] | None) -> None:
        """Learn each full window's oldest transition, from the actions just chosen (None: flush
        every window with the expectation, since no action will follow)."""
        n, powers = self.n, self.powers
        for env, window in enumerate(self.windows):
            if chosen is None:
                if window:
                    self._flush(env, window, window[-1][3])
            elif len(window) == n:
                following = window[-1][3]
                bootstrap = self.values(following)[chosen[env]]
                self._write(env, window, self._discounted(window) + powers[n] * bootstrap, following)


def _transition_to_json(transition: Transition) -> dict[str, Any]:
    rows, action, reward, next_rows, lr = transition
    values = ([int(r) for r in rows], int(action), float(reward), [int(r) for r in next_rows], float(lr))
    return dict(zip(_KEYS, values, strict=True))


def _windows_to_json(windows: list[list[Transition]]) -> list[list[dict[str, Any]]]:
    return [[_transition_to_json(transition) for transition in window] for window in windows]


def _windows_field(name: str, value: Any, stored: Stored) -> list[list[Transition]]:
    """The stored windows: one list per env of the run that left them, of transitions that follow
    on from each other (each checked as SARSA's waiting ones are). Their number may differ from the
    file's ``n_envs`` (a model loaded on another number of envs, saved before it learned: its next
    ``learn`` flushes them); their length is checked against ``n_steps`` when the model takes them
    (:attr:`NStepSARSA._windows`)."""
    if not isinstance(value, list) or not value or not all(isinstance(w, list) for w in value):
        raise InvalidModelFile(f"{name} must be a non-empty list of lists of transitions, one per env")
    windows = []
    for env, entries in enumerate(value):
        if len(entries) > MAX_N_STEPS:
            raise InvalidModelFile(f"{name}[{env}] holds {len(entries)} transitions, over {MAX_N_STEPS}")
        window = [waiting_transition(f"{name}[{env}][{i}]", entry, stored) for i, entry in enumerate(entries)]
        for i in range(1, len(window)):
            if window[i][0] != window[i - 1][3]:
                raise InvalidModelFile(
                    f"{name}[{env}][{i}].rows must be the state the transition before it reached, "
                    f"{window[i - 1][3]}; got {window[i][0]}"
                )
        windows.append(window)
    return windows


class NStepSARSA(TabularAlgorithm):
    """On-policy n-step SARSA (Sutton & Barto, section 7.2) on a table, as a Stable-Baselines3 algorithm.

    TabularQ's interface with the n-step on-policy return as the target: the same arguments,
    presets, callbacks, logger keys, ``predict`` and save format, and ``n_steps``. ``n_steps=1``
    is :class:`~tabular_sb3.TabularSARSA`. It has no eligibility traces (a preset's lambda is
    dropped) and no batched form (an SB3 VecEnv, not a Gymnasium VectorEnv); tile coding works.

    :param args: :class:`~tabular_sb3.TabularQ`'s arguments
    :param n_steps: the number of rewards before the return bootstraps, from 1 to
        :data:`MAX_N_STEPS` (keyword only)
    :param kwargs: :class:`~tabular_sb3.TabularQ`'s keyword arguments

    >>> from tabular_sb3 import NStepSARSA
    >>> model = NStepSARSA("CliffWalking-v1", n_steps=4, seed=0).learn(2_000)
    >>> model.n_steps
    4
    """

    algorithm_name: ClassVar[str] = "n_step_sarsa"
    batched_rule: ClassVar[bool] = False
    #: Not under action masks yet: a window's bootstrap would need its last state's valid actions.
    supports_masks: ClassVar[bool] = False
    extra_fields: ClassVar[dict[str, Field]] = {
        "n_steps": Field(
            "n_steps",
            lambda name, value, stored: file_int(name, value, low=1, high=MAX_N_STEPS),
            int,
            "n_steps",
        ),
        WINDOWS_FIELD: Field("_windows", _windows_field, _windows_to_json),
    }

    def __init__(self, *args: Any, n_steps: int = 4, **kwargs: Any) -> None:
        self.n_steps = check_int("n_steps", n_steps, low=1, high=MAX_N_STEPS)
        super().__init__(*args, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        self._windows = [[] for _ in range(self.n_envs)]

    @property
    def _windows(self) -> list[list[Transition]]:
        """Each env's transitions waiting for the action ``n_steps`` on, oldest first."""
        return self._n_step_windows

    @_windows.setter
    def _windows(self, windows: list[list[Transition]]) -> None:
        # A file's windows are checked against the n_steps the model was built with.
        for env, window in enumerate(windows):
            if len(window) > self.n_steps:
                raise InvalidModelFile(
                    f"{WINDOWS_FIELD}[{env}] holds {len(window)} transitions, "
                    f"more than n_steps={self.n_steps}"
                )
        self._n_step_windows = windows

    def _make_rule(
        self, explorer: EpsilonGreedy | BatchedEpsilonGreedy, write: ScalarWrite | BatchedWrite
    ) -> TDRule:
        return NStepSARSARule(self, explorer, write)  # type: ignore[arg-type]
