"""Ingested runs as :class:`RunStreams`: the tables ``agpipe ingest`` wrote, as arrays.

Reading goes through :func:`agpipe.logs.read_runs` / :func:`agpipe.logs.read_run`; this module
only converts the frames (times to seconds from the run's first sample, modes to codes) and
repairs what a calibration must not trip on (unsorted or repeated times), saying so.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import fields, replace
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pandas as pd

from agpipe.calibration.records import (
    BatterySeries,
    GnssSeries,
    ImuSeries,
    ModeSeries,
    PoseSeries,
    RunStreams,
)
from agpipe.errors import CalibrationError, LogError
from agpipe.logs import (
    IngestFailure,
    LogPath,
    RunRecord,
    discover_logs,
    ingest_paths,
    read_run,
    read_runs,
    resolve_profile,
)
from agpipe.logs.ulog import VEHICLE_NOTE
from agpipe.types import FloatArray, Mode

__all__ = ["collect_runs", "is_ingested_folder", "load_ingested", "run_from_tables"]

_MODE_CODES = {m.value: m.code for m in Mode}


def _column(df: pd.DataFrame, name: str) -> FloatArray:
    if name not in df.columns:
        return np.full(len(df), np.nan)
    return np.asarray(pd.to_numeric(df[name], errors="coerce"), dtype=np.float64)


def _sorted(df: pd.DataFrame, stream: str, notes: list[str]) -> pd.DataFrame:
    t = df["t_ns"].to_numpy(np.int64)
    if t.size > 1 and not np.all(np.diff(t) > 0):
        notes.append(f"{stream}: times were not strictly increasing: sorted, repeats dropped")
        df = df.sort_values("t_ns", kind="stable").drop_duplicates("t_ns", keep="last")
    return df


_Series = TypeVar("_Series", BatterySeries, PoseSeries, ImuSeries, GnssSeries)


def _series(
    kind: type[_Series], df: pd.DataFrame | None, secs: Callable[[pd.DataFrame], FloatArray]
) -> _Series | None:
    """The record of one stream's frame (``None`` without one): each array field is the
    ingest column of the same name (NaN where the table lacks it), ``t_s`` the times in
    seconds, ``frame`` the first row's frame id."""
    if df is None:
        return None
    values: dict[str, Any] = {"t_s": secs(df)}
    for f in fields(kind):
        if f.name == "frame":
            values["frame"] = str(df["frame"].iloc[0]) if "frame" in df.columns else ""
        elif f.name != "t_s":
            values[f.name] = _column(df, f.name)
    return kind(**values)


def run_from_tables(
    run_id: str, tables: dict[str, pd.DataFrame], index_row: dict[str, Any] | None = None
) -> RunStreams:
    """A :class:`RunStreams` from a run's stream frames (``read_run`` output) and its row of
    ``runs.parquet`` (``None``: unknown provenance)."""
    row = index_row or {}
    notes: list[str] = []
    frames = {}
    for stream, df in tables.items():
        if "t_ns" not in df.columns:
            raise CalibrationError(f"run {run_id}: {stream} table has no t_ns column")
        if len(df):
            frames[stream] = _sorted(df, stream, notes)
    if not frames:
        raise CalibrationError(f"run {run_id}: no stream has a sample")
    t0 = min(int(df["t_ns"].iloc[0]) for df in frames.values())

    def secs(df: pd.DataFrame) -> FloatArray:
        return np.asarray((df["t_ns"].to_numpy(np.int64) - t0) / 1e9, np.float64)

    battery = _series(BatterySeries, frames.get("battery"), secs)
    pose = _series(PoseSeries, frames.get("pose"), secs)
    imu = _series(ImuSeries, frames.get("imu"), secs)
    gnss = _series(GnssSeries, frames.get("gnss"), secs)
    modes = None
    if "mode" in frames:
        df = frames["mode"]
        labels = df["mode"].astype(str).str.lower().to_numpy()
        known = np.array([m in _MODE_CODES for m in labels], dtype=bool)
        if not known.all():
            notes.append(f"mode: {int((~known).sum())} rows with unknown modes ignored")
        codes = np.array([_MODE_CODES[m] for m in labels[known]], dtype=np.int64)
        if codes.size:
            # One row per episode whatever the message rate: a topic that repeats "transition"
            # at 1 Hz is one transition, not one per message.
            first = np.concatenate([[True], codes[1:] != codes[:-1]])
            t_mode = secs(df)[known]
            resolution = float(np.median(np.diff(t_mode))) if not first[1:].all() else 0.0
            modes = ModeSeries(t_mode[first], codes[first], resolution)
    return RunStreams(
        run_id=run_id,
        source=str(row.get("source", "")),
        sha256=str(row.get("content_sha256", "")),
        log_format=str(row.get("format", "")),
        simulated=bool(row.get("simulated", False)),
        t0_ns=t0,
        battery=battery,
        pose=pose,
        imu=imu,
        gnss=gnss,
        modes=modes,
        mode_inferred=bool(row.get("mode_inferred", False)),
        notes=tuple(notes),
    )


