"""``report.md``: the grades as an instructor reads them, with how they were measured."""

from __future__ import annotations

import dataclasses
import pathlib

from tabular_sb3.common.files import write_atomically
from tabular_sb3.grade.records import GradeRecord, shown_number
from tabular_sb3.grade.target import GradingTarget

__all__ = ["GradingSettings", "render_report", "write_report"]

_SUCCESS_WORDS = {
    "terminated": "it ends in a terminal state (the goal)",
    "truncated": "it lasts to the time limit",
}


@dataclasses.dataclass(frozen=True)
class GradingSettings:
    """How a class was graded, for the report's header.

    :param env_id: the env id
    :param preset: the preset's name, or None
    :param gamma: the discount of the exact values
    :param episodes: the greedy episodes per submission
    :param seed: the first episode's seed
    :param exact: whether the env has an exact optimum (value gaps and optimal-action rates)
    :param success: the success criterion, in words, or None
    """

    env_id: str
    preset: str | None
    gamma: float
    episodes: int
    seed: int
    exact: bool
    success: str | None

    @classmethod
    def of(cls, target: GradingTarget, episodes: int, seed: int) -> GradingSettings:
        """The settings of a grading run.

        :param target: the target
        :param episodes: the episodes per submission
        :param seed: the first episode's seed
        """
        criterion = target.success
        success = None
        if criterion is not None and criterion.threshold is not None:
            success = f"its return is at least {criterion.threshold:g}"
        elif criterion is not None:
            success = _SUCCESS_WORDS[criterion.kind]
        return cls(
            target.env_id, target.preset, target.gamma, episodes, seed, target.optimum is not None, success
        )


def _cell(text: str) -> str:
    """Text safe in a Markdown table cell: no line breaks, pipes escaped."""
    return " ".join(text.split()).replace("|", "\\|")


def _header(settings: GradingSettings) -> list[str]:
    preset = f", preset `{settings.preset}`" if settings.preset else ""
    last = settings.seed + settings.episodes - 1
    lines = [
        f"# Grades: {settings.env_id}{preset}",
        "",
        f"Each submission's greedy policy (ties to the lowest action) played the same {settings.episodes} "
        f"episodes, reset with the seeds {settings.seed} to {last}.",
    ]
    if settings.success:
        lines.append(f"An episode succeeds when {settings.success}.")
    if settings.exact:
        lines += [
            "",
            f"The env's exact optimum was computed by value iteration (gamma = {settings.gamma:g}). "
            "**value gap** is V* minus the greedy policy's exact value, averaged over the start "
            "states: 0 for an optimal policy, computed without sampling. **optimal actions** is the "
            "share of the states an episode can reach where the greedy action is optimal.",
        ]
    return lines


def _graded_table(records: list[GradeRecord], exact: bool) -> list[str]:
    columns = ["submission", "source", "mean return", "std", "success rate"]
    columns += ["optimal actions", "value gap"] if exact else []
    columns.append("picture")
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    for record in records:
        cells = [
            _cell(record.submission),
            record.source,
            shown_number(record.mean_return),
            shown_number(record.std_return),
            shown_number(record.success_rate),
        ]
        if exact:
            cells += [shown_number(record.optimal_action_rate), shown_number(record.value_gap)]
        cells.append(f"[picture]({record.picture})" if record.picture else "-")
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def render_report(records: list[GradeRecord], settings: GradingSettings) -> str:
    """The report's Markdown.

    :param records: the grades, in the submissions' order
    :param settings: how they were measured
    """
    graded = [record for record in records if record.graded]
    refused = [record for record in records if not record.graded]
    lines = _header(settings)
    lines += ["", f"## Graded ({len(graded)} of {len(records)})", ""]
    lines += _graded_table(graded, settings.exact) if graded else ["None."]
    if settings.exact and graded:
        lines += [
            "",
            "In each picture, left: the submission's greedy action in every state, over its value "
            "max_a Q(s, a), the states where it is not optimal outlined; right: every optimal "
            "action, over V*.",
        ]
    lines += ["", f"## Refused ({len(refused)})", ""]
    if refused:
        lines += ["| submission | reason |", "|---|---|"]
        lines += [f"| {_cell(record.submission)} | {_cell(record.reason)} |" for record in refused]
        lines += ["", "A refused file was not run: nothing in it was unpickled, imported or executed."]
    else:
        lines.append("None.")
    return "\n".join(lines) + "\n"


def write_report(path: pathlib.Path, records: list[GradeRecord], settings: GradingSettings) -> None:
    """Write ``report.md``.

    :param path: the file
    :param records: the grades
    :param settings: how they were measured
    """
    content = render_report(records, settings).encode("utf-8")
    write_atomically(path, lambda file: file.write(content))
