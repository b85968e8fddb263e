"""The documentation: it builds without warnings, its code runs, and the docstring examples hold.

Needs the docs extra (sphinx, myst-parser, sphinx-rtd-theme): these tests fail, not skip, without it.
"""

from __future__ import annotations

import doctest
import importlib
import importlib.util
import pathlib
import pkgutil
import re
import shlex
import subprocess
import sys

import numpy as np
import pytest

import tabular_sb3

ROOT = pathlib.Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
PAGES = (
    "index",
    "guide/install",
    "guide/quickstart",
    "guide/presets",
    "guide/discretization",
    "guide/callbacks",
    "guide/vector",
    "guide/tensorboard",
    "guide/labs",
    "guide/grading",
    "guide/compare",
    "guide/by_hand",
    "guide/performance",
    "guide/zoo",
    "guide/save_format",
    "modules/tabular_q",
    "modules/api",
    "changelog",
)
_PYTHON_BLOCK = re.compile(r"^```python\n(.*?)^```\s*$", re.DOTALL | re.MULTILINE)
_TEXT_BLOCK = re.compile(r"^```text\n(.*?)^```\s*$", re.DOTALL | re.MULTILINE)


def python_blocks(page: str) -> list[str]:
    """The ```python blocks of a docs page, in order."""
    return _PYTHON_BLOCK.findall((DOCS / f"{page}.md").read_text(encoding="utf-8"))


def text_blocks(page: str) -> list[str]:
    """The ```text blocks of a docs page (pasted output), in order, with whitespace collapsed."""
    blocks = _TEXT_BLOCK.findall((DOCS / f"{page}.md").read_text(encoding="utf-8"))
    return [" ".join(block.split()) for block in blocks]


def run_blocks(page: str) -> dict:
    """Run a page's python blocks in order in one fresh namespace, as a reader would, and return it."""
    blocks = python_blocks(page)
    assert blocks, f"docs/{page}.md has no python code block"
    namespace: dict = {"__name__": f"docs.{page.replace('/', '.')}"}
    for number, block in enumerate(blocks, start=1):
        exec(compile(block, f"docs/{page}.md (python block {number})", "exec"), namespace)
    return namespace


# ------------------------------------------------------------------------------------ the build


def test_the_docs_extra_is_installed():
    # CI installs the docs extra; without it, fail here with the reason rather than skip.
    for module in ("sphinx", "myst_parser", "sphinx_rtd_theme"):
        assert importlib.util.find_spec(module) is not None, (
            f"{module} is missing: install the docs extra, pip install -e '.[docs]'"
        )


