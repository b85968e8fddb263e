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
import subprocess
import sys

import pytest

import tabular_sb3

ROOT = pathlib.Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
PAGES = (
    "index",
    "guide/install",
    "guide/quickstart",
    "guide/vector",
    "guide/tensorboard",
    "guide/save_format",
    "modules/tabular_q",
    "modules/api",
    "changelog",
)
_PYTHON_BLOCK = re.compile(r"^```python\n(.*?)^```\s*$", re.DOTALL | re.MULTILINE)


def python_blocks(page: str) -> list[str]:
    """The ```python blocks of a docs page, in order."""
    return _PYTHON_BLOCK.findall((DOCS / f"{page}.md").read_text(encoding="utf-8"))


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
    for member in ("learn", "predict", "q_values", "q_table", "save", "load", "set_parameters"):
        assert f'id="tabular_sb3.TabularQ.{member}"' in page, member
    assert 'id="tabular_sb3.TabularPolicy.obs_to_index"' in page
    # Members inherited from SB3's BaseAlgorithm are not documented here.
    for inherited in ("get_env", "get_vec_normalize_env", "set_logger"):
        assert f'id="tabular_sb3.TabularQ.{inherited}"' not in page, inherited


def test_api_page_documents_the_modules(html):
    page = (html / "modules" / "api.html").read_text(encoding="utf-8")
    for name in (
        "tabular_sb3.__version__",
        "tabular_sb3.schedules.ExponentialSchedule",
        "tabular_sb3.serialization.InvalidModelFile",
        "tabular_sb3.serialization.read_archive",
    ):
        assert f'id="{name}"' in page, name
    assert 'id="tabular_sb3.serialization._read_member"' not in page  # private names stay out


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
    assert (tmp_path / "taxi_q.zip").is_file()
    assert namespace["model"].q_table.shape == (500, 6)


def test_vector_page_runs_as_written(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace = run_blocks("guide/vector")
    # What the page says about the results.
    assert namespace["mean_reward"] >= 475.0
    assert namespace["car_reward"] > -200.0


@pytest.mark.parametrize("page", ["index", "modules/tabular_q"])
def test_other_pages_code_runs(page, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    run_blocks(page)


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
        "tabular_sb3.tabular_q.policies.TabularPolicy",
        "tabular_sb3.schedules.ExponentialSchedule",
    } <= names


@pytest.mark.parametrize("test", DOCTESTS, ids=[test.name for test in DOCTESTS])
def test_docstring_example(test, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    report: list[str] = []
    runner.run(test, out=report.append)
    assert runner.failures == 0, "".join(report)
