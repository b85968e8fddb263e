"""The file names its algorithm, and a class's ``extra_tables`` are saved and checked like q_table.

``TwoTables`` is a throwaway subclass standing for an algorithm with a second table (Double
Q-learning keeps two): its ``q_table_b`` must round-trip, and damage to it be refused.
"""

from __future__ import annotations

import hashlib
import io
import json
import pathlib
import zipfile
from typing import Any, ClassVar

import numpy as np
import pytest
from conftest import frozen_lake, rezip

from tabular_sb3 import TabularQ
from tabular_sb3.common.archive import InvalidModelFile
from tabular_sb3.common.tabular.model_file import Field


class TwoTables(TabularQ):
    algorithm_name: ClassVar[str] = "two_tables"
    extra_tables: ClassVar[tuple[str, ...]] = ("q_table_b",)

    def _setup_model(self) -> None:
        super()._setup_model()
        self.q_table_b = np.zeros_like(self.policy.q_table)


def two_tables(dtype: str = "float64") -> TwoTables:
    model = TwoTables(frozen_lake(), seed=0, policy_kwargs={"dtype": dtype}).learn(200)
    model.q_table_b[...] = np.random.default_rng(1).random(model.q_table.shape)
    return model


def members(raw: bytes) -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(raw)) as archive:
        return {name: archive.read(name) for name in archive.namelist()}


def saved(model: TabularQ) -> bytes:
    buffer = io.BytesIO()
    model.save(buffer)
    return buffer.getvalue()


def npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


# ------------------------------------------------------------------------ the algorithm's name
@pytest.mark.parametrize("cls", [TabularQ, TwoTables])
def test_the_file_names_its_algorithm(cls):
    model = cls(frozen_lake(), seed=0)
    assert json.loads(members(saved(model))["data"])["algorithm"] == cls.algorithm_name


@pytest.mark.parametrize(
    ("saver", "loader"),
    [(TwoTables, TabularQ), (TabularQ, TwoTables)],
    ids=["two_tables->tabular_q", "reverse"],
)
def test_another_algorithms_file_is_refused_naming_both(saver, loader):
    raw = saved(saver(frozen_lake(), seed=0))
    message = (
        rf"this file holds a '{saver.algorithm_name}' model; {loader.__name__}.load cannot load it "
        rf"\(it loads '{loader.algorithm_name}' models\); "
        rf"use the class registered as '{saver.algorithm_name}'"
    )
    with pytest.raises(ValueError, match=message) as error:
        loader.load(io.BytesIO(raw))
    assert not isinstance(error.value, InvalidModelFile)
    model = loader(frozen_lake(), seed=0)
    before = model.q_table.copy()
    with pytest.raises(ValueError, match=message):
        model.set_parameters(io.BytesIO(raw))
    np.testing.assert_array_equal(model.q_table, before)


def test_another_algorithm_is_named_before_any_array_is_read():
    stored = members(saved(TwoTables(frozen_lake(), seed=0)))
    stored["q_table.npy"] = b"not an array"
    with pytest.raises(ValueError, match="this file holds a 'two_tables' model"):
        TabularQ.load(rezip(stored))


@pytest.mark.parametrize("value", [None, 3, ["tabular_q"]])
def test_an_algorithm_field_that_is_not_a_string_is_damage(value):
    stored = members(saved(TabularQ(frozen_lake(), seed=0)))
    data = json.loads(stored["data"])
    data["algorithm"] = value
    stored["data"] = json.dumps(data).encode()
    with pytest.raises(InvalidModelFile, match="algorithm must be a string"):
        TabularQ.load(rezip(stored))


def test_a_format_1_file_holds_a_tabular_q_model():
    path = pathlib.Path(__file__).parent / "fixtures" / "format_1" / "three_envs.zip"
    assert "algorithm" not in json.loads(members(path.read_bytes())["data"])
    with pytest.raises(ValueError, match=r"this file holds a 'tabular_q' model; TwoTables\.load cannot"):
        TwoTables.load(path)


# -------------------------------------------------------------------------- extra tables
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_an_extra_table_round_trips(dtype):
    model = two_tables(dtype)
    stored = members(saved(model))
    assert "q_table_b.npy" in stored
    assert "q_table_b.npy" in json.loads(stored["data"])["checksums"]
    loaded = TwoTables.load(rezip(stored))
    assert loaded.q_table_b.dtype == np.dtype(dtype)
    np.testing.assert_array_equal(loaded.q_table_b, model.q_table_b)
    np.testing.assert_array_equal(loaded.q_table, model.q_table)


def _replace_b(array: Any) -> Any:
    return lambda stored: stored.__setitem__("q_table_b.npy", npy(array))


EXTRA_DEFECTS = {
    "fewer rows": (_replace_b(np.zeros((15, 4))), r"q_table_b has shape \(15, 4\)"),
    "another dtype": (_replace_b(np.zeros((16, 4), np.float32)), "'q_table_b.npy' has dtype float32"),
    "NaN": (_replace_b(np.full((16, 4), np.nan)), "q_table_b holds NaN or inf"),
    "over the cap": (_replace_b(np.zeros(10_000)), "'q_table_b.npy' declares .* bytes, over the cap"),
    "missing": (lambda stored: stored.pop("q_table_b.npy"), "the member 'q_table_b.npy' is missing"),
}