@pytest.fixture(scope="module")
def html(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    """Build the docs as CI does: every warning is an error."""
    out = tmp_path_factory.mktemp("docs") / "html"
    result = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", str(DOCS), str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, f"sphinx-build -W failed:\n{result.stdout}\n{result.stderr}"
    return out


def test_every_page_is_built(html):
    for page in PAGES:
        assert (html / f"{page}.html").is_file(), page
    assert (html / "_images" / "tensorboard_taxi.png").is_file()


def test_tabular_q_page_documents_our_members_only(html):
    page = (html / "modules" / "tabular_q.html").read_text(encoding="utf-8")
    members = ("learn", "predict", "q_values", "q_table", "make_env", "success_criterion", "save", "load")
    for member in (*members, "set_parameters"):
        assert f'id="tabular_sb3.TabularQ.{member}"' in page, member
    assert 'id="tabular_sb3.TabularPolicy.obs_to_index"' in page
    # Members inherited from SB3's BaseAlgorithm are not documented here.
    for inherited in ("get_env", "get_vec_normalize_env", "set_logger"):
        assert f'id="tabular_sb3.TabularQ.{inherited}"' not in page, inherited


def test_api_page_documents_the_modules(html):
    page = (html / "modules" / "api.html").read_text(encoding="utf-8")
    for name in (
        "tabular_sb3.__version__",
        "tabular_sb3.common.schedules.ExponentialSchedule",
        "tabular_sb3.common.archive.InvalidModelFile",
        "tabular_sb3.common.archive.read_archive",
        "tabular_sb3.common.wrappers.DiscretizeObservation",
        "tabular_sb3.common.discretizer.Discretizer",
        "tabular_sb3.common.wrappers.EarlyTerminationPenalty",
        "tabular_sb3.common.tile_coding.TileCoding",
        "tabular_sb3.common.tile_coding.TileSpace",
        "tabular_sb3.common.presets.PRESETS",
        "tabular_sb3.common.env_spec.EnvSpec",
        "tabular_sb3.common.callbacks.EpsilonScheduleCallback",
        "tabular_sb3.common.eval_callback.PeriodicEvalCallback",
        "tabular_sb3.envs.mountain_car.MountainCarVectorEnv",
        "tabular_sb3.envs.registration.register_envs",
        "tabular_sb3.common.vector_wrappers.DiscretizeVectorObservation",
        "tabular_sb3.bench.run_bench",
        "tabular_sb3.bench.BENCH_ENVS",
        "tabular_sb3.zoo.ZooTabularQ",
        "tabular_sb3.zoo.learning_rate_from_yml",
        "tabular_sb3.tune.TuneConfig",
        "tabular_sb3.tune.run_tune",
    ):
        assert f'id="{name}"' in page, name
    assert 'id="tabular_sb3.common.archive._read_member"' not in page  # private names stay out
    assert 'id="tabular_sb3.bench.step_breakdown"' not in page  # not in the module's __all__


def test_the_evaluation_protocol_is_written_once_and_linked(html):
    assert 'id="evaluation-protocol"' in (html / "guide" / "callbacks.html").read_text(encoding="utf-8")
    compare = (html / "guide" / "compare.html").read_text(encoding="utf-8")
    assert 'href="callbacks.html#evaluation-protocol"' in compare


def test_labs_page_links_the_examples_and_shows_the_measured_figures(html):
    page = (html / "guide" / "labs.html").read_text(encoding="utf-8")
    for name in ("mountain_car_lab.py", "cartpole_lab.py", "labs.ipynb", "lab_common.py"):
        assert list((html / "_downloads").glob(f"*/{name}")), name
        assert name in page
    for image in ("mountain_car_rewards.png", "mountain_car_policy.png", "cartpole_tests.png"):
        assert (html / "_images" / image).is_file(), image
    text = re.sub(r"<[^>]+>", "", page)
    assert "class TerminatedAsTruncated(gym.Wrapper):" in text  # the example's code, included
    api = (html / "modules" / "api.html").read_text(encoding="utf-8")
    assert 'id="tabular_sb3.plotting.TabularFigureCallback"' in api


def built_pages(html: pathlib.Path) -> list[pathlib.Path]:
    pages = sorted(path for path in html.rglob("*.html") if "_static" not in path.parts)
    assert len(pages) >= len(PAGES)
    return pages


_SCRIPT_OR_STYLE = re.compile(r'<script[^>]*\bsrc="([^"]*)"|<link[^>]*\bhref="([^"]*)"', re.IGNORECASE)


def test_the_built_pages_load_nothing_from_the_network(html):
    # A lab machine without internet must render the docs: every script and style sheet, MathJax's
    # included, comes with the build.
    external = {}
    for page in built_pages(html):
        text = page.read_text(encoding="utf-8")
        for script, link in _SCRIPT_OR_STYLE.findall(text):
            for url in filter(None, (script, link)):
                if re.match(r"^(?:[a-z][a-z0-9+.-]*:)?//", url, re.IGNORECASE):
                    external.setdefault(page.relative_to(html).as_posix(), []).append(url)
    assert external == {}, f"pages that load scripts or styles from the network: {external}"


def test_the_math_renders_with_the_bundled_mathjax(html):
    page = (html / "modules" / "tabular_q.html").read_text(encoding="utf-8")
    assert r"\alpha" in page  # the page has math for MathJax to render
    (script,) = re.findall(r'<script[^>]*\bsrc="([^"]*mathjax[^"]*)"', page)
    bundled = (html / "modules" / script).resolve()
    assert bundled.is_file(), script
    assert bundled.stat().st_size > 100_000  # MathJax itself, not a stub
    # Its fonts and extensions, which it loads relative to itself.
    assert list(bundled.parent.glob("output/chtml/fonts/woff-v2/*.woff"))


# Emoji need an emoji font, which a lab machine may lack: a missing glyph is a box.
_EMOJI = re.compile("[\U0001f000-\U0001faff\u2705\u274c\u274e\ufe0f]")


def test_the_pages_use_no_emoji(html):
    found = {}
    for page in built_pages(html):
        characters = sorted(set(_EMOJI.findall(page.read_text(encoding="utf-8"))))
        if characters:
            found[page.relative_to(html).as_posix()] = characters
    assert found == {}
    can_i_use = (html / "modules" / "tabular_q.html").read_text(encoding="utf-8")
    assert "✓" in can_i_use
    assert "✗" in can_i_use


_LITERAL = re.compile(r'<code class="([^"]*)">((?:<span class="pre">[^<]*</span>\s*)+)</code>')


def literals(page: str) -> list[tuple[str, bool]]:
    """The inline literals of a built page: each one's text and whether it has the class nowrap."""
    return [
        (" ".join(re.findall(r'<span class="pre">([^<]*)</span>', spans)), "nowrap" in css.split())
        for css, spans in _LITERAL.findall(page)
    ]


def test_every_page_loads_the_table_style_sheet(html):
    css = (html / "_static" / "tables.css").read_text(encoding="utf-8")
    assert re.search(r"table td,\s*\.wy-table-responsive table th \{\s*white-space: normal;", css)
    assert re.search(r"code\.literal\.nowrap \{\s*white-space: nowrap;", css)
    # Short literals carry the class, so that an option never breaks after its dashes; long ones wrap.
    # In a table, whose columns are narrower, only literals up to 20 characters stay whole.
    compare = (html / "guide" / "compare.html").read_text(encoding="utf-8")
    tables = re.findall(r"<table.*?</table>", compare, flags=re.DOTALL)
    outside = literals(re.sub(r"<table.*?</table>", "", compare, flags=re.DOTALL))
    inside = [literal for table in tables for literal in literals(table)]
    assert ("--n-eval-episodes", True) in outside
    assert any(len(text) > 40 for text, _ in outside)
    assert any(len(text) > 20 for text, _ in inside)
    assert [text for text, whole in outside if whole != (len(text) <= 40)] == []
    assert [text for text, whole in inside if whole != (len(text) <= 20)] == []
    for page in built_pages(html):
        if page.name in ("search.html", "genindex.html") or "_modules" in page.parts:
            continue
        assert "_static/tables.css" in page.read_text(encoding="utf-8"), page


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, DOCS / "_scripts" / f"{name}.py")
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_width_check_opens_every_page_of_the_text_and_reports_what_it_finds(html):
    # The browser part runs before a release (CONTRIBUTING.md), not here: the suite needs no browser.
    check_widths = _script("check_widths")
    pages = {page.relative_to(html).as_posix() for page in check_widths.pages(html)}
    assert {f"{page}.html" for page in PAGES} <= pages
    assert not {"search.html", "genindex.html"} & pages
    assert not [page for page in pages if page.startswith(("_modules/", "_static/"))]
    wide = {"element": "div.wy-table-responsive", "section": "every-preset", "text": "env id", "past": False}
    text = check_widths.report({"guide/presets.html": [{**wide, "width": 1271, "column": 696}]}, len(pages))
    assert "guide/presets.html#every-preset: div.wy-table-responsive 1271 px in a 696 px column" in text
    assert text.endswith(f"{len(pages)} pages checked at 1280x800: 1 elements wider than their column")
    assert "check_widths.py" in (ROOT / "CONTRIBUTING.md").read_text(encoding="utf-8")


