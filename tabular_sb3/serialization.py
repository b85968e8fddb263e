"""The model file's old import path: the archive, spaces, env-id checks and the model's schema.

The code lives in :mod:`tabular_sb3.common.archive` (the zip, its size caps and atomic writes),
:mod:`tabular_sb3.common.spaces` (spaces as JSON), :mod:`tabular_sb3.common.env_ids` (env ids read
from a file), :mod:`tabular_sb3.common.table_file` (the table's part of a file) and, for the
model's own fields, :mod:`tabular_sb3.tabular_q.save_schema` and
:mod:`tabular_sb3.tabular_q.load_state`. ``docs/guide/save_format.md`` describes the format.
"""

from __future__ import annotations

import functools

from tabular_sb3.common import table_file
from tabular_sb3.common.archive import (
    FORMAT_VERSION,
    InvalidModelFile,
    read_archive,
    system_info,
    write_archive,
)
from tabular_sb3.common.env_ids import LoadedEnvSpec, check_env_id
from tabular_sb3.common.spaces import space_from_json, space_to_json
from tabular_sb3.tabular_q.load_state import ModelState, check_table_arrays, model_state_from_data
from tabular_sb3.tabular_q.policies import table_shape
from tabular_sb3.tabular_q.save_schema import EXCLUDABLE, OPTIONAL_FIELDS, model_to_data

#: A policy file's ``data`` checked, as the policy's constructor arguments (``(data, arrays)``).
policy_arguments_from_data = functools.partial(table_file.policy_arguments_from_data, shape_of=table_shape)

__all__ = [
    "EXCLUDABLE",
    "FORMAT_VERSION",
    "OPTIONAL_FIELDS",
    "InvalidModelFile",
    "LoadedEnvSpec",
    "ModelState",
    "check_env_id",
    "check_table_arrays",
    "model_state_from_data",
    "model_to_data",
    "policy_arguments_from_data",
    "read_archive",
    "space_from_json",
    "space_to_json",
    "system_info",
    "write_archive",
]
