"""One trial: train the algorithm on a sampled candidate, report each evaluation, score the last."""

from __future__ import annotations

import os
import socket
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback

from tabular_sb3.algorithms import get_algorithm
from tabular_sb3.common.eval_callback import PeriodicEvalCallback
from tabular_sb3.tune.config import EVAL_SEED_OFFSET, TuneConfig, optuna_module
from tabular_sb3.tune.space import SearchSpace

__all__ = ["objective"]

_DIVERGED = "non-finite TD update"  # the start of TabularQ's error for a TD update that overflowed


class _ReportToTrial(BaseCallback):
    """Run by :class:`PeriodicEvalCallback` after each evaluation: report it, stop if pruned."""

    def __init__(self, trial: Any) -> None:
        super().__init__()
        self.trial = trial
        self.pruned_at: int | None = None

    def _on_step(self) -> bool:
        evaluation = self.parent
        if not isinstance(evaluation, PeriodicEvalCallback):
            raise TypeError("_ReportToTrial must be a PeriodicEvalCallback's callback_after_eval")
        self.trial.report(float(evaluation.last_mean_reward), step=int(self.num_timesteps))
        if self.trial.should_prune():
            self.pruned_at = int(self.num_timesteps)
            return False  # stops learn(); the objective then raises TrialPruned
        return True


def objective(trial: Any, config: TuneConfig, space: SearchSpace) -> float:
    """Train and score one trial.

    :param trial: the Optuna trial
    :param config: the worker's configuration
    :param space: the env's search space
    :return: the mean greedy return of the last evaluation
    :raises optuna.TrialPruned: when the pruner stops the trial, or its TD updates overflow
    """
    optuna = optuna_module()
    # Which worker ran the trial, for studies shared by several processes or machines.
    trial.set_user_attr("worker", f"{socket.gethostname()}:{os.getpid()}")
    candidate = space.sample(trial)
    seed = (config.seed or 0) + trial.number
    model = get_algorithm(config.algo)(
        candidate.make_env(space.base), seed=seed, verbose=0, **candidate.hyperparameters
    )
    reporter = _ReportToTrial(trial)
    evaluation = PeriodicEvalCallback(
        candidate.make_env(space.base),
        callback_after_eval=reporter,
        eval_freq=config.eval_freq,
        n_eval_episodes=config.n_eval_episodes,
        verbose=0,
    )
    # Every trial is evaluated from the same start states.
    evaluation.eval_env.seed(EVAL_SEED_OFFSET + (config.seed or 0))
    try:
        model.learn(config.timesteps, callback=evaluation)
    except ValueError as error:
        if not str(error).startswith(_DIVERGED):
            raise
        trial.set_user_attr("diverged", str(error))
        raise optuna.TrialPruned(f"diverged: {error}") from None
    finally:
        trial.set_user_attr("timesteps", int(model.num_timesteps))
        evaluation.eval_env.close()
        if model.env is not None:
            model.env.close()
    if reporter.pruned_at is not None:
        raise optuna.TrialPruned(f"pruned at step {reporter.pruned_at}")
    return float(evaluation.history[-1]["mean_reward"])
