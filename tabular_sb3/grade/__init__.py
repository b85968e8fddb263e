"""``tabular-sb3 grade``: grading a class's Q-learning tables against the exact optimum.

:func:`grade` takes the students' submissions (``.npy`` Q-tables, model files of any algorithm of
the package, folders of them) and an env id, and gives one :class:`GradeRecord` per submission:
the greedy policy's mean return and success rate over the same seeded episodes for everyone, and,
for an env with an exact optimum (FrozenLake, Taxi, CliffWalking), its optimal-action rate and value
gap by exact policy evaluation. A hostile or broken file is a refused record with its reason; nothing
in it is run. Given ``out``, it writes ``grades.csv``, ``report.md`` and a picture per submission.

The package: :mod:`~tabular_sb3.grade.target` (the env, preset and optimum),
:mod:`~tabular_sb3.grade.submissions` (reading or refusing a file), :mod:`~tabular_sb3.grade.scoring`
(episodes and exact scores), :mod:`~tabular_sb3.grade.records`, :mod:`~tabular_sb3.grade.report` and
:mod:`~tabular_sb3.grade.pictures` (the outputs), :mod:`~tabular_sb3.grade.grading` (:func:`grade`).
"""

from tabular_sb3.grade.grading import DEFAULT_EPISODES, grade, grade_one
from tabular_sb3.grade.records import GRADE_COLUMNS, GradeRecord
from tabular_sb3.grade.submissions import Refused, Submission, expand_submissions, read_submission
from tabular_sb3.grade.target import GradingTarget

__all__ = [
    "DEFAULT_EPISODES",
    "GRADE_COLUMNS",
    "GradeRecord",
    "GradingTarget",
    "Refused",
    "Submission",
    "expand_submissions",
    "grade",
    "grade_one",
    "read_submission",
]