def test_changelog_page_includes_the_changelog(html):
    page = (html / "changelog.html").read_text(encoding="utf-8")
    assert "Unreleased" in page
    assert "ExponentialSchedule" in page


def test_version_comes_from_the_package(html):
    assert f"tabular_sb3 {tabular_sb3.__version__}" in (html / "index.html").read_text(encoding="utf-8")


# ------------------------------------------------------------------------------ the pages' code


def test_quickstart_runs_as_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace = run_blocks("guide/quickstart")
    # What the page says about the results.
    assert namespace["mean_reward"] >= 7.0
    assert namespace["episode_return"] > 0.0  # the greedy episode delivers the passenger
    assert namespace["lake_reward"] == 1.0
    assert namespace["cartpole"].n_envs == 4
    assert f"# {namespace['cartpole_reward']:.1f} of 500" in python_blocks("guide/quickstart")[-1]
    assert (tmp_path / "taxi_q.zip").is_file()
    assert namespace["model"].q_table.shape == (500, 6)


def test_the_readme_code_runs_as_written_and_its_taxi_figures_hold(tmp_path, monkeypatch):
    import gymnasium as gym

    from tabular_sb3.common.optimum import value_iteration

    monkeypatch.chdir(tmp_path)
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    namespace: dict = {"__name__": "README"}
    blocks = _PYTHON_BLOCK.findall(readme)
    assert len(blocks) == 3  # DQN against TabularQ, the quickstart, CartPole's vector env
    for number, block in enumerate(blocks, start=1):
        exec(compile(block, f"README.md (python block {number})", "exec"), namespace)
    assert f"{namespace['mean_reward']:.2f} +/- {namespace['std_reward']:.2f}" in readme
    assert namespace["episode_return"] > 0.0  # the loop runs to the end of a delivered episode
    optimum = value_iteration(gym.make("Taxi-v4"), gamma=1.0)
    best = float(np.dot(optimum.initial, optimum.v))
    assert f"averages {best:.2f} over" in " ".join(readme.split())
    assert best - 0.5 < namespace["mean_reward"] <= best  # "near the optimum"
    cartpole = namespace["cartpole"]
    assert cartpole.n_envs == 4
    assert cartpole.num_timesteps >= 100_000


