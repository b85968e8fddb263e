"""How close any Python learn loop can come to the bare VecEnv loop: a floor for ``TabularQ.learn``.

Loops step identical ``make_vec_env`` VecEnvs of ``tabular-sb3 bench``'s MountainCar grid row
(``DiscretizeObservation``, one env), interleaved in chunks so that the machine's drifting speed
hits them all alike:

- ``bare``: pre-drawn random actions, nothing else (the bench's reference);
- ``stripped``: the least a learning loop with SB3's callback protocol must do, written inline in
  one function: an epsilon-greedy choice on a Python-list row (greedy ties broken at random),
  ``VecEnv.step``, the five locals, ``update_locals`` and ``on_step``, a one-step Q-learning update
  written to the numpy table and its visit count, the progress and the exploration schedule. No
  seam, no checks, no loss;
- ``+ explorer``, ``+ update rule``, ``+ bookkeeping``: the stripped loop with one of
  ``TabularQ.learn``'s pieces put back: the choice through ``EpsilonGreedy.choose``, the update
  through the learner's ``update`` (with its finite check and loss), or the bookkeeping (the
  observation's range check, ``_current_progress_remaining``, ``_n_updates``, ``_last_obs``);
- ``+ all three``, and ``learn``: ``TabularQ.learn`` itself, resumed chunk after chunk.

The gap between ``stripped`` and ``bare`` is what CPython charges for the Python between two env
steps; each ``+`` row shows what one of ``learn``'s seams adds to it.

Run: ``python benchmarks/loop_floor.py [--chunks 40] [--chunk 2000]``
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any, cast

import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from tabular_sb3 import TabularQ
from tabular_sb3.bench import make_bench_env
from tabular_sb3.common.presets import get_preset
from tabular_sb3.tabular_q.exploration import EpsilonGreedy
from tabular_sb3.tabular_q.q_lambda import make_rule
from tabular_sb3.tabular_q.updates import TDStats

NAME = "MountainCar-v0:grid"
PIECES = ("explorer", "update rule", "bookkeeping")


class StrippedLoop:
    """The stripped loop, resumable chunk by chunk, with some of ``learn``'s pieces put back.

    :param model: the model whose env, table, generator and callback protocol the loop uses
    :param pieces: which of :data:`PIECES` to put back
    """

    def __init__(self, model: TabularQ, pieces: tuple[str, ...] = ()) -> None:
        self.model = model
        self.pieces = pieces
        _, self.callback = model._setup_learn(10**12, None, True, "stripped", False)
        self.callback.on_training_start({}, {})
        policy = model.policy
        self.learner = make_rule(policy.q_rows, policy.visits, model.gamma, TDStats())
        self.explorer = EpsilonGreedy(policy.n_actions, model._rng, [])
        self.row = int(np.asarray(model._last_obs).item())
        self.draws: list[float] = []
        self.position = 0

    def run(self, steps: int) -> None:
        model, callback = self.model, self.callback
        env = cast(VecEnv, model.env)
        q_rows = model.policy.q_rows
        flat_q, flat_visits = q_rows.reshape(-1), model.policy.visits.reshape(-1)
        n_actions, n_states, gamma, lr = q_rows.shape[1], q_rows.shape[0], model.gamma, 0.1
        values_of, choose, update = self.learner.values, self.explorer.choose, self.learner.update
        use_explorer, use_update, use_bookkeeping = (piece in self.pieces for piece in PIECES)
        step_locals: dict[str, Any] = {"self": model, "env": env, "callback": callback}
        draws, position, row = self.draws, self.position, self.row
        end = model.num_timesteps + steps
        # The table is written here and by the learner: let both write.
        model.policy.q_table.flags.writeable = model.policy.visits.flags.writeable = True
        while model.num_timesteps < end:
            if use_explorer:
                action = choose([row], model.exploration_rate, values_of)
            else:
                if position >= len(draws) - 1:
                    draws = draws[position:] + model._rng.random(4096).tolist()
                    position = 0
                values = values_of([row])
                if draws[position] < model.exploration_rate:
                    action = int(draws[position + 1] * n_actions)
                    position += 2
                else:
                    best = max(values)
                    if values.count(best) == 1:
                        action = values.index(best)
                        position += 1
                    else:
                        ties = [a for a, value in enumerate(values) if value == best]
                        action = ties[int(draws[position + 1] * len(ties))]
                        position += 2
            actions = np.array([action])
            new_obs, rewards, dones, infos = env.step(actions)
            model.num_timesteps += 1
            step_locals["actions"], step_locals["new_obs"] = actions, new_obs
            step_locals["rewards"], step_locals["dones"], step_locals["infos"] = rewards, dones, infos
            callback.update_locals(step_locals)
            callback.on_step()
            progress = 1.0 - model.num_timesteps / end
            done = dones.item()
            next_row = new_obs.item()
            if use_bookkeeping:
                model._current_progress_remaining = progress
                if type(next_row) is not int or not 0 <= next_row < n_states:
                    raise ValueError(f"observation {next_row!r} is not a row of the table")
            if use_update:
                update(0, [row], action, rewards.item(), None if done else [next_row], lr)
            else:
                values = values_of([row])
                target = rewards.item() + (0.0 if done else gamma * max(values_of([next_row])))
                values[action] += lr * (target - values[action])
                cell = row * n_actions + action
                flat_q[cell] = values[action]
                flat_visits[cell] += 1
            if use_bookkeeping:
                model._n_updates += 1
                model._last_obs = new_obs  # type: ignore[assignment]
            model.exploration_rate = model.exploration_schedule(progress)
            row = next_row
            if done:
                model._update_info_buffer(infos, dones)
                model._episode_num += 1
        self.draws, self.position, self.row = draws, position, row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--chunks", type=int, default=40, help="chunks per loop (default 40)")
    parser.add_argument("--chunk", type=int, default=2000, help="env steps per chunk (default 2000)")
    args = parser.parse_args()
    hyperparameters = dict(get_preset("MountainCar-v0", "grid").hyperparameters)  # type: ignore[union-attr]

    def new_model() -> TabularQ:
        return TabularQ(make_bench_env(NAME), seed=0, **hyperparameters)

    bare_env = make_bench_env(NAME)
    bare_env.reset()
    loops = {"stripped": StrippedLoop(new_model())}
    for piece in PIECES:
        loops[f"+ {piece}"] = StrippedLoop(new_model(), (piece,))
    loops["+ all three"] = StrippedLoop(new_model(), PIECES)
    model = new_model()
    actions = np.random.default_rng(0).integers(3, size=(args.chunks * args.chunk, 1))
    seconds: dict[str, list[float]] = {name: [] for name in ("bare", *loops, "learn")}
    for k in range(args.chunks):
        started = time.perf_counter()
        for action in actions[k * args.chunk : (k + 1) * args.chunk]:
            bare_env.step(action)
        seconds["bare"].append(time.perf_counter() - started)
        for name, loop in loops.items():
            started = time.perf_counter()
            loop.run(args.chunk)
            seconds[name].append(time.perf_counter() - started)
        started = time.perf_counter()
        model.learn(args.chunk, reset_num_timesteps=k == 0)
        seconds["learn"].append(time.perf_counter() - started)
    print(f"{NAME}, {args.chunks} interleaved chunks of {args.chunk} steps")
    for name, values in seconds.items():
        ratios = [bare / ours for bare, ours in zip(seconds["bare"], values, strict=True)]
        print(
            f"{name:>14}: {statistics.median(values) / args.chunk * 1e6:6.2f} us/step (median chunk), "
            f"ratio to bare {statistics.median(ratios):.3f} (median of chunk pairs)"
        )


if __name__ == "__main__":
    main()
