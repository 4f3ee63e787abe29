"""The ingest output folder: one folder of Parquet tables per run, and ``runs.parquet``.

Every file is written to a temporary name in its final folder and moved into place with
:func:`os.replace`; a run's tables are first written to a hidden staging folder that replaces
``DIR/<run_id>`` in one rename, so a failed ingest leaves neither a half-written table nor a mix
of old and new tables behind.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import uuid
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from agpipe.errors import LogError
from agpipe.outputs.schema import arrow_schema, check_table

__all__ = [
    "INDEX_NAME",
    "read_run",
    "read_runs",
    "safe_run_id",
    "stage_run",
    "write_index",
    "write_table",
]

INDEX_NAME = "runs.parquet"
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def safe_run_id(name: str) -> str:
    """A file-name-safe run id from a log's name: letters, digits, ``.``, ``_`` and ``-`` only,
    never starting with a dot, at most 80 characters, never ``runs.parquet``."""
    run_id = _UNSAFE.sub("_", name).strip("._-")[:80] or "run"
    return f"run_{run_id}" if run_id == INDEX_NAME else run_id


def write_table(path: Path, columns: Mapping[str, Any], schema_name: str) -> pa.Table:
    """Write ``columns`` as the Parquet table ``schema_name`` (``schemas/<name>.json``) to
    ``path`` atomically, after checking the table against the schema."""
    schema = arrow_schema(schema_name)
    try:
        table = pa.table({f.name: columns[f.name] for f in schema}, schema=schema)
    except (KeyError, pa.ArrowException) as err:
        raise ValueError(
            f"{schema_name} columns do not fit schemas/{schema_name}.json: {err}"
        ) from err
    problems = check_table(table, schema_name)
    if problems:
        raise ValueError(f"{schema_name} table breaks its schema: {'; '.join(problems)}")
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return table


@contextlib.contextmanager
def stage_run(out_dir: Path, run_id: str) -> Iterator[Path]:
    """A hidden staging folder in ``out_dir``; on normal exit it becomes ``out_dir/run_id``
    (replacing an earlier one), on an exception it is removed and nothing else changes."""
    out_dir.mkdir(parents=True, exist_ok=True)
    token = uuid.uuid4().hex[:12]
    staging = out_dir / f".{run_id}.partial-{token}"
    staging.mkdir()
    final = out_dir / run_id
    old = out_dir / f".{run_id}.old-{token}"
    try:
        yield staging
        if final.exists():
            final.rename(old)
        staging.rename(final)
    except BaseException:
        if old.exists() and not final.exists():
            old.rename(final)
        raise
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        shutil.rmtree(old, ignore_errors=True)


def read_runs(out_dir: Path) -> pd.DataFrame:
    """The run index ``out_dir/runs.parquet`` (an empty frame with its columns when absent)."""
    path = out_dir / INDEX_NAME
    schema = arrow_schema("runs")
    if not path.exists():
        empty: pd.DataFrame = schema.empty_table().to_pandas()
        return empty
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as err:
        raise LogError(
            f"{path}: the run index is unreadable ({err}); move it aside to rebuild"
        ) from err
    problems = check_table(table, "runs")
    if problems:
        raise LogError(f"{path}: not an agpipe run index ({'; '.join(problems)})")
    frame: pd.DataFrame = table.to_pandas()
    return frame


def write_index(out_dir: Path, rows: list[dict[str, Any]]) -> pd.DataFrame:
    """Merge ``rows`` into ``runs.parquet`` (a row replaces the earlier row of its run_id)."""
    old = read_runs(out_dir)
    new_ids = {row["run_id"] for row in rows}
    kept = [
        {str(k): v for k, v in r.items()}
        for r in old[~old["run_id"].isin(new_ids)].to_dict("records")
    ]
    merged = sorted([*kept, *rows], key=lambda r: str(r["run_id"]))
    columns = {f.name: [r[f.name] for r in merged] for f in arrow_schema("runs")}
    frame: pd.DataFrame = write_table(out_dir / INDEX_NAME, columns, "runs").to_pandas()
    return frame


def read_run(out_dir: Path, run_id: str) -> dict[str, pd.DataFrame]:
    """The tables of one ingested run, keyed by stream (only the streams the run has)."""
    folder = out_dir / safe_run_id(run_id)
    if safe_run_id(run_id) != run_id or not folder.is_dir():
        raise LogError(f"{out_dir}: no ingested run {run_id!r}")
    tables: dict[str, pd.DataFrame] = {}
    for path in sorted(folder.glob("*.parquet")):
        if not path.name.startswith("."):
            tables[path.stem] = pq.read_table(path).to_pandas()
    return tables