def test_the_episode_by_episode_and_grading_page_runs_as_written(tmp_path, monkeypatch):
    import gymnasium as gym

    from tabular_sb3.common.optimum import value_iteration

    monkeypatch.chdir(tmp_path)
    namespace = run_blocks("guide/by_hand")
    lengths, model = namespace["lengths"], namespace["model"]
    # One episode a call: every call's steps are one whole episode, at least the shortest path.
    assert len(lengths) == 200
    assert sum(lengths) == model.num_timesteps
    shortest = -value_iteration(gym.make("CliffWalking-v1"), gamma=1.0).v[36]  # from the start
    assert min(lengths) >= shortest == 13  # the page prints "the optimum is -13"
    # The graded table is the student's, and the page's claims about it hold.
    assert np.array_equal(namespace["grader"].q_table, model.q_table)
    assert namespace["mean_return"] == -shortest
    assert namespace["value_gap"] == pytest.approx(0.0, abs=1e-9)
    assert 0.5 < namespace["optimal_share"] <= 1.0


def test_discretization_page_runs_as_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace = run_blocks("guide/discretization")
    # The pasted error message is the one the code raises.
    assert " ".join(namespace["cartpole_error"].split()) == text_blocks("guide/discretization")[0]
    assert namespace["lab_env"].discretizer.bins == (19, 15)
    assert np.array_equal(
        namespace["lab_env"].discretizer.indices_batch(namespace["states"]), namespace["lab_indices"]
    )
    assert namespace["grid"].clip_counts.tolist() == [2]
    assert namespace["model"].q_table.shape == (8, 81, 3)
    assert namespace["model"].q_values(namespace["start"]).tolist() == [-0.5, 0.0, 0.0]


