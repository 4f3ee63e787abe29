"""Ingest one robot log into canonical Parquet tables: read it with the profile that fits,
stage its tables, publish it under a run id (:func:`ingest_log`, :func:`stage_log`,
:func:`publish_run`). Many logs: :func:`agpipe.logs.parallel.ingest_paths`.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import agpipe
from agpipe.errors import AgpipeError, LogError, OutputError
from agpipe.files import publish_dir
from agpipe.logs.formats import LogFormat, LogPath, content_hash
from agpipe.logs.ingested import (
    read_runs,
    safe_run_id,
    stage_run,
    write_index,
    write_run_row,
    write_table,
)
from agpipe.logs.modes import ModeInference
from agpipe.logs.profile_file import load_profile
from agpipe.logs.profiles import (
    BUILTIN_PROFILES,
    STREAMS,
    Profile,
    builtin_profile,
    detect_profile,
    select_topics,
)
from agpipe.logs.sources import open_log
from agpipe.logs.streams import StreamTable, build_streams

__all__ = [
    "IngestFailure",
    "RunRecord",
    "StagedRun",
    "ingest_log",
    "publish_run",
    "resolve_profile",
    "stage_log",
    "without_facts_tables",
]

_LISTED_UNUSED = 12


@dataclass(frozen=True)
class RunRecord:
    """One ingested run, as indexed in ``runs.parquet`` (see ``schemas/runs.json``).

    Times in ns since the Unix epoch (UTC unless ``time_is_utc`` is False), ``counts`` the rows
    written per stream, ``topics`` the log topics each stream came from.
    """

    run_id: str
    source: Path
    format: LogFormat
    profile: str
    content_sha256: str
    start_ns: int
    end_ns: int
    counts: dict[str, int]
    streams_missing: tuple[str, ...]
    topics: dict[str, tuple[str, ...]]
    time_sources: dict[str, str]
    time_is_utc: bool
    mode_inferred: bool
    simulated: bool
    notes: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
    notices: tuple[str, ...] = ()  # conversions worth the terminal line (also in notes)

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9

    @property
    def streams(self) -> tuple[str, ...]:
        """The streams that have a table, in canonical order."""
        return tuple(s for s in STREAMS if self.counts.get(s, 0))

    def row(self) -> dict[str, Any]:
        """This record as a ``runs.parquet`` row."""
        return {
            "run_id": self.run_id,
            "source": str(self.source),
            "format": str(self.format),
            "profile": self.profile,
            "content_sha256": self.content_sha256,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": self.duration_s,
            **{f"n_{s}": self.counts.get(s, 0) for s in STREAMS},
            "streams_written": ",".join(self.streams),
            "streams_missing": ",".join(self.streams_missing),
            "topics": json.dumps({k: list(v) for k, v in self.topics.items()}),
            "time_sources": json.dumps(self.time_sources),
            "time_is_utc": self.time_is_utc,
            "mode_inferred": self.mode_inferred,
            "simulated": self.simulated,
            "notes": json.dumps(list(self.notes)),
            "warnings": json.dumps(list(self.warnings)),
            "agpipe_version": agpipe.__version__,
        }


@dataclass(frozen=True)
class IngestFailure:
    """A log that could not be ingested, and why (one line naming the file); ``internal``
    when the cause is a bug in agpipe rather than the log."""

    path: Path
    reason: str
    internal: bool = False


def resolve_profile(spec: str | Path) -> Profile | None:
    """``auto`` -> ``None`` (detect per log); a built-in name; otherwise a profile TOML path."""
    if isinstance(spec, str):
        if spec == "auto":
            return None
        if spec in BUILTIN_PROFILES or not (spec.endswith(".toml") or Path(spec).is_file()):
            return builtin_profile(spec)
        spec = Path(spec)
    return load_profile(spec)


def without_facts_tables(logs: Sequence[LogPath], profile: Profile | None) -> list[LogPath]:
    """``logs`` less the per-run facts table a table profile names (``[runs] file``, relative
    to each table's folder): found among the telemetry files, it is not one of them."""
    if profile is None or profile.table is None or not profile.table.runs_file:
        return list(logs)
    name = Path(profile.table.runs_file)

    def facts(log: LogPath) -> bool:
        path = name if name.is_absolute() else log.path.parent / name
        return log.format.is_table and path.resolve() == log.path.resolve()

    return [log for log in logs if not facts(log)]


def _interest(profile: Profile | None) -> set[str] | None:
    chosen = profile or builtin_profile("ulog")
    return {t for s in chosen.slots for t in s.topics}


def _unused_note(unused: Sequence[Any], profile: str) -> str:
    listed = ", ".join(f"{t.topic} ({t.msgtype})" for t in unused[:_LISTED_UNUSED])
    more = f" and {len(unused) - _LISTED_UNUSED} more" if len(unused) > _LISTED_UNUSED else ""
    return f"topics not used by profile {profile}: {listed}{more}"


def _none_found(log: LogPath, profile: Profile, topics: Sequence[Any]) -> LogError:
    wanted = sorted({m for s in profile.slots for m in (s.msgtypes or s.topics)})
    have = ", ".join(f"{t.topic} ({t.msgtype})" for t in topics[:_LISTED_UNUSED]) or "no topics"
    return LogError(
        f"{log.path}: none of the topics of profile {profile.name} found "
        f"(looked for {', '.join(wanted)}); the log has {have}"
    )


def _run_id(log: LogPath, out_dir: Path, digest: str, taken: set[str]) -> str:
    index = read_runs(out_dir)
    source = str(log.path.resolve())
    same = index[index["source"] == source]
    if len(same):
        return str(same["run_id"].iloc[0])
    base = safe_run_id(log.path.stem if log.path.is_file() else log.path.name)
    in_use = taken | set(index["run_id"])
    if out_dir.exists():
        in_use |= {p.name for p in out_dir.iterdir()}
    if base not in in_use:
        return base
    candidate, n = f"{base}-{digest[:8]}", 2
    while candidate in in_use:  # the same bytes at another path (a copied log)
        candidate, n = f"{base}-{digest[:8]}-{n}", n + 1
    return candidate


@dataclass(frozen=True)
class StagedRun:
    """A log read and its tables written to a hidden staging folder in the output folder,
    waiting for :func:`publish_run` to give it a run id (done by one process only, so run ids
    and ``runs.parquet`` have one writer however many workers read logs)."""

    log: LogPath
    staging: Path
    digest: str
    record: RunRecord  # run_id still empty


def _read(
    log: LogPath, profile: Profile | None, inference: ModeInference
) -> tuple[Profile, Any, Any, dict[str, StreamTable], bool]:
    ulog = log.format is LogFormat.ULOG
    if profile is not None and log.format not in profile.reads:
        kind = ", ".join(str(f) for f in profile.reads)
        raise LogError(f"{log.path}: profile {profile.name} reads {kind} logs, not {log.format}")
    if log.format.is_table and profile is None:
        raise LogError(f"{log.path}: a telemetry table needs a table profile (base = table)")
    try:
        source = open_log(log, _interest(profile) if ulog else None, profile)
        try:
            topics = source.topics()
            chosen_profile = profile or detect_profile(log.format, topics)
            selection = select_topics(chosen_profile, topics)
            if not selection.chosen:
                raise _none_found(log, chosen_profile, topics)
            requests = [
                slot.request(selection.chosen[slot.name])
                for slot in chosen_profile.slots
                if slot.name in selection.chosen
            ]
            result = source.read(requests)
            simulated = source.simulated()
        finally:
            source.close()
    except AgpipeError:
        raise
    except (MemoryError, RecursionError) as err:
        raise LogError(f"{log.path}: too large or too deeply nested to read ({err!r})") from err
    except Exception as err:  # the reader boundary: whatever a reader library raises on a log
        raise LogError(f"{log.path}: could not be read ({type(err).__name__}: {err})") from err
    tables = build_streams(chosen_profile, result.topics, inference)
    if not any(len(t) for t in tables.values()):
        raise LogError(
            f"{log.path}: the topics of profile {chosen_profile.name} hold no readable message"
        )
    return chosen_profile, selection, result, tables, simulated


def stage_log(
    log: LogPath,
    out_dir: Path,
    profile: Profile | None = None,
    *,
    inference: ModeInference | None = None,
    digest: str | None = None,
) -> StagedRun:
    """Read ``log`` and write its tables into a staging folder in ``out_dir`` (the part of an
    ingest that workers do). ``digest``: the log's content hash when already known. Raises
    :class:`LogError` naming the file; nothing is left behind then."""
    chosen, selection, result, tables, simulated = _read(log, profile, inference or ModeInference())
    digest = digest or content_hash(log)
    name = safe_run_id(log.path.stem if log.path.is_file() else log.path.name)
    with stage_run(out_dir, name, publish=False) as staging:
        for stream, table in tables.items():
            write_table(staging / f"{stream}.parquet", table.columns, stream)
    record = _record(log, "", digest, chosen, selection, result, tables, simulated)
    return StagedRun(log, staging, digest, record)


def publish_run(staged: StagedRun, out_dir: Path, taken: set[str] | None = None) -> RunRecord:
    """Give a staged run its run id, move its folder to ``out_dir/<run_id>`` and add it to
    ``out_dir/runs.parquet``. ``taken`` holds run ids already assigned in this batch.

    The folder carries its index row (:func:`~agpipe.logs.ingested.write_run_row`) before the
    rename that publishes it, so a kill between the rename and the index update leaves a run
    the next ingest adopts (:func:`~agpipe.logs.ingested.reconcile_index`)."""
    run_id = _run_id(staged.log, out_dir, staged.digest, taken or set())
    record = dataclasses.replace(staged.record, run_id=run_id)
    try:
        write_run_row(staged.staging, record.row())
        publish_dir(staged.staging, out_dir / run_id)
    except OutputError:
        raise
    except OSError as err:
        raise OutputError(f"could not write {out_dir / run_id}: {err.strerror or err}") from err
    finally:
        shutil.rmtree(staged.staging, ignore_errors=True)
    write_index(out_dir, [record.row()])
    return record


def ingest_log(
    log: LogPath,
    out_dir: Path,
    profile: Profile | None = None,
    *,
    inference: ModeInference | None = None,
    taken: set[str] | None = None,
) -> RunRecord:
    """Ingest one log into ``out_dir/<run_id>/`` and add it to ``out_dir/runs.parquet``.

    ``profile`` ``None`` detects the profile from the log. ``taken`` holds run ids already
    assigned in this batch. Raises :class:`LogError` naming the file when the log cannot be
    read or has none of the profile's topics; nothing is written then.
    """
    return publish_run(stage_log(log, out_dir, profile, inference=inference), out_dir, taken)


def _record(
    log: LogPath,
    run_id: str,
    digest: str,
    profile: Profile,
    selection: Any,
    result: Any,
    tables: dict[str, StreamTable],
    simulated: bool,
) -> RunRecord:
    # wind is expected only of table profiles that map it (few bags have an anemometer)
    expected = {s for s in STREAMS if s != "wind"}
    if profile.table is not None:
        expected |= {s.stream for s in profile.slots}
    missing = tuple(
        s
        for s in STREAMS
        if s in expected and (s not in tables or (s == "mode" and tables[s].inferred))
    )
    notes = [*selection.notes, *result.notes]
    warnings = list(result.warnings)
    for table in tables.values():
        notes += table.notes
        warnings += table.warnings
    if selection.unused:
        notes.append(_unused_note(selection.unused, profile.name))
    starts = [int(t.columns["t_ns"][0]) for t in tables.values() if len(t)]
    ends = [int(t.columns["t_ns"][-1]) for t in tables.values() if len(t)]
    return RunRecord(
        run_id=run_id,
        source=log.path.resolve(),
        format=log.format,
        profile=profile.name,
        content_sha256=digest,
        start_ns=min(starts),
        end_ns=max(ends),
        counts={s: len(t) for s, t in tables.items()},
        streams_missing=missing,
        topics={s: t.topics for s, t in tables.items()},
        time_sources={s: t.time_source for s, t in tables.items()},
        time_is_utc=bool(result.utc),
        mode_inferred=bool("mode" in tables and tables["mode"].inferred),
        simulated=simulated,
        notes=tuple(notes),
        warnings=tuple(warnings),
        notices=tuple(t.notice for t in tables.values() if t.notice),
    )
