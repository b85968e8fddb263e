"""Watkins's Q(lambda) through the compiled trace update gives the numpy code's results, bit for bit.

``kernels.AVAILABLE`` decides, when a rule is built, whether its trace update runs the compiled
kernel (numba installed, a float64 table) or the numpy code; these tests build both on the same
table and compare every array after every transition, and check the golden tables with numba hidden.
"""

from __future__ import annotations

import hashlib
from types import SimpleNamespace

import numpy as np
import pytest

from tabular_sb3.common import kernels
from tabular_sb3.common.schedules import PerVisitStepSize
from tabular_sb3.common.tabular.td_write import TDStats
from tabular_sb3.common.tabular.traces import TraceWrite
from tabular_sb3.tabular_q import WatkinsQLambda

needs_numba = pytest.mark.skipif(not kernels.AVAILABLE, reason="needs the fast extra (numba)")

STEP_SIZES = {
    "constant": None,
    "per-visit power 1": PerVisitStepSize(0.5, power=1.0, floor=0.05, offset=500),
    "per-visit power 0.7": PerVisitStepSize(0.9, power=0.7, floor=0.0, offset=3),
    "per-visit power 0.5 floor": PerVisitStepSize(1.0, power=0.5, floor=0.2, offset=1),
}


def _rule(monkeypatch, compiled: bool, n_rows: int, dtype: str, step_size, seed: int = 3):
    monkeypatch.setattr(kernels, "AVAILABLE", compiled)
    rng = np.random.default_rng(seed)
    q_rows = rng.uniform(-1.0, 1.0, size=(n_rows, 3)).astype(dtype)
    visits = rng.integers(0, 50, size=(n_rows, 3)).astype(np.int64)
    stats = TDStats()
    write = TraceWrite(q_rows, visits, stats, 0.97, trace_lambda=0.9, n_envs=2, step_size=step_size)
    # The rule reads the model's gamma and table only.
    model = SimpleNamespace(gamma=0.97, policy=SimpleNamespace(q_rows=q_rows), exploration_rate=0.1)
    return WatkinsQLambda(model, None, write), q_rows, visits, stats


def _transitions(n_rows: int, n_tilings: int, count: int, seed: int = 5):
    rng = np.random.default_rng(seed)
    for k in range(count):
        rows = sorted(rng.choice(n_rows, size=n_tilings, replace=False).tolist())
        ahead = None if k % 7 == 6 else sorted(rng.choice(n_rows, size=n_tilings, replace=False).tolist())
        yield (
            int(k % 2),
            rows,
            int(rng.integers(3)),
            float(rng.normal()),
            ahead,
            float(rng.uniform(0.01, 0.5)),
        )


@needs_numba
@pytest.mark.parametrize("step_name", list(STEP_SIZES))
@pytest.mark.parametrize("n_tilings", [1, 7, 8, 12, 17])
def test_the_compiled_trace_update_is_the_numpy_code_bit_for_bit(monkeypatch, step_name, n_tilings):
    n_rows = 40
    fast = _rule(monkeypatch, True, n_rows, "float64", STEP_SIZES[step_name])
    slow = _rule(monkeypatch, False, n_rows, "float64", STEP_SIZES[step_name])
    assert fast[0].table._floats is not None
    assert slow[0].table._floats is None
    for k, (env, rows, action, reward, ahead, lr) in enumerate(_transitions(n_rows, n_tilings, 300)):
        for rule, *_ in (fast, slow):
            if ahead is None:  # a terminal transition: no bootstrap, and the episode's traces end
                rule.learn_final(env, rows, action, reward, ahead, lr)
            else:
                rule.learn(env, rows, action, reward, ahead, lr)
            if k % 23 == 22:
                rule.table.end_episode(env)
            if k % 11 == 10:
                rule.after_actions([0, 1], [True, False])
        for mine, theirs in zip(fast[1:3], slow[1:3], strict=True):
            assert mine.tobytes() == theirs.tobytes(), f"after transition {k}"
        if ahead is not None:  # the kernel's values of the state it moved to are numpy's
            assert fast[0].values(ahead) == slow[0].values(ahead) == slow[1][ahead].sum(axis=0).tolist()
        assert fast[0].table.state().tobytes() == slow[0].table.state().tobytes()
        if fast[0].table._rates is not None:
            assert fast[0].table._rates.tobytes() == slow[0].table._rates.tobytes()
    assert fast[3].pending == slow[3].pending  # the same TD errors, as Python floats


@pytest.mark.parametrize("compiled", [False, *([True] if kernels.AVAILABLE else [])])
@pytest.mark.parametrize(
    ("reward", "message"), [(1e308, "TD target"), (float("inf"), "inf"), (float("nan"), "nan")]
)
@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")  # the numpy code's own check
def test_a_refused_trace_update_changes_nothing(monkeypatch, compiled, reward, message):
    rule, q_rows, visits, stats = _rule(monkeypatch, compiled, 20, "float64", STEP_SIZES["per-visit power 1"])
    rule.learn(0, [1, 4], 2, 0.5, [3, 6], 0.1)  # traces on two entries
    q_rows[1, 2] = 1.7e308  # finite, but a traced entry that a huge TD error pushes past the largest float
    before = [array.copy() for array in (q_rows, visits, rule.table.state(), rule.table._rates)]
    pending = list(stats.pending)
    with pytest.raises(FloatingPointError, match=message):
        rule.learn(0, [2, 5], 1, reward, [7, 8], 0.1)
    after = (q_rows, visits, rule.table.state(), rule.table._rates)
    for old, new in zip(before, after, strict=True):
        assert old.tobytes() == new.tobytes()
    assert stats.pending == pending


@pytest.mark.parametrize("compiled", [False, True])
def test_a_float32_table_keeps_the_numpy_code(monkeypatch, compiled):
    rule, *_ = _rule(monkeypatch, compiled, 10, "float32", None)
    assert isinstance(rule, WatkinsQLambda)
    assert rule.table._floats is None


@pytest.mark.parametrize("case", ["MountainCar-default", "MountainCar-default-resume", "Taxi-traces"])
def test_golden_trace_tables_without_numba(monkeypatch, tmp_path, case):
    from test_golden import CASES, GOLDEN

    monkeypatch.setattr(kernels, "AVAILABLE", False)
    model = CASES[case](tmp_path)
    digests = tuple(
        hashlib.sha1(np.ascontiguousarray(array).tobytes()).hexdigest()
        for array in (model.q_table, model.policy.visits)
    )
    assert digests == GOLDEN[case]


@pytest.mark.parametrize("compiled", [True, False])
def test_sarsa_lambda_is_the_same_with_and_without_the_kernel(monkeypatch, compiled):
    """SARSA(lambda) passes its own target to the kernel: the numpy code's, bit for bit."""
    from tabular_sb3 import TabularSARSA

    monkeypatch.setattr(kernels, "AVAILABLE", compiled)
    model = TabularSARSA("MountainCar-v0", seed=0).learn(1_500)
    monkeypatch.setattr(kernels, "AVAILABLE", not compiled)
    other = TabularSARSA("MountainCar-v0", seed=0).learn(1_500)
    assert model.q_table.tobytes() == other.q_table.tobytes()
    assert (
        model.logger.name_to_value["train/learning_rate"] == other.logger.name_to_value["train/learning_rate"]
    )