def test_presets_page_runs_as_written(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    run_blocks("guide/presets")
    printed = capsys.readouterr().out
    assert text_blocks("guide/presets")[0] in " ".join(printed.split())


def test_presets_page_shows_the_current_presets():
    module = _script("presets_table")
    page = (DOCS / "guide" / "presets.md").read_text(encoding="utf-8")
    start, end = page.index(module.START), page.index(module.END) + len(module.END)
    assert page[start:end] == module.presets_table(), (
        "docs/guide/presets.md is behind PRESETS: run PYTHONPATH=. python docs/_scripts/presets_table.py "
        "and paste its output between the presets-table markers"
    )


def test_callbacks_page_runs_as_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace = run_blocks("guide/callbacks")
    # What the page says about the results.
    assert namespace["taxi"].exploration_rate == pytest.approx(0.1)
    assert namespace["model"].exploration_rate == pytest.approx(0.792)
    assert round(namespace["dqn"].exploration_rate, 2) == 0.43
    evaluation = namespace["evaluation"]
    assert [(record["timestep"], record["mean_reward"]) for record in evaluation.history] == [
        (500, 0.0),
        (1000, 0.0),
        (1500, 1.0),
    ]
    assert evaluation.solved_at["timestep"] == namespace["lake_model"].num_timesteps == 1500
    assert namespace["dqn_evaluation"].history[-1]["success_rate"] == 0.0
    assert (tmp_path / "eval_logs" / "evaluations.csv").is_file()


def test_vector_page_runs_as_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace = run_blocks("guide/vector")
    # What the page says about the results.
    assert namespace["mean_reward"] >= 475.0
    assert namespace["car_reward"] > -200.0


@pytest.mark.parametrize("page", ["index", "modules/tabular_q", "guide/labs"])
def test_other_pages_code_runs(page, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run_blocks(page)


def test_grading_page_runs_as_written_and_shows_its_output(tmp_path, monkeypatch, capsys):
    from tabular_sb3.cli import main

    monkeypatch.chdir(tmp_path)
    run_blocks("guide/grading")
    printed = [" ".join(line.split()) for line in capsys.readouterr().out.strip().split("\n")]
    taxi, csv_file, lab, by_hand = text_blocks("guide/grading")
    assert " ".join(printed[:5]) == taxi
    assert " ".join(printed[5:7]) == lab
    assert printed[7] == by_hand
    assert " ".join((tmp_path / "grades" / "Taxi-v4" / "grades.csv").read_text().split()) == csv_file
    commands = re.findall(r"^tabular-sb3 (grade .*)$", (DOCS / "guide" / "grading.md").read_text(), re.M)
    assert len(commands) == 2
    for command in commands:
        assert main(shlex.split(command)) == 0
    assert (tmp_path / "grades" / "lab" / "report.md").is_file()


def test_zoo_page_tunes_as_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace = run_blocks("guide/zoo")
    assert len(namespace["result"].study.trials) == 3
    assert (tmp_path / "lake.db").is_file()
    assert (tmp_path / "runs" / "tune" / "lake" / "tabular_q-FrozenLake-v1.best.json").is_file()


def test_tensorboard_page_names_the_runs_it_creates(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run_blocks("guide/tensorboard")
    assert sorted(path.name for path in (tmp_path / "runs").iterdir()) == ["DQN_1", "TabularQ_1"]


# --------------------------------------------------------------------- the docstring examples


def _package_doctests() -> list[doctest.DocTest]:
    finder = doctest.DocTestFinder(exclude_empty=True)
    tests = []
    for module_info in pkgutil.walk_packages(tabular_sb3.__path__, prefix="tabular_sb3."):
        module = importlib.import_module(module_info.name)
        tests.extend(test for test in finder.find(module) if test.examples)
    return sorted(tests, key=lambda test: test.name)


DOCTESTS = _package_doctests()


def test_the_package_has_docstring_examples():
    names = {test.name for test in DOCTESTS}
    assert {
        "tabular_sb3.tabular_q.tabular_q.TabularQ",
        "tabular_sb3.common.tabular.policies.TabularPolicy",
        "tabular_sb3.common.schedules.ExponentialSchedule",
        "tabular_sb3.common.discretizer.Discretizer",
        "tabular_sb3.common.wrappers.DiscretizeObservation",
    } <= names


@pytest.mark.parametrize("test", DOCTESTS, ids=[test.name for test in DOCTESTS])
def test_docstring_example(test, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    report: list[str] = []
    runner.run(test, out=report.append)
    assert runner.failures == 0, "".join(report)


def _section(page: str, heading: str) -> str:
    text = (DOCS / f"{page}.md").read_text(encoding="utf-8")
    start = text.index(f"{heading}\n")
    level = heading.split(" ")[0]
    rest = text[start + len(heading) + 1 :]
    following = re.search(rf"^#{{1,{len(level)}}} ", rest, re.MULTILINE)
    return rest[: following.start()] if following else rest


def test_the_algorithm_page_says_how_to_replicate_its_results(tmp_path):
    from tabular_sb3.cli import build_parser, compare_config

    results = _section("modules/tabular_q", "## Results")
    goals = re.findall(
        r"\b(?:stretch|target)\b[^.]*", results.replace("preset_targets.py", ""), re.IGNORECASE
    )
    assert goals == []  # results, not goals
    assert "../_static/compare/mountain_car_timesteps.png" in results
    assert (DOCS / "_static" / "compare" / "cartpole_timesteps.png").is_file()
    steps_row = next(line for line in results.splitlines() if line.startswith("| Env steps per run |"))
    table_steps = [int(cell.strip().replace(",", "")) for cell in steps_row.strip("|").split("|")[1:]]

    replicate = _section("modules/tabular_q", "### How to replicate the results?")
    commands = [
        line
        for block in re.findall(r"```bash\n(.*?)```", replicate, re.DOTALL)
        for line in block.splitlines()
    ]
    compares = [shlex.split(line) for line in commands if line.startswith("tabular-sb3 compare ")]
    budgets = []
    for words in compares:
        config = compare_config(build_parser().parse_args([*words[1:], "--out", str(tmp_path)]))
        assert config.seeds == 5
        budgets += [config.timesteps["tabular_q"], config.timesteps["dqn"]]
    # The commands give the budgets the table reports, MountainCar's then CartPole's.
    assert budgets == table_steps
    scripts = [shlex.split(line) for line in commands if line.startswith("python benchmarks/")]
    assert len(scripts) == 2
    for words in scripts:
        source = (ROOT / words[1]).read_text(encoding="utf-8")
        for option in (word for word in words[2:] if word.startswith("--")):
            assert f'"{option}"' in source, option


def test_compare_page_command_runs_with_quick(tmp_path):
    """The compare page's command, as a reader types it, with ``--quick`` (its full run takes minutes)."""
    page = (DOCS / "guide" / "compare.md").read_text(encoding="utf-8")
    command = next(line for line in page.splitlines() if line.startswith("tabular-sb3 compare "))
    arguments = [*command.split()[1:], "--quick", "--out", str(tmp_path), "--jobs", "2"]
    result = subprocess.run(
        [sys.executable, "-m", "tabular_sb3", *arguments], capture_output=True, text=True, check=False
    )
    assert result.returncode == 0, result.stderr[-2000:]
    summary = (tmp_path / "summary.md").read_text(encoding="utf-8")
    assert "TabularQ" in summary
    assert "DQN" in summary
