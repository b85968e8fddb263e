"""One row of the grades (:class:`GradeRecord`) and ``grades.csv``."""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import pathlib

from tabular_sb3.common.files import write_atomically

__all__ = ["GRADE_COLUMNS", "GradeRecord", "write_grades_csv"]

#: The columns of ``grades.csv``, in order.
GRADE_COLUMNS = (
    "submission",
    "status",
    "reason",
    "source",
    "mean_return",
    "std_return",
    "success_rate",
    "optimal_action_rate",
    "value_gap",
    "picture",
)
# A spreadsheet runs a cell that starts with one of these as a formula: a file name could.
_FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")


@dataclasses.dataclass
class GradeRecord:
    """The grades of one submission.

    :param submission: the submission's path, as given (a folder's entries below it)
    :param status: ``"graded"`` or ``"refused"``
    :param reason: why it was refused (empty when graded)
    :param source: ``"table"`` for a ``.npy`` table, else the algorithm that saved the model file
    :param mean_return: the mean return of the greedy episodes
    :param std_return: their standard deviation
    :param success_rate: the share of episodes the preset's criterion counts as a success (None
        without a criterion)
    :param optimal_action_rate: the share of reachable states whose greedy action is optimal (None
        without an exact optimum)
    :param value_gap: V* minus the greedy policy's exact value over the start states (None without
        an exact optimum)
    :param picture: the picture's path relative to the output folder (empty when none)
    """

    submission: str
    status: str
    reason: str = ""
    source: str = ""
    mean_return: float | None = None
    std_return: float | None = None
    success_rate: float | None = None
    optimal_action_rate: float | None = None
    value_gap: float | None = None
    picture: str = ""

    @property
    def graded(self) -> bool:
        """Whether the submission was graded."""
        return self.status == "graded"

    def as_row(self) -> dict[str, str]:
        """The record as ``grades.csv`` writes it: numbers in full (``repr``), None as empty."""
        row = {}
        for column in GRADE_COLUMNS:
            value = getattr(self, column)
            row[column] = "" if value is None else repr(value) if isinstance(value, float) else str(value)
        return row


def csv_safe(text: str) -> str:
    """A text cell that a spreadsheet shows as text: a leading formula character gets a quote."""
    return f"'{text}" if text.startswith(_FORMULA_STARTS) else text


def write_grades_csv(path: pathlib.Path, records: list[GradeRecord]) -> None:
    """Write ``grades.csv``: one row per record, in :data:`GRADE_COLUMNS` order.

    :param path: the file
    :param records: the grades
    """
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=GRADE_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for record in records:
        row = record.as_row()
        row["submission"], row["reason"] = csv_safe(row["submission"]), csv_safe(row["reason"])
        writer.writerow(row)
    content = buffer.getvalue().encode("utf-8")
    write_atomically(path, lambda file: file.write(content))


def shown_number(value: float | None, digits: int = 4) -> str:
    """A number for the report: ``digits`` significant digits, ``-`` for None."""
    if value is None:
        return "-"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return f"{value:.{digits}g}"
