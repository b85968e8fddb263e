"""Per-visit step sizes as the learn loop reads them: ``PerVisitStepSize.rates()``, a dict by count."""

from __future__ import annotations

import pytest

from tabular_sb3 import TabularQ
from tabular_sb3.common.schedules import PerVisitStepSize
from tabular_sb3.common.step_sizes import StepSizes


@pytest.mark.parametrize(
    "step", [PerVisitStepSize(0.5, power=1.0, floor=0.02, offset=20), PerVisitStepSize(1.0, power=0.7)]
)
def test_rates_are_at_for_every_count_and_kept_between_calls(step):
    rates = step.rates()
    counts = [1, 2, 3, 50, 481, 482, 10_000, 70_000, 3]
    assert [rates[count] for count in counts] == [step.at(count) for count in counts]
    assert step.rates() is rates


def test_rates_follow_a_changed_field():
    step = PerVisitStepSize(0.5, power=1.0)
    first = step.rates()[4]
    step.initial = 1.0
    assert step.rates()[4] == step.at(4) == 2 * first


def test_counts_past_the_limit_are_computed_and_not_kept():
    rates = StepSizes(lambda count: 1.0 / count, limit=10)
    assert rates[5] == 0.2
    assert rates[20] == 0.05
    assert sorted(rates) == [5]


def test_a_per_visit_model_learns_the_same_with_a_fresh_or_a_used_step_size():
    used = PerVisitStepSize(0.5, power=1.0, floor=0.02, offset=20)
    TabularQ("CartPole-v1", seed=1, learning_rate=used).learn(1_000)  # fills used.rates()
    fresh = PerVisitStepSize(0.5, power=1.0, floor=0.02, offset=20)
    tables = [TabularQ("CartPole-v1", seed=0, learning_rate=s).learn(2_000).q_table for s in (used, fresh)]
    assert (tables[0] == tables[1]).all()