def load_ingested(folder: Path, run_ids: Sequence[str] | None = None) -> list[RunStreams]:
    """Every run of an ingest output folder (or the runs named), in run-id order."""
    if not (folder / "runs.parquet").is_file():
        raise CalibrationError(f"{folder} is not an ingested folder (it has no runs.parquet)")
    try:
        index = read_runs(folder)
    except LogError as err:
        raise CalibrationError(str(err)) from err
    rows = {str(r["run_id"]): r for r in index.to_dict("records")}
    wanted = list(run_ids) if run_ids is not None else sorted(rows)
    runs = []
    for run_id in wanted:
        if run_id not in rows:
            raise CalibrationError(f"{folder}: no ingested run {run_id!r}")
        try:
            tables = read_run(folder, run_id)
        except LogError as err:
            raise CalibrationError(str(err)) from err
        row = {str(k): v for k, v in rows[run_id].items()}
        run = run_from_tables(run_id, tables, row)
        ingest_warnings = json.loads(str(row.get("warnings", "[]")) or "[]")
        if ingest_warnings:
            run = _with_notes(run, [f"ingest: {w}" for w in ingest_warnings])
        ingest_notes = json.loads(str(row.get("notes", "[]")) or "[]")
        facts = [n[len(VEHICLE_NOTE) :] for n in ingest_notes if n.startswith(VEHICLE_NOTE)]
        if facts:
            run = replace(run, vehicle=dict(json.loads(facts[0])))
        runs.append(run)
    return runs


def _with_notes(run: RunStreams, extra: list[str]) -> RunStreams:
    return replace(run, notes=(*run.notes, *extra))


def is_ingested_folder(path: Path) -> bool:
    """True for a folder ``agpipe ingest`` wrote (it holds ``runs.parquet``)."""
    return path.is_dir() and (path / "runs.parquet").is_file()


def collect_runs(
    paths: Sequence[Path],
    work_dir: Path,
    profile: str = "auto",
    on_log: Callable[[LogPath, RunRecord | IngestFailure], None] | None = None,
    pool: Callable[[], Any] | None = None,
) -> tuple[list[RunStreams], list[str]]:
    """The runs under ``paths``: ingested folders are read as they are, every other path is
    ingested into ``work_dir`` first. Returns the runs and one line per log that failed; raises
    :class:`CalibrationError` when no run at all could be read."""
    runs: list[RunStreams] = []
    failures: list[str] = []
    raw = [p for p in paths if not is_ingested_folder(p)]
    for folder in (p for p in paths if is_ingested_folder(p)):
        runs += load_ingested(folder)
    if raw:
        chosen = resolve_profile(profile)
        try:
            found = discover_logs(list(raw), tables=chosen is not None and chosen.table is not None)
        except LogError as err:
            raise CalibrationError(str(err)) from err
        failures += [str(err) for _, err in found.rejected]
        if found.logs:
            result = ingest_paths(raw, work_dir, profile, on_log=on_log, logs=found.logs, pool=pool)
            failures += [f.reason for f in result.failures]
            if result.runs:
                runs += load_ingested(work_dir, [r.run_id for r in result.runs])
    if not runs:
        detail = "; ".join(failures) or "no log found"
        raise CalibrationError(f"no run could be read from {', '.join(map(str, paths))}: {detail}")
    return runs, failures
