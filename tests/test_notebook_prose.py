"""The notebook's prose against the presets: what a markdown cell says of a preset it names holds.

A cell names a preset as ``TabularQ("ENV")`` (the default preset) or ``TabularQ("ENV", preset="NAME")``.
Every claim the cell makes in the forms below (a grid's size, tile coding, Q(lambda), gamma, the step
size, epsilon, the initial table, the fall penalty) is checked against ``tabular_sb3.common.presets``. A cell
that names several presets is checked paragraph by paragraph, each against the presets it names.
"""

from __future__ import annotations

import math
import pathlib
import re
from collections.abc import Callable
from typing import Any

import nbformat
import pytest

from tabular_sb3.common.presets import Preset, get_preset

NOTEBOOK = pathlib.Path(__file__).resolve().parent.parent / "examples" / "labs.ipynb"
PRESET_NAME = re.compile(r'TabularQ\(\s*"(?P<env>[\w-]+)"\s*(?:,\s*preset="(?P<name>\w+)")?')
NUMBER = r"(-?\d+(?:\.\d+)?)"


def _bins(preset: Preset) -> list[int] | None:
    spec = preset.env_spec().discretizer
    return None if spec is None else [int(b) for b in spec["bins"]]


def _hyper(preset: Preset, name: str) -> Any:
    return preset.hyperparameters.get(name)


def _same(value: Any, expected: float) -> bool:
    return isinstance(value, (int, float)) and math.isclose(float(value), expected)


def _grid(preset: Preset, match: re.Match) -> bool:
    # A grid "6 x 12" names the dimensions that have more than one bin (CartPole's ignores the cart).
    bins = _bins(preset)
    claimed = [int(n) for n in re.findall(r"\d+", match.group(1))]
    return bins is not None and [b for b in bins if b > 1] == claimed


def _epsilon(preset: Preset, match: re.Match) -> bool:
    start, end = float(match.group(1)), float(match.group(2))
    return _same(_hyper(preset, "exploration_initial_eps"), start) and _same(
        _hyper(preset, "exploration_final_eps"), end
    )


def _no_random_actions(preset: Preset, match: re.Match) -> bool:
    return _same(_hyper(preset, "exploration_initial_eps"), 0.0) and _same(
        _hyper(preset, "exploration_final_eps"), 0.0
    )


def _uniform_init(preset: Preset, match: re.Match) -> bool:
    q_init = _hyper(preset, "q_init")
    return isinstance(q_init, tuple) and [float(v) for v in q_init] == [float(match[1]), float(match[2])]


def _zeros(preset: Preset, match: re.Match) -> bool:
    return _hyper(preset, "q_init") in (None, 0, 0.0)


# (what the claim says, its pattern, whether it holds for a preset)
CLAIMS: list[tuple[str, re.Pattern, Callable[[Preset, re.Match], bool]]] = [
    ("a grid of this size", re.compile(r"(\d+(?:\s*x\s*\d+)+)(?:-cell)? grid"), _grid),
    ("tile coding", re.compile(r"\btile[- ]cod", re.IGNORECASE), lambda p, m: p.tile_code is not None),
    (
        "this many tilings",
        re.compile(r"(\d+) tilings"),
        lambda p, m: p.tile_code is not None and p.tile_code.get("n_tilings") == int(m[1]),
    ),
    ("Q(lambda)", re.compile(r"Q\(lambda"), lambda p, m: float(_hyper(p, "trace_lambda") or 0.0) > 0.0),
    (
        "gamma",
        re.compile(rf"(?:gamma\s*=?\s*|discount (?:of )?){NUMBER}"),
        lambda p, m: _same(_hyper(p, "gamma"), float(m[1])),
    ),
    ("no discount", re.compile(r"no discount"), lambda p, m: _same(_hyper(p, "gamma"), 1.0)),
    (
        "the step size",
        re.compile(rf"(?:\blr|step size|learning rate)\s*=?\s*{NUMBER}"),
        lambda p, m: _same(_hyper(p, "learning_rate"), float(m[1])),
    ),
    ("epsilon's range", re.compile(rf"epsilon (?:from )?{NUMBER} (?:to|->|down to) {NUMBER}"), _epsilon),
    ("no random actions", re.compile(r"epsilon is 0 throughout|without random actions"), _no_random_actions),
    ("Q ~ U(low, high)", re.compile(rf"Q ~ U\({NUMBER}, {NUMBER}\)"), _uniform_init),
    ("a table of zeros", re.compile(r"table of zeros"), _zeros),
    (
        "the fall penalty",
        re.compile(r"(-\d+) (?:instead of|when the pole falls)"),
        lambda p, m: p.early_termination_penalty == float(m[1]),
    ),
    (
        "the cart ignored",
        re.compile(r"ignores the cart"),
        lambda p, m: (_bins(p) or [0])[:2] == [1, 1],
    ),
]


