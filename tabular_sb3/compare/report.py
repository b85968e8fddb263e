"""The comparison's report, rebuilt from the finished runs of the current configuration:
``results.csv``, ``summary.json``, ``summary.md`` and the learning-curve PNGs.

The summary's numbers are built in :mod:`~tabular_sb3.compare.summary`, its words in
:mod:`~tabular_sb3.compare.texts` and its Markdown in :mod:`~tabular_sb3.compare.markdown`; their
public names stay importable here.
"""

from __future__ import annotations

import csv
import io
import json
import pathlib
from collections.abc import Sequence
from typing import Any

from tabular_sb3.common.eval_callback import RECORD_SCALARS
from tabular_sb3.common.files import real_folder, write_atomically
from tabular_sb3.compare.config import CompareConfig, RunSpec
from tabular_sb3.compare.figures import plot_learning_curves
from tabular_sb3.compare.markdown import render_markdown
from tabular_sb3.compare.results import RunOutcome
from tabular_sb3.compare.settings import algorithm_label
from tabular_sb3.compare.summary import Results, build_summary, finite

__all__ = [
    "CSV_FIELDS",
    "write_report",
    "write_results_csv",
]

CSV_FIELDS = ("algo", "seed", *RECORD_SCALARS)


def write_results_csv(path: pathlib.Path, specs: Sequence[RunSpec], results: Results) -> int:
    """One row per evaluation point of every finished run.

    :param path: the CSV file
    :param specs: the comparison's run specs, in the report's order
    :param results: the finished runs' results, by run id
    :return: the number of rows
    """
    count, text = 0, io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=CSV_FIELDS, extrasaction="ignore")
    writer.writeheader()
    for spec in specs:
        result = results.get(spec.run_id)
        for record in result["history"] if result else ():
            writer.writerow({"algo": spec.algo, "seed": spec.seed, **record})
            count += 1
    _write_text(path, text.getvalue())
    return count


def _write_text(path: pathlib.Path, text: str) -> None:
    write_atomically(path, lambda file: file.write(text.encode("utf-8")))


def write_report(
    config: CompareConfig,
    specs: Sequence[RunSpec],
    results: Results,
    failures: Sequence[RunOutcome],
    command: str,
) -> dict[str, Any]:
    """Write ``results.csv``, ``summary.json``, ``summary.md`` and the figures into ``config.out``.

    :param config: the comparison
    :param specs: its run specs
    :param results: the finished runs' results, by run id
    :param failures: the runs that failed in this invocation
    :param command: the command line, for the record

    :return: the summary (as in ``summary.json``, with ``inf`` not yet turned into null)
    """
    out = real_folder(config.out)
    summary = build_summary(config, specs, results, failures, command)
    write_results_csv(out / "results.csv", specs, results)
    _write_text(out / "summary.json", json.dumps(finite(summary), indent=2, allow_nan=False) + "\n")
    _write_text(out / "summary.md", render_markdown(summary))
    histories = {
        algorithm_label(algo): [
            results[spec.run_id]["history"] for spec in specs if spec.algo == algo and spec.run_id in results
        ]
        for algo in config.algos
    }
    plot_learning_curves(histories, out, config.env_id, config.threshold, quick=config.quick)
    return summary
