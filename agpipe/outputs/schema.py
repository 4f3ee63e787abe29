"""The table schemas, as pyarrow schemas.

The schemas are package data of agpipe (``agpipe/schemas/``, also reachable as ``schemas/`` in
a checkout), read with :mod:`importlib.resources`, so an installed wheel finds them wherever it
lives. Each ``<name>.json`` file holds ``{"name": ..., "description": ..., "columns": [{"name",
"type", "unit", "nullable", "description"}, ...]}`` with ``type`` one of the pyarrow type names
below. Writers build their tables with :func:`arrow_schema` and tests check what was written with
:func:`check_table`, so the documentation and the files cannot drift apart.
"""

from __future__ import annotations

import functools
import json
from importlib import resources
from importlib.resources.abc import Traversable
from typing import Any

import pyarrow as pa

from agpipe.errors import ConfigError

__all__ = ["SCHEMA_DIR", "arrow_schema", "check_table", "load_schema", "schema_names"]

SCHEMA_DIR: Traversable = resources.files("agpipe") / "schemas"

_TYPES: dict[str, pa.DataType] = {
    "string": pa.string(),
    "bool": pa.bool_(),
    "int8": pa.int8(),
    "int32": pa.int32(),
    "int64": pa.int64(),
    "uint32": pa.uint32(),
    "float32": pa.float32(),
    "float64": pa.float64(),
    "timestamp_ns_utc": pa.timestamp("ns", tz="UTC"),
}


def schema_names() -> list[str]:
    """Names of the table schemas (JSON files with a ``columns`` list; other JSON documents in
    the folder, such as the MCAP channel list, are not tables)."""
    names = []
    for entry in sorted(SCHEMA_DIR.iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".json") and "columns" in json.loads(entry.read_text("utf-8")):
            names.append(entry.name.removesuffix(".json"))
    return names


@functools.cache
def load_schema(name: str) -> dict[str, Any]:
    path = SCHEMA_DIR / f"{name}.json"
    try:
        data: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    except (FileNotFoundError, NotADirectoryError) as err:
        raise ConfigError(f"no schema {name!r} in {SCHEMA_DIR} (agpipe's package data)") from err
    for col in data["columns"]:
        if col["type"] not in _TYPES:
            raise ConfigError(f"{path}: column {col['name']} has unknown type {col['type']!r}")
    return data


def arrow_schema(name: str) -> pa.Schema:
    """The pyarrow schema of table ``name`` (column order as documented)."""
    data = load_schema(name)
    return pa.schema(
        [
            pa.field(c["name"], _TYPES[c["type"]], nullable=bool(c.get("nullable", False)))
            for c in data["columns"]
        ],
        metadata={"agpipe.schema": name},
    )


def check_table(table: pa.Table, name: str) -> list[str]:
    """Differences between ``table`` and schema ``name`` (empty when it conforms).

    Every documented column must be present with the documented type; non-nullable columns may
    hold no nulls. Extra columns are allowed only when the schema says ``"extra_columns": true``.
    """
    data = load_schema(name)
    problems: list[str] = []
    for col in data["columns"]:
        cname = col["name"]
        if cname not in table.column_names:
            problems.append(f"missing column {cname}")
            continue
        want = _TYPES[col["type"]]
        got = table.schema.field(cname).type
        if got != want:
            problems.append(f"column {cname} has type {got}, expected {want}")
        if not col.get("nullable", False) and table.column(cname).null_count:
            problems.append(f"column {cname} has {table.column(cname).null_count} nulls")
    if not data.get("extra_columns", False):
        documented = {c["name"] for c in data["columns"]}
        extra = [c for c in table.column_names if c not in documented]
        if extra:
            problems.append(f"undocumented columns {extra}")
    return problems