def named_presets(text: str) -> list[Preset]:
    """The presets a text names, in order, without repeats (``ValueError`` for an unknown one)."""
    presets: list[Preset] = []
    for match in PRESET_NAME.finditer(text):
        preset = get_preset(match["env"], match["name"] or "default")
        if preset is not None and preset not in presets:
            presets.append(preset)
    return presets


def check_claims(text: str) -> tuple[int, list[str]]:
    """Check a markdown cell's claims against the presets it names: (claims checked, the false ones)."""
    presets = named_presets(text)
    units = [text] if len(presets) <= 1 else re.split(r"\n\s*\n", text)
    checked, wrong = 0, []
    for unit in (" ".join(part.split()) for part in units):  # a claim may span a line break
        for preset in named_presets(unit) if len(presets) > 1 else presets:
            for what, pattern, holds in CLAIMS:
                for match in pattern.finditer(unit):
                    checked += 1
                    if not holds(preset, match):
                        wrong.append(f"{preset.env_id} {preset.name!r}: {what}, {match.group(0)!r}")
    return checked, wrong


def markdown_cells() -> list[tuple[int, str]]:
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    return [(index, cell.source) for index, cell in enumerate(notebook.cells) if cell.cell_type == "markdown"]


# The notebook's cell 8 at 182e144, which describes another preset than MountainCar's default.
STALE_CELL_8 = """\
The package's default preset for the same env, `TabularQ("MountainCar-v0")`, takes another route:
a coarser 10 x 10 grid, a table of zeros and no discount (gamma = 1). Every step costs -1, so a
state the car has not tried yet looks better than any it has: the agent explores by optimism,
without random actions (epsilon is 0 throughout)."""


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (STALE_CELL_8, ["a grid of this size, '10 x 10 grid'"]),
        ('`TabularQ("MountainCar-v0", preset="grid")`: a 10 x 10 grid, gamma = 1', []),
        ('`TabularQ("MountainCar-v0", preset="lab")`: lr 0.1 and Q ~ U(0, 1)', ["the step size", "Q ~ U"]),
        ('`TabularQ("CartPole-v0")` uses tile coding and ignores the cart', ["tile coding"]),
        ('`TabularQ("CartPole-v0", preset="lab")`: -375 instead of +1, gamma 0.99', ["gamma"]),
    ],
    ids=["stale-cell-8", "grid-preset", "wrong-lab-values", "wrong-representation", "wrong-gamma"],
)
def test_the_checker_finds_false_claims(text, expected):
    checked, wrong = check_claims(text)
    assert checked >= 2
    assert len(wrong) == len(expected), wrong
    for message, start in zip(wrong, expected, strict=True):
        assert start in message


def test_an_unknown_preset_is_an_error():
    with pytest.raises(ValueError, match="has no preset 'coarse'"):
        check_claims('`TabularQ("MountainCar-v0", preset="coarse")`')


def test_the_notebooks_prose_matches_the_presets():
    cells = markdown_cells()
    naming = [(index, text) for index, text in cells if named_presets(text)]
    false, unchecked = {}, []
    for index, text in naming:
        checked, wrong = check_claims(text)
        if wrong:
            false[index] = wrong
        if not checked:
            unchecked.append(index)
    assert not false, f"cells that say what their preset does not: {false}"
    assert not unchecked, f"cells that name a preset but make no claim this test can check: {unchecked}"
    # The MountainCar lab, default and grid presets, CartPole-v0's default and lab.
    assert len({(p.env_id, p.name) for _, text in naming for p in named_presets(text)}) >= 5
