"""Grading a class: :func:`grade` reads, evaluates and draws each submission against one target."""

from __future__ import annotations

import pathlib
from collections.abc import Iterable
from typing import Any

from tabular_sb3.common.checks import check_int, check_positive_int
from tabular_sb3.grade.pictures import Painter, can_draw, picture_name
from tabular_sb3.grade.records import GradeRecord, write_grades_csv
from tabular_sb3.grade.report import GradingSettings, write_report
from tabular_sb3.grade.scoring import exact_scores, play_episodes
from tabular_sb3.grade.submissions import Refused, Submission, expand_submissions, read_submission
from tabular_sb3.grade.target import GradingTarget

__all__ = ["DEFAULT_EPISODES", "grade", "grade_one"]

#: The greedy episodes each submission plays by default.
DEFAULT_EPISODES = 100


def grade(
    submissions: Iterable[Any],
    env_id: str,
    *,
    preset: str | None = None,
    out: str | pathlib.Path | None = None,
    episodes: int = DEFAULT_EPISODES,
    seed: int = 0,
    pictures: bool = True,
) -> list[GradeRecord]:
    """Grade each submission on ``env_id``: a record per submission, graded or refused.

    A submission is a ``.npy`` Q-table (shape ``(n_states, n_actions)``, or the preset's grid bins
    plus the actions, as the course lab's MountainCar table under ``preset="lab"``), a model file
    saved by any algorithm of the package, or a folder of them (one level, sorted). Nothing in a
    file is unpickled or run; a file that is not a finite table of this env is a refused record
    with its reason, and the others are graded all the same. Every submission plays the same
    seeded greedy episodes, so two runs give the same grades; the exact optimum is computed once.

    :param submissions: files and folders
    :param env_id: the registered Gymnasium id the class trained on
    :param preset: the preset the tables were learned under (default: the id's ``default``)
    :param out: the folder for ``grades.csv``, ``report.md`` and ``pictures/`` (None: write nothing)
    :param episodes: greedy episodes per submission, at least 1
    :param seed: episode ``i`` starts from ``reset(seed=seed + i)``; at least 0
    :param pictures: draw each graded submission's policy (needs matplotlib) when writing
    :return: the records, in the submissions' order
    :raises ValueError: for a bad argument (named), an unknown env id or preset, no submission, or
        an ``out`` below a file
    :raises TypeError: for an argument of the wrong type

    >>> import tempfile, pathlib, numpy as np
    >>> folder = pathlib.Path(tempfile.mkdtemp())
    >>> np.save(folder / "zeros.npy", np.zeros((48, 4)))
    >>> (folder / "notes.txt").write_text("my table is in my other folder")
    30
    >>> records = grade([folder], "CliffWalking-v1", episodes=5)
    >>> [(record.status, record.reason[:7]) for record in records]
    [('refused', 'neither'), ('graded', '')]
    >>> round(records[1].value_gap, 2)  # "up" everywhere: the ties of a table of zeros
    87.75
    """
    episodes = check_positive_int("episodes", episodes)
    seed = check_int("seed", seed, low=0)
    if not isinstance(pictures, bool):
        raise TypeError(f"pictures must be True or False, got {pictures!r}")
    folder = _output_folder(out)
    found = expand_submissions(
        [submissions] if isinstance(submissions, (str, pathlib.PurePath)) else submissions
    )
    target = GradingTarget.create(env_id, preset)
    drawn = folder if pictures and folder is not None and can_draw(target) else None
    records = _grade_all(found, target, episodes, seed, drawn)
    if folder is not None:
        write_grades_csv(folder / "grades.csv", records)
        write_report(folder / "report.md", records, GradingSettings.of(target, episodes, seed))
    return records


def _grade_all(
    found: list[Submission], target: GradingTarget, episodes: int, seed: int, drawn: pathlib.Path | None
) -> list[GradeRecord]:
    painter = None if drawn is None else Painter(target)
    try:
        return [
            grade_one(submission, target, episodes, seed, picture_folder=drawn, index=index, painter=painter)
            for index, submission in enumerate(found, start=1)
        ]
    finally:
        target.close()


def _output_folder(out: str | pathlib.Path | None) -> pathlib.Path | None:
    """``out`` as a folder to write in, refused before anything is graded if it cannot be one."""
    if out is None:
        return None
    if not isinstance(out, (str, pathlib.PurePath)) or not str(out):
        raise TypeError(f"out must be a folder path (str or os.PathLike), got {out!r}")
    folder = pathlib.Path(out)
    blocking = next((p for p in (folder, *folder.parents) if p.exists() and not p.is_dir()), None)
    if blocking is not None:
        raise ValueError(f"out: {blocking} is a file, so {folder} cannot be a folder")
    return folder


def grade_one(
    submission: Submission,
    target: GradingTarget,
    episodes: int,
    seed: int,
    *,
    picture_folder: pathlib.Path | None = None,
    index: int = 1,
    painter: Painter | None = None,
) -> GradeRecord:
    """Grade one submission (its picture in ``picture_folder/pictures/`` when given).

    :param submission: the submission
    :param target: what it is graded against
    :param episodes: the greedy episodes to play
    :param seed: the first episode's seed
    :param picture_folder: the output folder, to draw the picture in (None: no picture)
    :param index: the submission's position, which names its picture
    :param painter: the target's painter, shared by a class (default: a new one)
    """
    try:
        table, source = read_submission(submission, target)
    except Refused as refused:
        return GradeRecord(submission.name, "refused", reason=refused.reason)
    model = target.load_table(table)
    record = GradeRecord(submission.name, "graded", source=source)
    for key, value in {**play_episodes(target, model, episodes, seed), **exact_scores(target, table)}.items():
        setattr(record, key, value)
    if picture_folder is not None:
        name = f"pictures/{picture_name(index, submission.name)}"
        (painter or Painter(target)).write(picture_folder / name, submission.path.name)
        record.picture = name
    return record