@pytest.mark.parametrize("defect", list(EXTRA_DEFECTS))
def test_a_damaged_extra_table_is_refused(defect):
    edit, message = EXTRA_DEFECTS[defect]
    stored = members(saved(two_tables()))
    edit(stored)
    data = json.loads(stored["data"])
    if defect != "missing":  # the checksum matches, so the defect itself is refused
        data["checksums"]["q_table_b.npy"] = hashlib.sha256(stored["q_table_b.npy"]).hexdigest()
    stored["data"] = json.dumps(data).encode()
    with pytest.raises(InvalidModelFile, match=message):
        TwoTables.load(rezip(stored))


def test_an_extra_table_is_not_a_member_another_class_accepts():
    stored = members(saved(TabularQ(frozen_lake(), seed=0)))
    data = json.loads(stored["data"])
    stored["q_table_b.npy"] = npy(np.zeros((16, 4)))
    data["checksums"]["q_table_b.npy"] = "0" * 64
    stored["data"] = json.dumps(data).encode()
    with pytest.raises(InvalidModelFile, match=r"\['q_table_b.npy'\] cannot be members of this file"):
        TabularQ.load(rezip(stored))


@pytest.mark.parametrize(
    ("value", "error", "message"),
    [
        (np.zeros((16, 5)), ValueError, r"has shape \(16, 5\) but the table's spaces need \(16, 4\)"),
        (np.zeros((16, 4), np.float32), ValueError, "dtype float32, expected float64"),
        (None, TypeError, "must be a numpy array, got NoneType"),
    ],
)
def test_saving_a_bad_extra_table_is_refused(value, error, message, tmp_path):
    model = two_tables()
    model.q_table_b = value
    with pytest.raises(error, match=f"cannot save q_table_b: .*{message}"):
        model.save(tmp_path / "model.zip")
    assert not (tmp_path / "model.zip").exists()


def test_an_extra_table_cannot_be_excluded(tmp_path):
    with pytest.raises(ValueError, match=r"cannot exclude \['q_table_b'\]"):
        two_tables().save(tmp_path / "model.zip", exclude=["q_table_b"])


@pytest.mark.parametrize("name", ["visits", "traces", "not a name", 3])
def test_an_extra_table_name_must_be_free(name, tmp_path):
    class Clashing(TwoTables):
        extra_tables: ClassVar[tuple[Any, ...]] = (name,)

    with pytest.raises(TypeError, match=r"extra_tables holds .*, not a free array name"):
        Clashing(frozen_lake()).save(tmp_path / "model.zip")


def _counts_field(name: str, value: Any, stored: Any) -> list[int]:
    if not isinstance(value, list) or len(value) != stored.rows or not all(type(v) is int for v in value):
        raise InvalidModelFile(f"{name} must be a list of {stored.rows} ints, got {value!r}")
    return value


class OwnState(TabularQ):
    """An algorithm with state of its own across ``learn`` calls, as Dyna-Q's model is."""

    algorithm_name: ClassVar[str] = "own_state"
    extra_fields: ClassVar[dict[str, Any]] = {"row_counts": Field("row_counts", _counts_field, list)}

    def _setup_model(self) -> None:
        super()._setup_model()
        self.row_counts = [0] * self.policy.q_table.shape[0]


def own_state() -> OwnState:
    model = OwnState(frozen_lake(), seed=0).learn(100)
    model.row_counts = list(range(model.q_table.shape[0]))
    return model


def test_an_algorithms_own_field_round_trips():
    model = own_state()
    loaded = OwnState.load(io.BytesIO(saved(model)))
    assert loaded.row_counts == model.row_counts
    assert json.loads(members(saved(model))["data"])["row_counts"] == model.row_counts


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda data: data.pop("row_counts"), r"lacks the fields \['row_counts'\]"),
        (lambda data: data.update(row_counts=[1.5] * 16), r"row_counts must be a list of 16 ints"),
    ],
)
def test_an_algorithms_own_field_is_checked(change, match):
    stored = members(saved(own_state()))
    data = json.loads(stored["data"])
    change(data)
    stored["data"] = json.dumps(data).encode()
    with pytest.raises(InvalidModelFile, match=match):
        OwnState.load(rezip(stored))


def test_an_algorithms_own_field_is_unknown_to_other_algorithms():
    stored = members(saved(TabularQ(frozen_lake(), seed=0)))
    data = json.loads(stored["data"])
    data["row_counts"] = [0] * 16
    stored["data"] = json.dumps(data).encode()
    with pytest.raises(InvalidModelFile, match=r"unknown to format_version 2: \['row_counts'\]"):
        TabularQ.load(rezip(stored))


def test_custom_objects_reach_an_algorithms_own_field():
    counts = [2] * 16
    loaded = OwnState.load(io.BytesIO(saved(own_state())), custom_objects={"row_counts": counts})
    assert loaded.row_counts == counts
    with pytest.raises(ValueError, match=r"row_counts.*must be a list of 16 ints"):
        OwnState.load(io.BytesIO(saved(own_state())), custom_objects={"row_counts": [0.5]})


@pytest.mark.parametrize("name", ["gamma", "algorithm", "checksums"])
def test_an_own_field_name_must_be_free(name, tmp_path):
    class Clashing(OwnState):
        extra_fields: ClassVar[dict[str, Any]] = {name: Field("row_counts", _counts_field, list)}

    with pytest.raises(TypeError, match=r"extra_fields must map new field names"):
        Clashing(frozen_lake()).save(tmp_path / "model.zip")
