"""The ingest output folder: one folder of Parquet tables per run, and ``runs.parquet``.

Every file is written to a temporary name in its final folder and moved into place
(:mod:`agpipe.files`); a run's tables are first written to a hidden staging folder that replaces
``DIR/<run_id>`` in one rename, so a failed ingest leaves neither a half-written table nor a mix
of old and new tables behind. Staging folders of killed ingests are removed by the next run.

The staging folder also holds the run's index row (``DIR/<run_id>/.run.json``), so the rename
that publishes a run publishes its row with it: a run folder on disk always carries what
``runs.parquet`` must say about it. An ingest killed between that rename and the index update
leaves a run that the next ingest adopts (:func:`reconcile_index`) before it reads anything, so
the index lists exactly the run folders on disk.
"""

from __future__ import annotations

import contextlib
import json
import re
import shutil
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from agpipe.errors import AgpipeError, LogError, OutputError
from agpipe.files import atomic_path, publish_dir, staging_path
from agpipe.outputs.schema import arrow_schema, check_table

__all__ = [
    "INDEX_NAME",
    "RUN_ROW_NAME",
    "read_run",
    "read_runs",
    "reconcile_index",
    "safe_run_id",
    "stage_run",
    "write_index",
    "write_run_row",
    "write_table",
]

INDEX_NAME = "runs.parquet"
RUN_ROW_NAME = ".run.json"  # in each run folder: its runs.parquet row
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
    try:
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp)
    except OutputError:  # already names the file and the reason
        raise
    except OSError as err:
        raise OutputError(f"could not write {path}: {err.strerror or err}") from err
    return table


@contextlib.contextmanager
def stage_run(out_dir: Path, run_id: str, *, publish: bool = True) -> Iterator[Path]:
    """A hidden staging folder in ``out_dir``; on normal exit it becomes ``out_dir/run_id``
    (replacing an earlier one), on an exception it is removed and nothing else changes.
    ``publish`` False keeps the staging folder for the caller to publish (or remove)."""
    final = out_dir / run_id
    staging = staging_path(final)
    published = False
    try:
        staging.mkdir(parents=True)
        yield staging
        if publish:
            publish_dir(staging, final)
        published = True
    except AgpipeError:
        raise
    except OSError as err:
        raise OutputError(f"could not write {final}: {err.strerror or err}") from err
    finally:
        if publish or not published:
            shutil.rmtree(staging, ignore_errors=True)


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
    if "n_wind" not in table.column_names and "n_gnss" in table.column_names:
        # an index written before the wind stream existed: none of its runs has one
        at = table.column_names.index("n_gnss") + 1
        table = table.add_column(at, "n_wind", pa.array([0] * table.num_rows, pa.int64()))
    problems = check_table(table, "runs")
    if problems:
        raise LogError(f"{path}: not an agpipe run index ({'; '.join(problems)})")
    frame: pd.DataFrame = table.to_pandas()
    return frame


def write_index(
    out_dir: Path, rows: list[dict[str, Any]], *, drop: frozenset[str] = frozenset()
) -> pd.DataFrame:
    """Merge ``rows`` into ``runs.parquet`` (a row replaces the earlier row of its run_id) and
    remove the rows of the run ids in ``drop``; the rows are sorted by run id."""
    old = read_runs(out_dir)
    gone = {row["run_id"] for row in rows} | drop
    kept = [
        {str(k): v for k, v in r.items()} for r in old[~old["run_id"].isin(gone)].to_dict("records")
    ]
    merged = sorted([*kept, *rows], key=lambda r: str(r["run_id"]))
    columns = {f.name: [r[f.name] for r in merged] for f in arrow_schema("runs")}
    frame: pd.DataFrame = write_table(out_dir / INDEX_NAME, columns, "runs").to_pandas()
    return frame


def write_run_row(folder: Path, row: dict[str, Any]) -> None:
    """Write a run's index row into its (staging) folder, beside its tables."""
    path = folder / RUN_ROW_NAME
    try:
        with atomic_path(path) as tmp:
            tmp.write_text(json.dumps(row, sort_keys=True), encoding="utf-8")
    except OSError as err:
        raise OutputError(f"could not write {path}: {err.strerror or err}") from err


def _run_row(folder: Path) -> dict[str, Any] | None:
    """The index row a run folder carries, or None (no row, unreadable, another schema)."""
    try:
        row = json.loads((folder / RUN_ROW_NAME).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    names = set(arrow_schema("runs").names)
    if not isinstance(row, dict) or set(row) != names or row.get("run_id") != folder.name:
        return None
    return row


def reconcile_index(out_dir: Path) -> tuple[list[str], list[str]]:
    """Make ``runs.parquet`` list exactly the run folders on disk, after an ingest was killed
    midway: adopt every folder that carries its row (published, not yet indexed) and drop the
    rows whose folder is gone (killed while replacing it). Folders without a row of their own
    (not made by this ingest) are left alone. Returns ``(adopted, dropped)`` run ids. Run it
    while holding the folder's lock."""
    if not out_dir.is_dir():
        return [], []
    indexed = set(read_runs(out_dir)["run_id"].astype(str))
    folders = {p.name: p for p in out_dir.iterdir() if p.is_dir() and not p.name.startswith(".")}
    adopted = {
        name: row for name in sorted(set(folders) - indexed) if (row := _run_row(folders[name]))
    }
    dropped = sorted(indexed - set(folders))
    if adopted or dropped:
        write_index(out_dir, list(adopted.values()), drop=frozenset(dropped))
    return sorted(adopted), dropped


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
